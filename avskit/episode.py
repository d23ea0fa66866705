"""One episode of Active Visual Search: the step loop of DESIGN §1.

``run_episode`` alternates detect → terminate? → belief update → plan for at most
``max_moves`` moves (exploration and docking together, the AVD protocol), then docks.
Nothing here reads files: frames come from the Scene's lazy FrameSource.

This is the plugin boundary: every value a component returns is checked here, where the
runner receives it (a legal action index, non-empty in-range integer particles,
well-formed detections, an Exit at a known location, a docking outcome), and an exception
raised by a component is wrapped. Both become a :class:`~avskit.errors.ComponentError`
naming the component, its kind, its distribution and what it returned.
(:class:`~avskit.errors.AvskitError` raised by a component, e.g. a missing file, stays a
user error.)
"""
from __future__ import annotations

import math
import numbers
import zlib
from dataclasses import asdict, dataclass
from typing import Any, Callable

import numpy as np

from .errors import AvskitError, ComponentError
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
        self.on_step = on_step
        #: (kind, component) whose actions :meth:`step` receives: the planner, then the docker
        self.mover: tuple[str, Any] = ("planner", None)

    def step(self, action: int) -> None:
        """Execute one real move; anything but a legal action index at this pose, or a move
        past the budget, is the mover's :class:`ComponentError`."""
        kind, comp = self.mover
        if self.moves_left <= 0:
            raise component_error(kind, comp, f"asked for a move ({action!r}) with no moves left")
        a = check_action(kind, comp, action, self.scene, self.pose)
        nxt = int(self.scene.next_pose[self.pose, a])
        self.pose = nxt
        self.moves_left -= 1
        self.actions.append(a)
        self.poses.append(nxt)
        self.visited[nxt] = True

    def observe(self) -> Observation:
        """Run the detector at the current pose; keep confident target boxes, localised."""
        raw = call("detector", self.detector, "detect", self.scene, self.pose, self.target)
        raw = check_detections(self.detector, raw, self.scene)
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
    env.mover = ("planner", c.planner)
    call("detector", c.detector, "reset", scene, target, rng)
    call("termination", c.termination, "reset", scene, target, c.detector)
    call("planner", c.planner, "reset", scene, start, rng)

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
                raise component_error("docking", c.docking, f"returned {_show(outcome)} from dock(); "
                                      f"expected one of {', '.join(DOCKING_OUTCOMES)}")
        else:
            outcome = "step_limit"
        _hook(on_step, env, None, None, c, "docked")
    else:
        exit_pose, outcome = -1, "none"

    success = env.pose in set(int(p) for p in target.destinations)
    if success:
        error = None
    elif exit_ is None:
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


# --------------------------------------------------------------------------- the boundary
#: what ``DockingStrategy.dock`` may return
DOCKING_OUTCOMES = ("reached", "no_path", "step_limit")


def component_error(kind: str, comp: Any, problem: str) -> ComponentError:
    """A :class:`ComponentError` for ``comp``, naming the distribution that registered it."""
    entry = None
    if comp is not None:
        from .registry import get_registry

        entry = get_registry().entry_of(comp)
    if entry is not None:
        dist = f"{entry.distribution} {entry.version}".strip()
    elif comp is None:
        dist = "?"
    else:
        dist = f"unregistered class {type(comp).__module__}.{type(comp).__qualname__}"
    name = getattr(comp, "name", "") or type(comp).__name__
    return ComponentError(kind, name, dist, problem)


def termination_posterior(termination) -> np.ndarray | None:
    """The termination's posterior over the locations (None if it keeps none, or if there is
    no termination), checked."""
    if getattr(termination, "posterior", None) is None:  # none, or a rule written before posterior()
        return None
    post = call("termination", termination, "posterior")
    if post is None:
        return None
    post = np.asarray(post, dtype=float)
    if post.ndim != 1 or not np.all(np.isfinite(post)) or (post < 0).any() or not post.sum() > 0:
        raise component_error("termination", termination, f"returned {_show(post)} from posterior(); expected "
                              "None or a non-negative (k,) array with a positive sum")
    return post


def call(kind: str, comp: Any, method: str, *args):
    """``comp.method(*args)``; an exception other than a user error becomes a ComponentError."""
    try:
        return getattr(comp, method)(*args)
    except (AvskitError, ComponentError):
        raise
    except Exception as exc:
        raise component_error(kind, comp, f"raised {type(exc).__name__} in {method}(): {exc}") from exc


def _show(value: Any, limit: int = 80) -> str:
    """A short repr of a returned value, with its type."""
    text = repr(value)
    if len(text) > limit:
        text = text[:limit - 3] + "..."
    return f"{text} ({type(value).__name__})"


def check_action(kind: str, comp: Any, action: Any, scene: Scene, pose: int) -> int:
    """``action`` as an int if it is a legal action index at ``pose``, else a ComponentError."""
    if isinstance(action, (bool, np.bool_)) or not isinstance(action, (numbers.Integral, np.integer)):
        raise component_error(kind, comp, f"returned action {_show(action)} at pose {pose}; an action "
                              "is an int index of a column of scene.next_pose")
    a = int(action)
    n_actions = scene.next_pose.shape[1]
    names = list(getattr(scene, "actions", ())) or [str(i) for i in range(n_actions)]
    legal = [f"{i} ({names[i] if i < len(names) else i})" for i in range(n_actions)
             if scene.next_pose[pose, i] >= 0]
    if not 0 <= a < n_actions:
        raise component_error(kind, comp, f"returned action {a} at pose {pose}, not an action index "
                              f"0..{n_actions - 1}; legal there: {', '.join(legal) or 'none'}")
    if scene.next_pose[pose, a] < 0:
        name = names[a] if a < len(names) else str(a)
        raise component_error(kind, comp, f"returned action {a} ({name}) at pose {pose}, an impossible "
                              f"move there; legal there: {', '.join(legal) or 'none'}")
    return a


def check_particles(comp: Any, particles: Any, scene: Scene, method: str, kind: str = "belief",
                    allow_empty: bool = False) -> np.ndarray:
    """A 1-D integer array of location indices in 0..k−1 (non-empty unless allowed)."""
    where = f"from {method}()"
    if not isinstance(particles, np.ndarray):
        raise component_error(kind, comp, f"returned {_show(particles)} {where}; particles are a "
                              "numpy array of location indices")
    if particles.ndim != 1:
        raise component_error(kind, comp, f"returned particles of shape {particles.shape} {where}; "
                              "expected a 1-D array")
    if particles.size == 0 and not allow_empty:
        raise component_error(kind, comp, f"returned an empty particle array {where}")
    if particles.size and not np.issubdtype(particles.dtype, np.integer):
        raise component_error(kind, comp, f"returned particles of dtype {particles.dtype} {where}; "
                              "location indices are integers")
    if particles.size:
        lo, hi = int(particles.min()), int(particles.max())
        if lo < 0 or hi >= scene.k:
            bad = lo if lo < 0 else hi
            raise component_error(kind, comp, f"returned particle {bad} {where}, outside the scene's "
                                  f"locations 0..{scene.k - 1}")
    return particles


def _finite_numbers(values: Any, n: int) -> bool:
    try:
        return (len(values) == n and all(isinstance(v, (numbers.Real, np.floating, np.integer))
                                         and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)
                                         for v in values))
    except TypeError:
        return False


def check_detections(comp: Any, raw: Any, scene: Scene) -> list[Detection]:
    """``Detector.detect``'s result: a list of Detection with well-formed boxes and scores."""
    if raw is None or isinstance(raw, (str, bytes, Detection)) or not hasattr(raw, "__iter__"):
        raise component_error("detector", comp, f"returned {_show(raw)} from detect(); expected a list "
                              "of avskit.interfaces.Detection")
    out = list(raw)
    for d in out:
        if not isinstance(d, Detection):
            raise component_error("detector", comp, f"returned {_show(d)} in its detections; expected "
                                  "avskit.interfaces.Detection")
        if not _finite_numbers(d.box, 4) or d.box[2] < d.box[0] or d.box[3] < d.box[1]:
            raise component_error("detector", comp, f"returned a malformed box {d.box!r}; expected four "
                                  "finite numbers (xmin, ymin, xmax, ymax) with xmin ≤ xmax, ymin ≤ ymax")
        if not _finite_numbers((d.score,), 1):
            raise component_error("detector", comp, f"returned score {_show(d.score)}; expected a finite number")
        if d.point is not None and not _finite_numbers(d.point, 2):
            raise component_error("detector", comp, f"returned map point {d.point!r}; expected None or (x, y)")
        if (isinstance(d.location, (bool, np.bool_)) or not isinstance(d.location, (numbers.Integral, np.integer))
                or not -1 <= int(d.location) < scene.k):
            raise component_error("detector", comp, f"returned location {_show(d.location)}; expected −1 or "
                                  f"a location index 0..{scene.k - 1}")
    return out


def check_exit(comp: Any, exit_: Any, scene: Scene) -> Exit | None:
    """``TerminationRule.update``'s result: None or an Exit at a location of the scene."""
    if exit_ is None:
        return None
    if not isinstance(exit_, Exit):
        raise component_error("termination", comp, f"returned {_show(exit_)} from update(); expected "
                              "None or avskit.interfaces.Exit")
    loc = exit_.location
    if (isinstance(loc, (bool, np.bool_)) or not isinstance(loc, (numbers.Integral, np.integer))
            or not 0 <= int(loc) < scene.k):
        raise component_error("termination", comp, f"returned an Exit at location {_show(loc)}; expected a "
                              f"location index 0..{scene.k - 1}")
    return exit_


def _hook(on_step, env, obs, particles, c, phase):
    if on_step is None:
        return
    on_step({"phase": phase, "pose": env.pose, "moves": len(env.actions), "observation": obs,
             "particles": None if particles is None else np.array(particles),
             "termination": c.termination.state()})
