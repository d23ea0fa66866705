"""The step loop of ``--map unknown`` (:mod:`avskit.episode.mapping` says what the agent knows).

The same loop as :func:`avskit.episode.runner.run_episode` — detect → terminate? → belief
update → plan, then docking — with the components given the partial scene of a
:class:`~avskit.episode.mapping.MapSession` and brought onto a rebuilt one by replay.
The detector, success and the failure type use the real scene.
"""
from __future__ import annotations

import numpy as np

from avskit.episode.checks import (DOCKING_OUTCOMES, call, check_detections, check_exit, checked_move,
                                   check_particles, component_error, exit_confidence, show_value,
                                   termination_posterior)
from avskit.episode.mapping import MapSession, RawObservation, full_map_cells, target_spec
from avskit.interfaces import BeliefStep, Detection, Exit, Observation
from avskit.scene import Scene, Target


class MappedEnv:
    """The agent's real world with an unknown map: moves are checked against the partial
    scene (the edges the agent knows), frames feed the map, detections are localised in the
    current view. Docking strategies drive it like :class:`~avskit.episode.runner.EpisodeEnv`."""

    def __init__(self, session: MapSession, target: Target, start: int, detector, max_moves: int,
                 score_threshold: float) -> None:
        self.session, self.target, self.detector = session, target, detector
        self.real = session.real
        self.pose = int(start)
        self.moves_left = int(max_moves)
        self.poses = [int(start)]
        self.actions: list[int] = []
        self.visited = np.zeros(self.real.n, dtype=bool)
        self.visited[start] = True
        self.score_threshold = score_threshold
        self.mover = ("planner", None)
        self.raw: list[RawObservation] = []
        self.rebuilt = False

    @property
    def scene(self) -> Scene:
        """The partial scene the agent knows (frozen while docking)."""
        return self.session.view

    def step(self, action: int) -> None:
        """A move checked against the partial scene, made in the real one."""
        nxt = checked_move(self, action, self.scene, self.real)
        self.session.arrive(nxt)
        #: whether the view was rebuilt by this move (never while docking: it is frozen then)
        self.rebuilt = self.session.refresh()

    def look(self) -> RawObservation:
        """Run the detector on the real frame; the confident target boxes with their map points."""
        raw = call("detector", self.detector, "detect", self.real, self.pose, self.target)
        raw = check_detections(self.detector, raw, self.real)
        kept = sorted((d for d in raw if d.score >= self.score_threshold), key=lambda d: -d.score)
        dets = []
        for d in kept:
            point = d.point
            if point is None:
                from avskit.scene.localisation import localise

                point, _ = localise(self.real, self.pose, d.box)
            if point is not None:
                dets.append(Detection(d.box, d.score, d.instance_id, (float(point[0]), float(point[1])), -1))
        obs = RawObservation(self.pose, tuple(dets))
        self.raw.append(obs)
        return obs

    def observe(self) -> Observation:
        return self.session.express(self.look())


def mapped_env(scene: Scene, target: Target, start: int, detector, max_moves: int,
               score_threshold: float, params=None) -> MappedEnv:
    """A :class:`MappedEnv` with a fresh :class:`MapSession` (the Gymnasium env's ``map="unknown"``)."""
    from avskit.scene.online_map import OnlineMapParams

    session = MapSession(scene, start, params or OnlineMapParams())
    return MappedEnv(session, target, start, detector, max_moves, score_threshold)


def occupancy(session: MapSession) -> np.ndarray:
    """(N, N) int8 of the map window (:func:`occupancy_shape`, padded with unknown): −1
    unknown, 0 free, 1 occupied (row = y, column = x, from the window's corner)."""
    m = session.map
    occ = np.where(m.logodds > 0, 1, 0).astype(np.int8)
    occ[~m.known()] = -1
    out = np.full(occupancy_shape(session.params), -1, np.int8)
    h, w = min(occ.shape[0], out.shape[0]), min(occ.shape[1], out.shape[1])
    out[:h, :w] = occ[:h, :w]
    return out


def occupancy_shape(params) -> tuple[int, int]:
    """The largest map window any start gives (the Gymnasium space's shape)."""
    import math

    f = params.floor
    slack = int(round(f.margin / f.resolution)) + 1
    n = int(math.ceil(2 * params.extent / f.resolution)) + 2 * slack + 2
    return n, n


def occupancy_space(scene: Scene):
    """The Gymnasium space of :func:`occupancy` (the map window's shape)."""
    from gymnasium import spaces

    from avskit.scene.online_map import OnlineMapParams

    return spaces.Box(-1, 1, occupancy_shape(OnlineMapParams()), np.int8)


def run_episode_unknown(scene: Scene, target: Target, start: int, c, *, seed: int, method: str,
                        max_moves: int, score_threshold: float, on_step=None, params=None,
                        map_mode: str = "unknown", failure=None) -> dict:
    """One episode with the map built online: the fields of ``run_episode``'s record, plus
    ``map="unknown"`` and ``explored_share`` (known cells / cells known after every frame).
    ``failure``: the runner's failure classifier (``failure_type``)."""
    from avskit.episode.mapping import check_map_mode
    from avskit.scene.online_map import OnlineMapParams

    if check_map_mode(map_mode) != "unknown":
        raise ValueError("run_episode_unknown runs map_mode='unknown' only")
    params = params or OnlineMapParams()
    rng = np.random.default_rng(seed)
    aux = np.random.default_rng([int(seed) & 0xFFFFFFFF, 0x6D6170])  # replay draws ("map")
    spec = target_spec(target)
    session = MapSession(scene, start, params)
    env = MappedEnv(session, target, start, c.detector, max_moves, score_threshold)
    env.mover = ("planner", c.planner)
    call("detector", c.detector, "reset", scene, target, rng)
    view = session.view
    call("termination", c.termination, "reset", view, spec, c.detector)
    call("planner", c.planner, "reset", view, start, rng)
    call("planner", c.planner, "attach", spec, c.detector, c.termination)

    obs = env.observe()
    history = [obs]
    n_detected = int(obs.detected)
    exit_ = check_exit(c.termination, call("termination", c.termination, "update", obs), view)
    posteriors = [_copy(termination_posterior(c.termination))]
    particles = None
    if exit_ is None:
        particles = check_particles(c.belief, call("belief", c.belief, "reset", view, obs, rng), view, "reset")
    _hook(on_step, env, obs, particles, c, "explore")

    while exit_ is None and env.moves_left > 0:
        action = call("planner", c.planner, "plan", particles, env.pose, env.visited, rng)
        env.step(action)
        action = env.actions[-1]
        rebuilt = env.rebuilt
        view = session.view
        raw = env.look()
        if rebuilt:
            history = [session.express(r) for r in env.raw]
            posteriors = _replay_termination(c, view, spec, history[:-1])
        else:
            history.append(session.express(raw))
        obs = history[-1]
        n_detected += int(obs.detected)
        exit_ = check_exit(c.termination, call("termination", c.termination, "update", obs), view)
        post = termination_posterior(c.termination)
        posteriors.append(_copy(post))
        tree_particles = _planner_after_step(c, view, spec, env, action, obs, rebuilt, aux)
        if exit_ is None:
            if rebuilt:
                _replay_belief(c, view, history, env.actions, posteriors, aux)
            step = BeliefStep(action, obs, tuple(history), tree_particles, post)
            particles = check_particles(c.belief, call("belief", c.belief, "update", step, rng), view, "update")
        _hook(on_step, env, obs, particles, c, "explore")

    exploration_length = len(env.actions)
    exit_pose, outcome = _docking_phase(c, env, session, exit_, params)
    if exit_ is not None:
        _hook(on_step, env, None, None, c, "docked")
    success = env.pose in set(int(p) for p in target.destinations)
    error = failure(scene, target, success, exit_ is not None, exit_pose)
    share = session.explored_cells() / full_map_cells(scene, params)
    return dict(
        scene=scene.name, target=target.instance_id, target_name=target.name, start=int(start),
        method=method, seed=int(seed), poses=env.poses, actions=env.actions,
        exploration_length=exploration_length, docking_length=len(env.actions) - exploration_length,
        exit_reason="termination" if exit_ is not None else "step_limit",
        exit_location=exit_.location if exit_ is not None else -1, docking_outcome=outcome,
        success=bool(success), error_type=error,
        shortest_path_length=scene.shortest_path_length(target, start), detections=n_detected,
        map="unknown", explored_share=round(float(min(share, 1.0)), 4), exit_confidence=exit_confidence(exit_))


def _docking_phase(c, env, session: MapSession, exit_, params) -> tuple[int, str]:
    """(exit pose, docking outcome). The docking strategy plans on the map known at the exit
    (the view is frozen); after a run that reached its destination the view is rebuilt and
    docking runs again towards the exit point, at most ``params.redock`` times."""
    session.frozen = True
    if exit_ is None:
        return -1, "none"
    exit_pose = env.pose
    env.mover = ("docking", c.docking)
    if env.moves_left <= 0:
        return exit_pose, "step_limit"
    outcome = _dock(c, env, exit_)
    for _ in range(params.redock):  # the map grew on the way: plan again on it
        if outcome != "reached" or env.moves_left <= 0:
            break
        session.frozen = False
        rebuilt = session.refresh()
        session.frozen = True
        j = session.nearest_real(exit_.point) if rebuilt else -1
        if j < 0:
            break
        before = len(env.actions)
        outcome = _dock(c, env, Exit(j, exit_.point, exit_.reason, exit_.confidence))
        if len(env.actions) == before and not _approach(env, exit_.point, params.approach_distance):
            break
    return exit_pose, outcome


def _approach(env, point, distance: float) -> bool:
    """No known pose nearer the exit point faces it: walk (on known edges) to the known pose
    nearest the point, if that is nearer than ``distance`` ... and than where the agent is,
    to see more of the map around it. True if the agent moved."""
    from avskit.scene.pose_graph import distances_from, shortest_actions

    v = env.scene
    pt = np.asarray(point, dtype=float)[:2]
    here = float(np.hypot(*(v.poses[env.pose, :2] - pt)))
    if here <= distance:
        return False
    reach = distances_from(v.next_pose, env.pose) > 0
    if not reach.any():
        return False
    d = np.hypot(*(v.poses[:, :2] - pt).T)
    d[~reach] = np.inf
    best = int(np.argmin(d))
    if not d[best] < here - 0.2:
        return False
    path = shortest_actions(v.next_pose, env.pose, [best]) or []
    moved = False
    for a in path:
        if env.moves_left <= 0:
            break
        env.step(a)
        moved = True
    return moved


def _planner_after_step(c, view, spec, env, action, obs, rebuilt: bool, aux):
    """The planner after a real step: reset on a rebuilt view (POMCP rebuilds its tables and
    starts a new tree: no node particles), else moved to its (a, o) child."""
    if rebuilt:
        call("planner", c.planner, "reset", view, env.pose, aux)
        call("planner", c.planner, "attach", spec, c.detector, c.termination)
        return None
    tree_particles = call("planner", c.planner, "observe", action, obs.detected)
    if tree_particles is not None:
        tree_particles = check_particles(c.planner, tree_particles, view, "observe", kind="planner",
                                         allow_empty=True)
    return tree_particles


def _dock(c, env, exit_) -> str:
    outcome = call("docking", c.docking, "dock", env, exit_)
    if outcome not in DOCKING_OUTCOMES:
        raise component_error("docking", c.docking, f"returned {show_value(outcome)} from dock(); "
                              f"expected one of {', '.join(DOCKING_OUTCOMES)}")
    return outcome


def _copy(post):
    return None if post is None else np.array(post, dtype=float)


def _replay_termination(c, view: Scene, spec: Target, history: list[Observation]) -> list:
    """Reset the termination rule on ``view`` and feed it every past observation; the
    posterior after each (for a belief that samples it)."""
    call("termination", c.termination, "reset", view, spec, c.detector)
    out = []
    for obs in history:
        check_exit(c.termination, call("termination", c.termination, "update", obs), view)
        out.append(_copy(termination_posterior(c.termination)))
    return out


def _replay_belief(c, view: Scene, history: list[Observation], actions: list[int], posteriors: list, aux) -> None:
    """Reset the belief on ``view`` and feed it every past step but the current one (which
    the caller feeds with the episode's generator)."""
    particles = call("belief", c.belief, "reset", view, history[0], aux)
    check_particles(c.belief, particles, view, "reset")
    for t in range(1, len(history) - 1):
        step = BeliefStep(actions[t - 1], history[t], tuple(history[:t + 1]), None, posteriors[t])
        check_particles(c.belief, call("belief", c.belief, "update", step, aux), view, "update")


def _hook(on_step, env, obs, particles, c, phase):
    if on_step is None:
        return
    s = env.session
    on_step({"phase": phase, "pose": env.pose, "moves": len(env.actions), "observation": obs,
             "particles": None if particles is None else np.array(particles),
             "termination": c.termination.state(), "map": {
                 "logodds": s.map.logodds.copy(), "origin": s.map.origin, "resolution": s.map.res,
                 "locations": s.view.locations.copy(), "frontier": s.view.meta["frontier"].copy(),
                 "known_poses": s.known.copy()}})
