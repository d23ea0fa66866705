"""The detector-aware simulator (``pomcp`` ``observation=calibrated``, docs/design.md §7):
simulated observation frequencies against hand-made probabilities, the exit rule against
the hand-computed posterior, and the planner with both observation branches."""
from __future__ import annotations

import numpy as np
import pytest

from avskit.formats.calibration import DetectionModel, DetectorBelief, LookalikeModel
from avskit_planners.detection import DetectorSim
from avskit_planners.detector_kernel import KIND_BACKGROUND, KIND_LOOKALIKE, KIND_TARGET, MAX_TRACKED, observe_step
from avskit_planners.pomcp import POMCPOptions, POMCPPlanner, pack_bits

N_DRAWS = 20000


def tables(L: np.ndarray, recall: float, f: float, q: float, b: float, pi: float, exit_lodds: float = np.inf):
    """Kernel inputs for visibility ``L`` (n, k) with one recall everywhere."""
    n, k = L.shape
    model = DetectionModel(recall=recall, fp_rate=f, sigma=0.3, source="test")
    sim = DetectorSim.for_scene(L, None, None, model)
    det = np.array([f, q, b, np.log(q), np.log1p(-q), np.log(b), np.log1p(-b), np.log(pi), np.log1p(-pi),
                    exit_lodds])
    return sim, det, pack_bits(L.T)


def frequencies(L, j, pose, *, recall=0.7, f=0.0, q=0.3, b=1e-6, pi=0.1, tracked=(), exit_lodds=np.inf,
                prior=None):
    """Fractions of o = 1 and of each exit code over many independent draws."""
    sim, det, seen = tables(L, recall, f, q, b, pi, exit_lodds)
    k = L.shape[1]
    prior = np.zeros(k) if prior is None else prior
    la0, bg0 = np.zeros(k), np.zeros(k)
    o_count, exits = 0, np.zeros(3)
    s = np.uint64(12345)
    for _ in range(N_DRAWS):
        t_loc = np.zeros(MAX_TRACKED, np.int64)
        t_kind = np.zeros(MAX_TRACKED, np.int64)
        t_ev = np.zeros((MAX_TRACKED, 3))
        for i, (loc, kind) in enumerate(tracked):
            t_loc[i], t_kind[i] = loc, kind
        s, o, ex, _ = observe_step(pose, j, s, seen, sim.r_tab, sim.fov_ptr, sim.fov_idx, det, prior, la0, bg0,
                                   t_loc, t_kind, t_ev, len(tracked))
        s = np.uint64(s)  # numba hands the uint64 state back as a Python int
        o_count += o
        exits[ex] += 1
    return o_count / N_DRAWS, exits / N_DRAWS


def binomial_ok(freq: float, p: float) -> bool:
    return abs(freq - p) <= 4 * np.sqrt(p * (1 - p) / N_DRAWS) + 1e-9


# pose 0 sees locations 0 and 1; pose 1 sees location 2 only
L = np.array([[True, True, False], [False, False, True]])


def test_a_target_in_view_is_detected_at_its_recall():
    freq, _ = frequencies(L, j=0, pose=0, recall=0.7)
    assert binomial_ok(freq, 0.7)


def test_a_target_out_of_view_is_never_detected_without_false_positives():
    freq, _ = frequencies(L, j=2, pose=0, recall=0.7)
    assert freq == 0.0


def test_false_positives_fire_at_the_per_frame_rate():
    freq, _ = frequencies(L, j=2, pose=0, recall=0.7, f=0.2)
    assert binomial_ok(freq, 0.2)


def test_a_lookalike_in_view_fires_at_its_rate_and_a_background_place_at_b():
    freq, _ = frequencies(L, j=2, pose=0, q=0.33, tracked=[(1, KIND_LOOKALIKE)])
    assert binomial_ok(freq, 0.33)
    freq, _ = frequencies(L, j=2, pose=0, b=0.05, tracked=[(1, KIND_BACKGROUND)])
    assert binomial_ok(freq, 0.05)
    # out of view, a look-alike is silent
    freq, _ = frequencies(L, j=0, pose=1, recall=0.0, q=0.9, tracked=[(1, KIND_LOOKALIKE)])
    assert freq == 0.0


def test_target_and_lookalike_together_fire_at_one_minus_both_silent():
    freq, _ = frequencies(L, j=0, pose=0, recall=0.5, q=0.4, tracked=[(1, KIND_LOOKALIKE), (0, KIND_TARGET)])
    assert binomial_ok(freq, 1 - 0.5 * 0.6)


def test_first_detection_exit_is_right_iff_the_target_is_in_view():
    # exit log-odds −inf: the first fire ends the simulation (POMP's termination)
    _, exits = frequencies(L, j=0, pose=0, recall=0.6, exit_lodds=-np.inf)
    assert binomial_ok(exits[1], 0.6) and exits[2] == 0.0
    _, exits = frequencies(L, j=2, pose=0, f=0.3, exit_lodds=-np.inf)
    assert binomial_ok(exits[2], 0.3) and exits[1] == 0.0


def test_the_exit_threshold_is_the_posterior_of_the_lookalike_model():
    """One fire at j: log-odds = prior + log r − log(π q + (1 − π) b) (fresh evidence)."""
    recall, q, b, pi = 0.8, 0.3, 0.01, 0.1
    prior = np.full(3, np.log(0.2 / 0.8))
    after = prior[0] + np.log(recall) - np.log(pi * q + (1 - pi) * b)
    _, exits = frequencies(L, j=0, pose=0, recall=recall, q=q, b=b, pi=pi, prior=prior, exit_lodds=after - 1e-9)
    assert binomial_ok(exits[1], recall)
    _, exits = frequencies(L, j=0, pose=0, recall=recall, q=q, b=b, pi=pi, prior=prior, exit_lodds=after + 1e-6)
    assert exits[1] == 0.0


def corridor_L(m: int):
    """A corridor of m cells, 2 headings each; location c is seen from the poses of cell c."""
    nxt = np.full((2 * m, 4), -1, np.int32)
    for c in range(m):
        nxt[2 * c, 0] = 2 * (c + 1) if c + 1 < m else -1
        nxt[2 * c + 1, 0] = 2 * (c - 1) + 1 if c > 0 else -1
        nxt[2 * c, 2] = 2 * c + 1
        nxt[2 * c + 1, 2] = 2 * c
    L = np.zeros((2 * m, m), bool)
    for c in range(m):
        L[2 * c:2 * c + 2, c] = True
    return nxt, L


@pytest.mark.parametrize("detected", [False, True])
def test_the_calibrated_tree_branches_on_both_observations(detected):
    nxt, L = corridor_L(6)
    planner = POMCPPlanner(POMCPOptions(n_sims=512, observation="calibrated"))
    planner.setup(nxt, L, 0)
    model = DetectionModel(recall=0.6, fp_rate=0.1, sigma=0.3, source="test")
    sim = DetectorSim.for_scene(L, None, None, model)
    # PD's exit at 0.99: a detection is evidence, not the end of the search
    state = DetectorBelief(model=model, lookalike=sim.static.lookalike, posterior=np.full(6, 1 / 6),
                           log_la=np.zeros(6), log_bg=np.zeros(6), fired=np.zeros(0, int), confidence=0.99)
    planner.setup_detector(sim, state)
    rng = np.random.default_rng(0)
    particles = np.array([3, 4, 5] * 50, np.int32)
    a = planner.plan(particles, 0, np.zeros(12, bool), rng)
    child = planner.tree.ch_child[0, a + (4 if detected else 0)]
    assert child > 0  # both (a, 0) and (a, 1) were simulated often enough to have nodes
    out = planner.observe(a, detected)
    assert out is not None and len(out) > 0
    assert planner.plan(particles, int(nxt[0, a]), np.zeros(12, bool), rng) in (0, 2)


def test_the_planner_walks_to_where_the_posterior_is():
    nxt, L = corridor_L(8)
    planner = POMCPPlanner(POMCPOptions(n_sims=1024, observation="calibrated"))
    planner.setup(nxt, L, 2 * 3 + 1)  # cell 3 facing west
    model = DetectionModel(recall=0.8, fp_rate=0.0, sigma=0.3, source="test")
    planner.setup_detector(DetectorSim.for_scene(L, None, None, model))
    particles = np.full(100, 7, np.int32)  # the target is at the east end
    a = planner.plan(particles, 7, np.zeros(16, bool), np.random.default_rng(1))
    assert a == 2  # turn round towards it, not forward (west)


def test_options_check_the_observation_model():
    from avskit.errors import OptionError

    with pytest.raises(OptionError, match="observation must be perfect or calibrated"):
        POMCPOptions(observation="noisy")
    assert POMCPOptions(observation="calibrated").tree_bytes() > POMCPOptions().tree_bytes()


def test_a_static_belief_exits_at_the_first_detection():
    nxt, L = corridor_L(3)
    model = DetectionModel(recall=0.5, fp_rate=0.05, sigma=0.3, source="test")
    sim = DetectorSim.for_scene(L, None, None, model)
    det, prior, la0, bg0, hot, pla = sim.arrays(None)
    assert det[9] == -np.inf and hot.size == 0
    la = LookalikeModel(q=0.3, b=0.001, pi=0.05)
    state = DetectorBelief(model=model, lookalike=la, posterior=np.array([0.5, 0.25, 0.25]), log_la=np.zeros(3),
                           log_bg=np.zeros(3), fired=np.array([0]), confidence=0.99)
    det, prior, la0, bg0, hot, pla = sim.arrays(state)
    assert det[9] == pytest.approx(np.log(99.0))
    assert prior[0] == pytest.approx(0.0) and list(hot) == [0] and pla[0] == pytest.approx(0.05)
