"""One episode of Active Visual Search: the step loop of docs/design.md §1.

``run_episode`` alternates detect → terminate? → belief update → plan for at most
``max_moves`` moves (exploration and docking together, the AVD protocol), then docks.
Nothing here reads files: frames come from the Scene's lazy FrameSource.

Every value a component returns passes a check of :mod:`avskit.episode.checks` on its way in.
"""
from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass
from typing import Any, Callable, ClassVar

import numpy as np

from avskit.interfaces import (SCORE_THRESHOLD, SLOTS, BeliefStep, BeliefUpdater, Detection, Detector,
                               DockingStrategy, Observation, Planner, TerminationRule)
from avskit.episode.checks import (DOCKING_OUTCOMES, call, check_detections, check_exit, checked_move,
                               check_particles, component_error, exit_confidence, show_value,
                               termination_posterior)
from avskit.scene import Scene, Target

#: the AVD protocol's move limit (exploration + docking)
MAX_MOVES = 200


@dataclass
class Components:
    """The five per-episode components of a method (the Scene comes separately)."""

    planner: Planner
    belief: BeliefUpdater
    termination: TerminationRule
    docking: DockingStrategy
    detector: Detector

    def describe(self) -> dict:
        return {k: getattr(self, k).describe() for k in SLOTS}


@dataclass
class EpisodeRecord:
    """What happened in one episode; metrics are computed from these after the run.

    ``path_length`` counts moves (the AVDB scorer's ``len(path)``); ``poses`` has one
    more entry (the start). ``error_type`` is None on success, else ``localisation``
    (exit with the target not in the FOV), ``docking`` (target in FOV at exit, destination
    not reached) or ``other`` (step limit before any exit). An impossible move is not an
    outcome: it is the planner's or docking strategy's :class:`ComponentError`.
    """

    scene: str
    target: int
    target_name: str
    start: int
    method: str
    seed: int
    poses: list[int]
    actions: list[int]
    exploration_length: int
    docking_length: int
    exit_reason: str  # "termination" or "step_limit"
    exit_location: int  # believed location at exit, −1 if none
    docking_outcome: str  # "reached", "no_path", "step_limit", "none"
    success: bool
    error_type: str | None
    shortest_path_length: int
    detections: int = 0  # real steps with a confident detection of the target
    #: ``--map unknown`` only (None, and absent from the JSON, with a known map): the map
    #: mode and the share of the map explored when the episode ended (docs/method.md §3)
    map: str | None = None
    explored_share: float | None = None
    #: the termination rule's posterior mass at its exit location (:attr:`Exit.confidence`;
    #: None, and absent from the JSON, for a rule without a posterior or no exit)
    exit_confidence: float | None = None
    #: fields absent from the JSON when None: a record without them is the one it always was
    OPTIONAL: ClassVar[tuple[str, ...]] = ("map", "explored_share", "exit_confidence")

    @property
    def path_length(self) -> int:
        return len(self.actions)

    def to_json(self) -> dict:
        d = asdict(self)
        for key in self.OPTIONAL:
            if d[key] is None:
                del d[key]
        d["path_length"] = self.path_length
        return d

    @classmethod
    def from_json(cls, d: dict) -> "EpisodeRecord":
        names = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in d.items() if k in names})


def episode_seed(global_seed: int, scene: str, target: int, start: int) -> int:
    """One seed per episode from (global seed, scene, target, start): results do not
    depend on worker count or order (docs/design.md §4)."""
    ss = np.random.SeedSequence([int(global_seed) & 0xFFFFFFFF, zlib.crc32(scene.encode()),
                                 int(target) & 0xFFFFFFFF, int(start) & 0xFFFFFFFF])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


class EpisodeEnv:
    """The agent's real world: pose, move budget, trajectory, and perception.

    Docking strategies drive it through :meth:`step` and :meth:`observe`.
    """

    def __init__(self, scene: Scene, target: Target, start: int, detector: Detector,
                 max_moves: int, score_threshold: float = SCORE_THRESHOLD,
                 on_step: Callable[["EpisodeEnv"], None] | None = None) -> None:
        self.scene, self.target, self.detector = scene, target, detector
        self.pose = int(start)
        self.moves_left = int(max_moves)
        self.poses = [int(start)]
        self.actions: list[int] = []
        self.visited = np.zeros(scene.n, dtype=bool)
        self.visited[start] = True
        self.score_threshold = score_threshold
        self.on_step = on_step
        #: (kind, component) whose actions :meth:`step` receives: the planner, then the docker
        self.mover: tuple[str, Any] = ("planner", None)

    def step(self, action: int) -> None:
        """Execute one real move; anything but a legal action index at this pose, or a move
        past the budget, is the mover's :class:`ComponentError`."""
        checked_move(self, action, self.scene, self.scene)

    def observe(self) -> Observation:
        """Run the detector at the current pose; keep confident target boxes, localised."""
        raw = call("detector", self.detector, "detect", self.scene, self.pose, self.target)
        raw = check_detections(self.detector, raw, self.scene)
        kept = sorted((d for d in raw if d.score >= self.score_threshold), key=lambda d: -d.score)
        fov = self.scene.L[self.pose]
        dets = tuple(self._localised(d) for d in kept)
        # o = 1 only for a detection localised inside the FOV (docs/design.md §1): one seen
        # beyond the visibility range cannot be a location of the current view.
        dets = tuple(d for d in dets if d.location >= 0 and fov[d.location])
        return Observation(self.pose, dets, fov)

    def _localised(self, d: Detection) -> Detection:
        if d.point is not None and d.location >= 0:
            return d
        if d.point is not None:
            return Detection(d.box, d.score, d.instance_id, d.point, nearest_location(self.scene, d.point))
        from avskit.scene.localisation import localise

        point, loc = localise(self.scene, self.pose, d.box)
        if point is None:
            return Detection(d.box, d.score, d.instance_id, None, -1)
        return Detection(d.box, d.score, d.instance_id, (float(point[0]), float(point[1])), int(loc))


def nearest_location(scene: Scene, point) -> int:
    """Index of the candidate location nearest to a map point."""
    d = scene.locations - np.asarray(point, dtype=float)[None, :2]
    return int(np.argmin(np.einsum("ij,ij->i", d, d)))


StepHook = Callable[[dict], None]


def run_episode(scene: Scene, target: Target | int | str, start: int, components: Components,
                *, seed: int, method: str = "custom", max_moves: int = MAX_MOVES,
                score_threshold: float = SCORE_THRESHOLD, on_step: StepHook | None = None,
                map_mode: str = "known", map_params=None) -> EpisodeRecord:
    """Run one episode and return its record.

    ``on_step`` (optional) receives a dict per real step — pose, observation, particles,
    termination state — for visualisation; it does not change the outcome. ``map_mode``:
    ``known``, or ``unknown`` (the map built online, :mod:`avskit.episode.mapping`, with
    ``map_params``, an :class:`~avskit.scene.online_map.OnlineMapParams`).
    """
    if not isinstance(target, Target):
        target = scene.target(target)
    if map_mode != "known":  # the map built online (checks the mode)
        from avskit.episode.unknown import run_episode_unknown

        return EpisodeRecord(**run_episode_unknown(scene, target, start, components, seed=seed, method=method,
                                                   max_moves=max_moves, score_threshold=score_threshold,
                                                   on_step=on_step, params=map_params, map_mode=map_mode,
                                                   failure=failure_type))
    rng = np.random.default_rng(seed)
    c = components
    env = EpisodeEnv(scene, target, start, c.detector, max_moves, score_threshold)
    env.mover = ("planner", c.planner)
    call("detector", c.detector, "reset", scene, target, rng)
    call("termination", c.termination, "reset", scene, target, c.detector)
    call("planner", c.planner, "reset", scene, start, rng)
    call("planner", c.planner, "attach", target, c.detector, c.termination)

    obs = env.observe()
    history = [obs]
    n_detected = int(obs.detected)
    exit_ = check_exit(c.termination, call("termination", c.termination, "update", obs), scene)
    particles = None
    if exit_ is None:
        particles = check_particles(c.belief, call("belief", c.belief, "reset", scene, obs, rng), scene, "reset")
    _hook(on_step, env, obs, particles, c, "explore")

    while exit_ is None and env.moves_left > 0:
        action = call("planner", c.planner, "plan", particles, env.pose, env.visited, rng)
        env.step(action)
        action = env.actions[-1]
        obs = env.observe()
        history.append(obs)
        n_detected += int(obs.detected)
        exit_ = check_exit(c.termination, call("termination", c.termination, "update", obs), scene)
        tree_particles = call("planner", c.planner, "observe", action, obs.detected)
        if tree_particles is not None:
            tree_particles = check_particles(c.planner, tree_particles, scene, "observe", kind="planner",
                                             allow_empty=True)
        if exit_ is None:
            step = BeliefStep(action, obs, tuple(history), tree_particles, termination_posterior(c.termination))
            particles = check_particles(c.belief, call("belief", c.belief, "update", step, rng), scene, "update")
        _hook(on_step, env, obs, particles, c, "explore")

    exploration_length = len(env.actions)
    if exit_ is not None:
        exit_pose = env.pose
        env.mover = ("docking", c.docking)
        if env.moves_left > 0:
            outcome = call("docking", c.docking, "dock", env, exit_)
            if outcome not in DOCKING_OUTCOMES:
                raise component_error("docking", c.docking, f"returned {show_value(outcome)} from dock(); "
                                      f"expected one of {', '.join(DOCKING_OUTCOMES)}")
        else:
            outcome = "step_limit"
        _hook(on_step, env, None, None, c, "docked")
    else:
        exit_pose, outcome = -1, "none"

    success = env.pose in set(int(p) for p in target.destinations)
    error = failure_type(scene, target, success, exit_ is not None, exit_pose)
    return EpisodeRecord(
        scene=scene.name, target=target.instance_id, target_name=target.name, start=int(start),
        method=method, seed=int(seed), poses=env.poses, actions=env.actions,
        exploration_length=exploration_length, docking_length=len(env.actions) - exploration_length,
        exit_reason="termination" if exit_ is not None else "step_limit",
        exit_location=exit_.location if exit_ is not None else -1, docking_outcome=outcome, success=bool(success),
        error_type=error, shortest_path_length=scene.shortest_path_length(target, start), detections=n_detected,
        exit_confidence=exit_confidence(exit_))


def failure_type(scene: Scene, target: Target, success: bool, stopped: bool, stop_pose: int) -> str | None:
    """The record's ``error_type``: None for a success; ``other`` when the agent never
    stopped (the move limit, an impossible move); else ``docking`` when the target was in
    view where it stopped, ``localisation`` when it was not."""
    if success:
        return None
    if not stopped:
        return "other"
    return "docking" if scene.L[stop_pose, target.location] else "localisation"


def _hook(on_step, env, obs, particles, c, phase):
    if on_step is None:
        return
    on_step({"phase": phase, "pose": env.pose, "moves": len(env.actions), "observation": obs,
             "particles": None if particles is None else np.array(particles),
             "termination": c.termination.state()})
