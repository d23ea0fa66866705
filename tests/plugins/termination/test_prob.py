"""PD, the probabilistic termination (``prob``): the floor, derived and paper models of R."""
import json

import numpy as np
import pytest

from avskit.errors import DatasetError
from avskit.interfaces import Detection, Observation
from avskit.registry import get_registry


def make_pd(scene, **opts):
    pd = get_registry().create("termination", "prob", {k: str(v) for k, v in opts.items()})
    det = get_registry().create("detector", "gt")
    pd.reset(scene, scene.targets[1], det)
    return pd


def no_det(scene, pose):
    return Observation(pose, (), scene.L[pose])


def det_at(scene, pose, loc):
    p = tuple(scene.locations[loc])
    return Observation(pose, (Detection((0, 0, 5, 5), 0.95, 1, p, loc),), scene.L[pose])


# --------------------------------------------------------------------------- floor model
def test_R_stays_a_distribution_and_moves_the_right_way(tiny_scene):
    pd = make_pd(tiny_scene, model="floor", f1=0.7)
    fov = tiny_scene.L[0]
    assert fov.any() and (~fov).any()
    R0 = pd.R.copy()
    assert pd.update(no_det(tiny_scene, 0)) is None
    assert np.isclose(pd.R.sum(), 1.0) and (pd.R > 0).all()
    # not detected: probabilities in the FOV fall, outside rise (d_in = 1 − F1 < d_out = 1)
    assert (pd.R[fov] < R0[fov]).all() and (pd.R[~fov] > R0[~fov]).all()
    # exact value of Eq. 1 with D normalised
    d = np.where(fov, 0.3, 1.0)
    expected = R0 * d / (R0 * d).sum()
    assert np.allclose(pd.R, expected)


@pytest.mark.parametrize("f1", [0.1, 0.31, 0.5, 0.9])
def test_a_miss_never_makes_the_view_more_likely(tiny_scene, f1):
    # with the paper's d_out = F1, a detector with F1 < 0.5 pushed belief *into* the view
    # at every step without a detection, until PD exited there with nothing detected
    pd = make_pd(tiny_scene, model="floor", f1=f1, c=1000)
    fov = tiny_scene.L[0]
    R0 = pd.R.copy()
    for _ in range(5):
        assert pd.update(no_det(tiny_scene, 0)) is None
    assert (pd.R[fov] < R0[fov]).all() and (pd.R[~fov] > R0[~fov]).all()


def test_detection_raises_probability_near_the_detection(tiny_scene):
    pd = make_pd(tiny_scene, model="floor", f1=0.7, c=100)  # high threshold: no exit, just the update
    pose = 0
    loc = int(np.flatnonzero(tiny_scene.L[pose])[0])
    before = pd.R.copy()
    assert pd.update(det_at(tiny_scene, pose, loc)) is None
    assert np.isclose(pd.R.sum(), 1.0)
    assert pd.R[loc] > before[loc]
    assert pd.R[loc] == pd.R[tiny_scene.L[pose]].max()
    assert (pd.R[~tiny_scene.L[pose]] < before[~tiny_scene.L[pose]]).all()


def test_exit_when_a_location_in_view_reaches_tau(tiny_scene):
    pd = make_pd(tiny_scene, model="floor", f1=0.7, c=2)
    assert pd.tau == pytest.approx(2 / tiny_scene.k)
    pose = 0
    loc = int(np.flatnonzero(tiny_scene.L[pose])[0])
    ex = None
    for _ in range(5):
        ex = pd.update(det_at(tiny_scene, pose, loc))
        if ex:
            break
    assert ex is not None and ex.location == loc and ex.reason == "probability"
    assert pd.R[loc] >= pd.tau


def test_floor_means_no_permanent_zero(tiny_scene):
    pd = make_pd(tiny_scene, model="floor", f1=1.0)  # perfect detector: d_in = ε, never 0
    for _ in range(20):
        pd.update(no_det(tiny_scene, 0))
    assert (pd.R > 0).all() and np.isfinite(pd.R).all()


def test_f1_from_calibration_file(tiny_scene, tmp_path):
    f = tmp_path / "calib.json"
    f.write_text(json.dumps({"classes": {"1": {"f1": 0.42}}, "mean": {"f1": 0.6}}))
    pd = make_pd(tiny_scene, model="floor", calibration=f)
    assert pd.f1 == pytest.approx(0.42)
    assert pd.describe()["f1_source"] == str(f)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DatasetError, match="bad.json"):
        make_pd(tiny_scene, model="floor", calibration=bad)


# --------------------------------------------------------------------------- derived model
def calib_file(tmp_path, *, recall=0.6, fp_rate=0.1, sigma=0.2, repeat=None, bins=None, name="c.json"):
    search = {"recall": recall, "fp_rate": fp_rate, "sigma": sigma, "precision": 0.5,
              "frames_in_view": 100, "frames_out_of_view": 100}
    if bins is not None:
        search["recall_by_distance"] = bins
    if repeat is not None:
        search["fp_repeat"] = {"radius": 0.5, "pairs": 10, "repeat": repeat, "independent": 0.01}
    f = tmp_path / name
    f.write_text(json.dumps({"classes": {"1": {"f1": 0.5}}, "mean": {"f1": 0.5}, "search": search}))
    return f


@pytest.mark.parametrize("r", [0.1, 0.28, 0.6, 0.95])
def test_a_miss_multiplies_the_view_by_exactly_one_minus_recall(tiny_scene, tmp_path, r):
    pd = make_pd(tiny_scene, calibration=calib_file(tmp_path, recall=r))
    fov = tiny_scene.L[0]
    R0 = pd.R.copy()
    assert pd.update(no_det(tiny_scene, 0)) is None
    expected = R0 * np.where(fov, 1 - r, 1.0)
    assert np.allclose(pd.R, expected / expected.sum())
    # before normalising: in-view mass × (1 − r), the rest × 1
    d = pd.D
    assert np.allclose(d[fov] / d[~fov][0], 1 - r)


def test_a_detection_follows_the_derivation(tiny_scene, tmp_path):
    r, f, sigma = 0.6, 0.1, 0.2
    pd = make_pd(tiny_scene, calibration=calib_file(tmp_path, recall=r, fp_rate=f, sigma=sigma), confidence=1.0)
    pose = 0
    fov = tiny_scene.L[pose]
    F = np.flatnonzero(fov)
    m = int(F[0])
    pd.update(det_at(tiny_scene, pose, m))
    x = tiny_scene.locations
    g = np.exp(-0.5 * np.sum((x[F][:, None] - x[F][None]) ** 2, axis=2) / sigma ** 2)  # g[m', j]
    K = g[0] / g.sum(axis=0)  # K(m, j) for j in F
    fp = f / len(F)
    want = np.full(tiny_scene.k, fp)
    want[F] = r * K + (1 - r) * fp
    assert np.allclose(pd.D, want / want.sum())
    # the floor is the false-positive term: d_out / d_m = f/|F| / (r K(m,m) + (1 − r) f/|F|)
    assert pd.D[~fov][0] / pd.D[m] == pytest.approx(fp / (r * K[0] + (1 - r) * fp))


def test_no_false_positives_means_no_floor(tiny_scene, tmp_path):
    pd = make_pd(tiny_scene, calibration=calib_file(tmp_path, recall=0.97, fp_rate=0.0, sigma=0.0))
    pose = 0
    m = int(np.flatnonzero(tiny_scene.L[pose])[0])
    ex = pd.update(det_at(tiny_scene, pose, m))
    assert (pd.D[~tiny_scene.L[pose]] == 0).all()
    assert pd.R[m] == pytest.approx(1.0)
    assert ex is not None and ex.location == m  # one detection of a detector without FPs settles it


def test_gt_uses_its_shipped_calibration(tiny_scene):
    pd = make_pd(tiny_scene)
    dm = pd.describe()["detection_model"]
    assert dm["fp_rate"] == 0.0 and 0.9 < dm["recall"] <= 1.0
    assert dm["source"].endswith("gt.json")


def test_sticky_repeats_count_less(tiny_scene, tmp_path):
    pose = 0
    m = int(np.flatnonzero(tiny_scene.L[pose])[0])
    cal = calib_file(tmp_path, recall=0.5, fp_rate=0.2, sigma=0.2, repeat=0.4)
    ind = make_pd(tiny_scene, calibration=cal, repeats="independent", confidence=1.0)
    sticky = make_pd(tiny_scene, calibration=cal, repeats="sticky", confidence=1.0)
    for pd in (ind, sticky):
        pd.update(det_at(tiny_scene, pose, m))
    assert np.allclose(ind.R, sticky.R)  # the first detection is the same evidence
    for pd in (ind, sticky):
        pd.update(det_at(tiny_scene, pose, m))
    assert sticky.R[m] < ind.R[m]
    # the repeat's false-positive likelihood is ρ spread over the places near m in view
    F = np.flatnonzero(tiny_scene.L[pose])
    assert sticky.D[~tiny_scene.L[pose]][0] / sticky.D.sum() == pytest.approx(sticky.D[~tiny_scene.L[pose]][0])
    raw = sticky._derived_likelihood(det_at(tiny_scene, pose, m))
    n_near = int((sticky.repeat_near[m] & tiny_scene.L[pose]).sum())
    assert n_near == 2 and raw[~tiny_scene.L[pose]][0] == pytest.approx(0.4 / n_near)
    assert ind._derived_likelihood(det_at(tiny_scene, pose, m))[~tiny_scene.L[pose]][0] == pytest.approx(0.2 / len(F))


def test_recall_by_distance_scales_the_class_recall(tiny_scene, tmp_path):
    bins = [{"min": 0.0, "max": 1.0, "frames": 50, "recall": 0.9},
            {"min": 1.0, "max": None, "frames": 50, "recall": 0.3}]
    pd = make_pd(tiny_scene, calibration=calib_file(tmp_path, recall=0.6, bins=bins))
    obs = no_det(tiny_scene, 0)
    r = pd.recall_in_view(obs)
    dist = np.hypot(*(tiny_scene.locations - tiny_scene.poses[0, :2]).T)
    assert np.allclose(r[dist < 1.0], 0.9) and np.allclose(r[dist >= 1.0], 0.3)


def test_posterior_exit_and_paper_tau(tiny_scene, tmp_path):
    cal = calib_file(tmp_path, recall=0.6, fp_rate=0.05, sigma=0.01)
    pose = 0
    m = int(np.flatnonzero(tiny_scene.L[pose])[0])
    strict = make_pd(tiny_scene, calibration=cal, confidence=0.999)
    assert strict.update(det_at(tiny_scene, pose, m)) is None  # one detection is not enough here
    tau = make_pd(tiny_scene, calibration=cal, exit="tau", c=2)
    assert tau.update(det_at(tiny_scene, pose, m)) is not None  # c/k (small k here: c = 2) at once


def test_paper_model_is_the_literal_rule(tiny_scene):
    pd = make_pd(tiny_scene, model="paper", f1=0.8, c=1000)
    fov = tiny_scene.L[0]
    pd.update(no_det(tiny_scene, 0))
    d = np.where(fov, 0.8, 0.2)
    assert np.allclose(pd.D, d / d.sum())
    pd.update(det_at(tiny_scene, 0, int(np.flatnonzero(fov)[0])))
    assert (pd.D[~fov] == 0).all()


@pytest.mark.parametrize("content, field", [
    ({"classes": {"1": {"f1": float("nan")}}}, "classes.1.f1"),
    ({"classes": {"1": {"f1": -3}}}, "classes.1.f1"),
    ({"classes": {"1": {"f1": 0.5}}, "search": {"recall": 1.5, "fp_rate": 0.1}}, "search.recall"),
    ({"classes": {"1": {"f1": 0.5}}, "search": {"recall": 0.5, "fp_rate": 0.1, "sigma": -1}}, "search.sigma"),
    ([], "expected an object"),
])
def test_bad_calibration_values_are_one_line_errors(tiny_scene, tmp_path, content, field):
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(content).replace("NaN", "NaN"))
    with pytest.raises(DatasetError, match=field.replace(".", r"\.")):
        make_pd(tiny_scene, calibration=f)


def test_binary_calibration_file(tiny_scene, tmp_path):
    f = tmp_path / "bin.json"
    f.write_bytes(bytes(range(256)))
    with pytest.raises(DatasetError, match="not a text"):
        make_pd(tiny_scene, calibration=f)


def test_old_calibration_without_search_statistics(tiny_scene, tmp_path):
    f = tmp_path / "old.json"
    f.write_text(json.dumps({"classes": {"1": {"f1": 0.42}}, "mean": {"f1": 0.6}}))
    with pytest.raises(DatasetError, match="re-run"):
        make_pd(tiny_scene, calibration=f)


def test_score_likelihood_ratio_scales_the_true_detection_term(tiny_scene, tmp_path):
    from avskit.formats.calibration import score_ratios

    bins = [{"min": 0.9, "max": 0.99, "tp": 9, "fp": 29}, {"min": 0.99, "max": 1.0, "tp": 29, "fp": 9}]
    ratios = score_ratios(bins)
    # add-one smoothing: (9+1)/(38+2) / ((29+1)/(38+2)) = 1/3 and its inverse
    assert ratios[0][2] == pytest.approx(1 / 3) and ratios[1][2] == pytest.approx(3.0)
    assert score_ratios([{"min": 0.9, "max": 1.0, "tp": 5, "fp": 0}]) == ()  # no FPs: nothing to weigh
    f = calib_file(tmp_path, recall=0.5, fp_rate=0.1, sigma=0.2)
    data = json.loads(f.read_text())
    data["search"]["score_bins"] = bins
    f.write_text(json.dumps(data))
    pose = 0
    fov = tiny_scene.L[pose]
    m = int(np.flatnonzero(fov)[0])
    weak, strong = (make_pd(tiny_scene, calibration=f, confidence=1.0, scores="true") for _ in range(2))
    plain = make_pd(tiny_scene, calibration=f, confidence=1.0, scores="false")
    hi = Observation(pose, (Detection((0, 0, 5, 5), 0.999, 1, tuple(tiny_scene.locations[m]), m),), fov)
    lo = Observation(pose, (Detection((0, 0, 5, 5), 0.92, 1, tuple(tiny_scene.locations[m]), m),), fov)
    d_hi, d_lo, d_plain = (pd._derived_likelihood(o) for pd, o in ((strong, hi), (weak, lo), (plain, hi)))
    fp = 0.1 / fov.sum()
    # in view: r·λ·K + (1 − r)·f/|F|; out of view: f/|F|, whatever the score
    assert d_hi[~fov][0] == d_lo[~fov][0] == pytest.approx(fp)
    assert (d_hi[m] - 0.5 * fp) == pytest.approx(9 * (d_lo[m] - 0.5 * fp))
    assert (d_plain[m] - 0.5 * fp) == pytest.approx((d_hi[m] - 0.5 * fp) / 3)


def test_deadline_exits_at_the_most_probable_location(tiny_scene, tmp_path):
    pd = make_pd(tiny_scene, calibration=calib_file(tmp_path, recall=0.3, fp_rate=0.1), deadline=3)
    fov = tiny_scene.L[0]
    for step in range(3):  # the start pose, then moves 1 and 2: no exit
        assert pd.update(no_det(tiny_scene, 0)) is None
    ex = pd.update(no_det(tiny_scene, 0))  # move 3: out of time
    assert ex is not None and ex.reason == "deadline"
    assert ex.location == int(np.argmax(pd.R)) and not fov[ex.location]  # the misses moved mass out of view
    never = make_pd(tiny_scene, calibration=calib_file(tmp_path, recall=0.3, fp_rate=0.1), deadline=0)
    assert all(never.update(no_det(tiny_scene, 0)) is None for _ in range(50))


def test_sticky_both_misses_wear_a_fired_place_down_by_1_minus_r_over_1_minus_rho(tiny_scene, tmp_path):
    cal = calib_file(tmp_path, recall=0.5, fp_rate=0.2, sigma=0.2, repeat=0.4)
    pd = make_pd(tiny_scene, calibration=cal, repeats="sticky-both", confidence=1.0)
    pose = 0
    m = int(np.flatnonzero(tiny_scene.L[pose])[0])
    pd.update(det_at(tiny_scene, pose, m))
    raw = pd._derived_likelihood(no_det(tiny_scene, pose))
    r = pd.recall_in_view(no_det(tiny_scene, pose))
    fov = tiny_scene.L[pose]
    near = fov & pd.repeat_near[:, m]
    assert near[m] and np.allclose(raw[near], (1 - r[near]) / (1 - 0.4))
    assert np.allclose(raw[fov & ~near], 1 - r[fov & ~near]) and np.all(raw[~fov] == 1.0)
    plain = make_pd(tiny_scene, calibration=cal, repeats="sticky", confidence=1.0)
    plain.update(det_at(tiny_scene, pose, m))
    assert np.allclose(plain._derived_likelihood(no_det(tiny_scene, pose))[fov], 1 - r[fov])


def test_exit_shortcut_never_changes_the_exit(tiny_scene, tmp_path):
    """The exit test skips the k × k neighbourhood product when the largest neighbourhood
    cannot hold the confidence; on concentrated and diffuse posteriors alike the exits are
    those of the full computation."""
    cal = calib_file(tmp_path, recall=0.6, fp_rate=0.05, sigma=0.01)
    rng = np.random.default_rng(0)
    fast, full = make_pd(tiny_scene, calibration=cal, confidence=0.9), make_pd(tiny_scene, calibration=cal, confidence=0.9)
    full._may_reach = lambda thr: True
    k, n_exits, n_skipped = tiny_scene.k, 0, 0
    for trial in range(300):
        R = rng.dirichlet(np.full(k, 0.05 if trial % 2 else 5.0))
        if trial % 3 == 0:  # all the mass near one location, just above or below the confidence
            j = int(rng.integers(k))
            near = full.near[j] > 0
            R = np.where(near, R, 0.0) * (0.9 + rng.uniform(-0.01, 0.01)) / np.where(near, R, 0.0).sum() + \
                np.where(near, 0.0, R) * 0.1 / np.where(near, 0.0, R).sum()
        pose = int(rng.integers(tiny_scene.n))
        for pd in (fast, full):
            pd.R, pd.moves = R.copy(), 0
        a, b = fast._exit(no_det(tiny_scene, pose)), full._exit(no_det(tiny_scene, pose))
        assert a == b
        n_exits += a is not None
        n_skipped += not fast._may_reach(0.9)
    assert n_exits > 5 and n_skipped > 100  # both branches taken


def test_prob_termination_exposes_its_posterior_only_when_calibrated(tiny_scene):
    det = get_registry().create("detector", "gt")
    target = next(iter(tiny_scene.targets.values()))
    for model, expected in (("derived", True), ("paper", False)):
        term = get_registry().create("termination", "prob", {"model": model})
        term.reset(tiny_scene, target, det)
        term.update(no_det(tiny_scene, 0))
        post = term.posterior()
        assert (post is not None) == expected
        if expected:
            assert post.shape == (tiny_scene.k,) and abs(post.sum() - 1) < 1e-9
    assert get_registry().create("termination", "detection").posterior() is None


def test_revisits_skip_counts_a_pose_once_and_count_every_time(tiny_scene, tmp_path):
    cal = calib_file(tmp_path, recall=0.5, fp_rate=0.2, sigma=0.2, repeat=0.4)
    m = int(np.flatnonzero(tiny_scene.L[0])[0])
    other = next(p for p in range(1, tiny_scene.n) if tiny_scene.L[p].any() and
                 not np.array_equal(tiny_scene.L[p], tiny_scene.L[0]))
    skip = make_pd(tiny_scene, calibration=cal, revisits="skip", confidence=1.0, deadline=3)
    count = make_pd(tiny_scene, calibration=cal, confidence=1.0, deadline=3)  # the default
    for pd in (skip, count):
        pd.update(det_at(tiny_scene, 0, m))
    assert np.allclose(skip.R, count.R)
    after_first = skip.R.copy()
    for pd in (skip, count):
        assert pd.update(det_at(tiny_scene, 0, m)) is None  # the same frame again
    assert np.array_equal(skip.R, after_first)  # nothing new counted
    assert count.R[m] != pytest.approx(after_first[m])  # the paper's product counts it again
    skip.update(no_det(tiny_scene, other))  # a new pose is evidence
    assert not np.allclose(skip.R, after_first)
    assert skip.update(no_det(tiny_scene, other)).reason == "deadline"  # move 3: revisits use up time too


def test_revisits_rejects_unknown_values(tiny_scene):
    from avskit.errors import OptionError
    with pytest.raises(OptionError, match="revisits"):
        make_pd(tiny_scene, revisits="sometimes")
