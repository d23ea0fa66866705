"""The six component interfaces of docs/design.md §3.

A component is a class with a ``name`` (its CLI name), a frozen ``Options`` dataclass
(filled from ``-o NAME=VALUE`` / the Python API) and the methods below. Plugins register
the *classes* (see :mod:`avskit.hookspecs`); the registry instantiates them with options.
Heavy imports (numba, torch, OpenCV) belong inside methods, so that listing plugins
stays instant.

Per episode, the runner (:mod:`avskit.episode.runner`) calls ``reset`` on every component, then
alternates detect → terminate? → belief update → plan. Every random draw takes the
episode's ``numpy.random.Generator``.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, ClassVar, Iterable, Protocol

import numpy as np

from avskit.runtime.fileio import to_jsonable

if TYPE_CHECKING:
    from avskit.scene import Scene, Target

#: Detections below this score are ignored (paper §3.3.2: "greater than 0.9").
SCORE_THRESHOLD = 0.9


class Component(ABC):
    """Base of all components: a name, documented options, an instance per episode set."""

    name: ClassVar[str] = ""
    #: one line shown by ``avskit plugins``
    summary: ClassVar[str] = ""
    #: importable modules the component needs beyond the base install (``("torch",)``);
    #: ``avskit plugins`` shows the missing ones with :attr:`install_hint`
    requires: ClassVar[tuple[str, ...]] = ()
    #: how to get what :attr:`requires` names (:func:`avskit.errors.install_command`)
    install_hint: ClassVar[str] = ""
    #: the ``--map`` modes the component runs with (docs/method.md §3): ``known`` (the whole
    #: scene before the first move) and ``unknown`` (the partial scene of a map built
    #: online, rebuilt as it grows). A component written for known maps declares
    #: ``("known",)``; ``--map unknown`` then refuses its method before any episode.
    map_modes: ClassVar[tuple[str, ...]] = ("known", "unknown")

    @dataclass(frozen=True)
    class Options:
        """No options."""

    def __init__(self, options: "Component.Options | None" = None) -> None:
        self.options = options if options is not None else type(self).Options()

    def describe(self) -> dict:
        """The effective configuration, recorded in every result file."""
        from dataclasses import asdict, is_dataclass

        opts = asdict(self.options) if is_dataclass(self.options) else {}
        return {"name": self.name, "options": {k: to_jsonable(v) for k, v in opts.items()}}


# --------------------------------------------------------------------------- data records
@dataclass(frozen=True)
class Detection:
    """One scored box claimed to be the target, in the frame's pixels.

    ``point`` is the detection's map point (world x, y). A detector that knows it (``gt``,
    ``sim``) fills it in; otherwise the runner localises the box with depth
    (:mod:`avskit.scene.localisation`). ``location`` is the nearest candidate location index.
    """

    box: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax
    score: float
    instance_id: int
    point: tuple[float, float] | None = None
    location: int = -1


@dataclass(frozen=True)
class Observation:
    """What the agent perceives at one real pose: the target's confident detections."""

    pose: int
    detections: tuple[Detection, ...]  # localised, score ≥ threshold, best first
    fov: np.ndarray = field(repr=False)  # (k,) bool, row L[pose]

    @property
    def detected(self) -> bool:
        """The binary POMCP observation o."""
        return len(self.detections) > 0


@dataclass(frozen=True)
class Exit:
    """A termination rule's decision to stop exploring: the believed target location, and
    (a rule that keeps a posterior) its probability mass there (``confidence``, recorded
    as the episode's ``exit_confidence``)."""

    location: int
    point: tuple[float, float]
    reason: str
    confidence: float | None = None


# --------------------------------------------------------------------------- interfaces
class SceneSource(Component):
    """Lists and loads scenes (``avd``, ``synthetic``)."""

    @abstractmethod
    def list_scenes(self) -> list[dict]:
        """One dict per scene: at least ``name``; also ``difficulty``, ``n``, ``k``, ``targets``, ``cached``."""

    @abstractmethod
    def has_scene(self, name: str) -> bool:
        """Whether ``name`` is a scene this source can load (cheap: no loading)."""

    @abstractmethod
    def load(self, name: str) -> "Scene":
        """Load one scene; :class:`avskit.errors.DatasetError` on bad files."""


class Detector(Component):
    """Frame + target → scored boxes of that target (target-driven, like TDID)."""

    def prepare(self, scene: "Scene") -> None:
        """Called once per scene before any episode runs (``eval`` and ``search``): check
        what the detector needs of the scene (files, classes, images) and raise a one-line
        :class:`~avskit.errors.AvskitError` if it cannot run on it."""

    def reset(self, scene: "Scene", target: "Target", rng: np.random.Generator) -> None:
        """Called once per episode before the first ``detect``."""

    @abstractmethod
    def detect(self, scene: "Scene", pose: int, target: "Target") -> list[Detection]:
        """Boxes claimed to be ``target`` in the frame of ``pose`` (any score)."""

    #: per-class F1 used by PD's ``paper``/``floor`` models when no calibration file is
    #: given (None: termination's default)
    default_f1: ClassVar[float | None] = None

    def default_calibration(self) -> "str | None":
        """Path of a calibration file (``avskit detectors calibrate``) that describes this
        detector *as configured*, measured on non-benchmark scenes; PD's ``derived`` model
        reads it when the user gives none. None: no such file (PD then uses a generic
        model and says so in the results)."""
        return None


@dataclass(frozen=True)
class BeliefStep:
    """Input of a belief update after one real move."""

    action: int
    observation: Observation
    history: tuple[Observation, ...]  # every observation so far, this one included
    tree_particles: np.ndarray | None  # particles stored in the planner's (a, o) node, if any
    #: the termination rule's distribution over the k locations after this observation,
    #: if it keeps one (:meth:`TerminationRule.posterior`; PD), else None
    posterior: np.ndarray | None = None


class BeliefUpdater(Component):
    """Maintains the particle belief over the target location (root particles of POMCP)."""

    @abstractmethod
    def reset(self, scene: "Scene", first: Observation, rng: np.random.Generator) -> np.ndarray:
        """Initial particles (int32 location indices) after the start pose's observation."""

    @abstractmethod
    def update(self, step: BeliefStep, rng: np.random.Generator) -> np.ndarray:
        """Particles after (a, o)."""


class TerminationRule(Component):
    """Decides when exploration ends and where the target is believed to be."""

    @abstractmethod
    def reset(self, scene: "Scene", target: "Target", detector: Detector) -> None:
        """Called once per episode (the detector is given so that F1 can be looked up)."""

    @abstractmethod
    def update(self, obs: Observation) -> Exit | None:
        """Feed one real observation; return an :class:`Exit` to stop exploring."""

    def state(self) -> dict:
        """Optional per-step state for visualisation (PD: ``{"R": array}``)."""
        return {}

    def posterior(self) -> np.ndarray | None:
        """The rule's distribution over the k locations after the last update, if it keeps
        a calibrated one (PD's ``derived`` model), for a belief that plans with it
        (``--belief-opt particles=posterior``); None otherwise."""
        return None

    def planning_state(self) -> "DetectorBelief | None":
        """What a planner that plans for the detector reads at each decision (docs/plugins.md):
        a :class:`avskit.detection.model.DetectorBelief` (the rule's detection and look-alike
        models, its posterior over the k locations, the evidence so far and its exit
        test), current after the last :meth:`update`. None (the default): the rule offers
        none, and such a planner simulates a perfect detector, as the paper's POMCP does."""
        return None


class DockingEnv(Protocol):
    """What a docking strategy may do: move, look, and read the map (no ground truth)."""

    scene: "Scene"
    pose: int
    moves_left: int

    def step(self, action: int) -> None: ...

    def observe(self) -> Observation: ...


class DockingStrategy(Component):
    """Moves the agent from the exit pose to a pose facing the believed location."""

    @abstractmethod
    def dock(self, env: DockingEnv, exit: Exit) -> str:
        """Drive ``env`` until done; return an outcome: ``reached``, ``no_path`` or ``step_limit``."""


class Planner(Component):
    """Chooses the next action from the root belief."""

    def reset(self, scene: "Scene", start: int, rng: np.random.Generator) -> None:
        """Called once per episode."""

    def attach(self, target: "Target", detector: "Detector", termination: "TerminationRule") -> None:
        """Called after :meth:`reset` with the episode's target, detector and termination rule,
        for a planner that plans for the detector it has (docs/method.md §2); by default
        ignored."""

    @abstractmethod
    def plan(self, particles: np.ndarray, pose: int, visited: np.ndarray,
             rng: np.random.Generator) -> int:
        """Action index (a column of ``scene.next_pose`` that is not −1)."""

    def observe(self, action: int, detected: bool) -> np.ndarray | None:
        """After the real (a, o): move the tree root; return the particles stored in that node."""
        return None


#: The slots of a search: one component of each kind but the scene source, in this order.
#: A method preset fills the first four (:data:`PRESET_SLOTS`); the detector is chosen for
#: all methods alike. Options are addressed per slot (``-o planner.n_sims=256``).
SLOTS: tuple[str, ...] = ("planner", "belief", "termination", "docking", "detector")
#: the slots a method preset (``pomp``, ``pomp-be-pd``, ...) fills
PRESET_SLOTS: tuple[str, ...] = ("belief", "termination", "docking", "planner")

COMPONENT_KINDS: dict[str, type[Component]] = {
    "scene_source": SceneSource,
    "detector": Detector,
    "belief": BeliefUpdater,
    "termination": TerminationRule,
    "docking": DockingStrategy,
    "planner": Planner,
}


def legal_actions(next_pose: np.ndarray, pose: int) -> np.ndarray:
    """Indices of the actions possible at ``pose``."""
    row = next_pose[pose]
    return np.flatnonzero((row >= 0) & (row != pose))


