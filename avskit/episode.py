"""One episode of Active Visual Search: the step loop of DESIGN §1.

``run_episode`` alternates detect → terminate? → belief update → plan for at most
``max_moves`` moves (exploration and docking together, the AVD protocol), then docks.
Nothing here reads files: frames come from the Scene's lazy FrameSource.
"""
from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from .interfaces import (SCORE_THRESHOLD, BeliefStep, BeliefUpdater, Detection, Detector,
                         DockingStrategy, Exit, Observation, Planner, TerminationRule)
from .scene import Scene, Target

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
        return {k: getattr(self, k).describe() for k in ("planner", "belief", "termination", "docking", "detector")}


@dataclass
class EpisodeRecord:
    """What happened in one episode; metrics are computed from these after the run.

    ``path_length`` counts moves (the AVDB scorer's ``len(path)``); ``poses`` has one
    more entry (the start). ``error_type`` is None on success, else ``localisation``
    (exit with the target not in the FOV), ``docking`` (target in FOV at exit, destination
    not reached) or ``other`` (step limit before any exit).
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

    @property
    def path_length(self) -> int:
        return len(self.actions)

    def to_json(self) -> dict:
        d = asdict(self)
        d["path_length"] = self.path_length
        return d

    @classmethod
    def from_json(cls, d: dict) -> "EpisodeRecord":
        names = {f for f in cls.__dataclass_fields__}
        return cls(**{k: v for k, v in d.items() if k in names})


def episode_seed(global_seed: int, scene: str, target: int, start: int) -> int:
    """One seed per episode from (global seed, scene, target, start): results do not
    depend on worker count or order (DESIGN §5)."""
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
        self.illegal = False
        self.on_step = on_step

    def step(self, action: int) -> None:
        """Execute one real move; an impossible move keeps the pose (and costs a move)."""
        if self.moves_left <= 0:
            raise RuntimeError("no moves left")
        nxt = int(self.scene.next_pose[self.pose, action])
        if nxt < 0:
            self.illegal = True
            nxt = self.pose
        self.pose = nxt
        self.moves_left -= 1
        self.actions.append(int(action))
        self.poses.append(nxt)
        self.visited[nxt] = True

    def observe(self) -> Observation:
        """Run the detector at the current pose; keep confident target boxes, localised."""
        raw = self.detector.detect(self.scene, self.pose, self.target)
        kept = sorted((d for d in raw if d.score >= self.score_threshold), key=lambda d: -d.score)
        fov = self.scene.L[self.pose]
        dets = tuple(self._localised(d) for d in kept)
        # o = 1 only for a detection localised inside the FOV (DESIGN §1): one seen
        # beyond the visibility range cannot be a location of the current view.
        dets = tuple(d for d in dets if d.location >= 0 and fov[d.location])
        return Observation(self.pose, dets, fov)

    def _localised(self, d: Detection) -> Detection:
        if d.point is not None and d.location >= 0:
            return d
        if d.point is not None:
            return Detection(d.box, d.score, d.instance_id, d.point, nearest_location(self.scene, d.point))
        from .localisation import localise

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
                score_threshold: float = SCORE_THRESHOLD, on_step: StepHook | None = None) -> EpisodeRecord:
    """Run one episode and return its record.

    ``on_step`` (optional) receives a dict per real step — pose, observation, particles,
    termination state — for visualisation; it does not change the outcome.
    """
    if not isinstance(target, Target):
        target = scene.target(target)
    rng = np.random.default_rng(seed)
    c = components
    env = EpisodeEnv(scene, target, start, c.detector, max_moves, score_threshold)
    c.detector.reset(scene, target, rng)
    c.termination.reset(scene, target, c.detector)
    c.planner.reset(scene, start, rng)

    obs = env.observe()
    history = [obs]
    n_detected = int(obs.detected)
    exit_: Exit | None = c.termination.update(obs)
    particles = c.belief.reset(scene, obs, rng) if exit_ is None else None
    _hook(on_step, env, obs, particles, c, "explore")

    while exit_ is None and env.moves_left > 0:
        action = c.planner.plan(particles, env.pose, env.visited, rng)
        env.step(action)
        obs = env.observe()
        history.append(obs)
        n_detected += int(obs.detected)
        exit_ = c.termination.update(obs)
        tree_particles = c.planner.observe(action, obs.detected)
        if exit_ is None:
            particles = c.belief.update(BeliefStep(action, obs, tuple(history), tree_particles), rng)
        _hook(on_step, env, obs, particles, c, "explore")
        if env.illegal:
            break

    exploration_length = len(env.actions)
    if exit_ is not None:
        exit_pose = env.pose
        outcome = c.docking.dock(env, exit_) if env.moves_left > 0 else "step_limit"
        _hook(on_step, env, None, None, c, "docked")
    else:
        exit_pose, outcome = -1, "none"

    success = (not env.illegal) and env.pose in set(int(p) for p in target.destinations)
    if success:
        error = None
    elif exit_ is None or env.illegal:
        error = "other"
    elif scene.L[exit_pose, target.location]:
        error = "docking"
    else:
        error = "localisation"
    return EpisodeRecord(
        scene=scene.name, target=target.instance_id, target_name=target.name, start=int(start),
        method=method, seed=int(seed), poses=env.poses, actions=env.actions,
        exploration_length=exploration_length, docking_length=len(env.actions) - exploration_length,
        exit_reason="termination" if exit_ is not None else "step_limit",
        exit_location=exit_.location if exit_ is not None else -1, docking_outcome=outcome,
        success=bool(success), error_type=error,
        shortest_path_length=scene.shortest_path_length(target, start), detections=n_detected)


def _hook(on_step, env, obs, particles, c, phase):
    if on_step is None:
        return
    on_step({"phase": phase, "pose": env.pose, "moves": len(env.actions), "observation": obs,
             "particles": None if particles is None else np.array(particles),
             "termination": c.termination.state()})
