"""POMCP planner (Silver & Veness 2010) specialised to Active Visual Search (docs/method.md §1).

State = (agent pose, target location j); the pose is known at the root, so a root
particle is a location index. A simulated step moves the pose along the pose graph; the
observation is 1 iff ``L[new_pose, j]``, which ends the simulation with ``found_reward``;
otherwise the step costs ``move_cost`` (or the revisit penalty when the new pose was
already visited). The search itself is the numba kernel in :mod:`.kernel`, imported
lazily so that listing plugins or ``avskit --help`` does not import numba.

The constants follow the authors' released C++ planner (docs/method.md §1). Every way in which
the **default** differs from the authors' planner, each an option:

* ``revisit_in_simulation=True``: poses entered earlier in the same simulation count as
  visited (the authors remember only the real trajectory: ``False``);
* ``reuse_tree=True``: after a real step the (a, o) subtree becomes the new root and its
  statistics are kept (the authors build a fresh tree for every decision: ``False``);
* ``untried_order="index"``: a node's untried actions are taken in action-index order, so
  every new node tries ``forward`` first (the authors draw one at random: ``"random"``);
* ties in the final argmax of mean Q go to the lowest action index (the authors' order of
  evaluation is not documented; this is a determinism choice).

Root particles come from the belief updater (``standard``/``explore``), not from this
planner; the ``standard`` belief's recovery from particle deprivation is an option there.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from avskit.interfaces import Planner

from avskit_planners.tables import SearchModel, build_model, pack_bits

if TYPE_CHECKING:
    from avskit.scene import Scene

    from .kernel import SearchTree


OBSERVATIONS = ("perfect", "calibrated")
#: where a rollout of observation=calibrated ends (the kernel's code: pd 0, first 1, target 2)
ROLLOUT_EXITS = ("pd", "first", "target")


@dataclass(frozen=True)
class POMCPOptions:
    """POMCP constants; defaults are the authors' C++ planner's (docs/method.md §1)."""

    n_sims: int = field(default=1024, metadata={"min": 1, "max": 16777216, "help": "simulations per real decision (2^10)"})
    max_depth: int = field(default=300, metadata={"min": 1, "max": 100000, "help": "horizon of a simulation, tree and rollout steps together"})
    discount: float = field(default=0.97, metadata={"min": 0, "min_open": True, "max": 1, "help": "discount factor γ"})
    ucb_c: float = field(default=1000.0, metadata={"min": 0, "help": "UCB1 exploration constant, scaled to the reward range"})
    found_reward: float = field(default=1000.0, metadata={"help": "reward when the simulated observation is 1 (terminal)"})
    move_cost: float = field(default=-1.0, metadata={"help": "reward of a move to a pose not visited before"})
    revisit_penalty: float = field(default=-10.0, metadata={"help": "reward for entering a pose already visited"})
    revisit_replaces_move_cost: bool = field(default=True, metadata={"help": "True: a revisit earns ``revisit_penalty`` instead of ``move_cost`` (authors); False: ``move_cost + revisit_penalty`` (the shared benchmark problem's convention)"})
    found_adds_move_cost: bool = field(default=False, metadata={"help": "False: the finding step earns only ``found_reward`` (authors); True: plus its move reward"})
    expand_count: int = field(default=2, metadata={"min": 1, "help": "the o = 0 child of a (node, action) is created on this visit of the pair"})
    n_particles: int = field(default=1024, metadata={"min": 1, "help": "root particles the belief updaters make (informational: the planner samples the particles it is given)"})
    revisit_in_simulation: bool = field(default=True, metadata={"help": "count poses entered earlier in the same simulation as visited (our choice; False: only the real trajectory, like the authors)"})
    reuse_tree: bool = field(default=True, metadata={"help": "keep the (a, o) subtree after a real step (authors: False, a fresh tree per decision)"})
    untried_order: str = field(default="index", metadata={"help": "order in which a node's untried actions are taken: \"index\" (forward first) or \"random\" (uniform among the untried, like the authors' planner)"})
    max_nodes: int = field(default=1 << 16, metadata={"min": 2, "max": 268435456, "help": "preallocated tree capacity in nodes; the arrays double when a search needs more"})
    observation: str = field(default="perfect", metadata={"help": "simulated detector: \"perfect\" (o = 1 iff the target is in view, which ends the simulation: the paper's and the authors' POMCP) or \"calibrated\" (avskit's extension: detections, misses and look-alikes sampled from the calibration the termination rule reads; a simulation ends where the termination would exit; docs/method.md §2)"})
    rollout_exit: str = field(default="first", metadata={"help": "observation=calibrated: where a rollout (beyond the tree) ends: \"first\" (at its first simulated detection, the found reward if it was the target's, else wrong_exit_reward), \"target\" (at the target's first detection only: the paper's simulator with the calibrated recall) or \"pd\" (where PD would exit, as in the tree)"})
    wrong_exit_reward: float = field(default=0.0, metadata={"help": "observation=calibrated: reward of a simulated exit with the target not in view (the found reward is earned with it in view)"})
    memory_gb: float = field(default=4.0, metadata={"min": 0.001, "help": "budget for the search tree (GB): a setting whose tree could outgrow it (about n_sims x (76 + 8 x 16) bytes, or the max_nodes x (76 + 8 x 8) bytes preallocated, twice with reuse_tree) is refused before the run"})

    def __post_init__(self) -> None:
        """What the fields' ``min``/``max`` cannot say (choices, the memory budget); the
        ranges themselves are checked once, by :func:`avskit.options.parse_options`."""
        from avskit.errors import OptionError

        if self.untried_order not in ("index", "random"):
            raise OptionError(f"pomcp: untried_order must be index or random, got {self.untried_order!r}")
        if self.observation not in OBSERVATIONS:
            raise OptionError(f"pomcp: observation must be perfect or calibrated, got {self.observation!r}")
        if self.rollout_exit not in ROLLOUT_EXITS:
            raise OptionError(f"pomcp: rollout_exit must be one of {', '.join(ROLLOUT_EXITS)}, got {self.rollout_exit!r}")
        need = self.tree_bytes() / 1e9
        if need > self.memory_gb:
            raise OptionError(f"pomcp: n_sims={self.n_sims} would need about {need:.1f} GB of search tree "
                              f"(budget memory_gb={self.memory_gb:g}); lower n_sims or raise memory_gb")
        pre = self.preallocated_bytes() / 1e9
        if pre > self.memory_gb:
            raise OptionError(f"pomcp: max_nodes={self.max_nodes} preallocates about {pre:.1f} GB of search tree "
                              f"(budget memory_gb={self.memory_gb:g}); lower max_nodes or raise memory_gb")

    def tree_bytes(self) -> int:
        """A bound on the tree one decision can build: a node per simulation (visit counts,
        values and children of 4 actions: 76 bytes, 16 more for the o = 1 children of
        ``observation=calibrated``) and the particles it stores along its path (8 bytes
        each, 16 on average)."""
        return self.n_sims * (76 + 16 * (self.n_obs - 1) + 8 * 16)

    def preallocated_bytes(self) -> int:
        """What the planner allocates before its first simulation: ``max_nodes`` nodes (as
        in :meth:`tree_bytes`) and ``8 × max_nodes`` particle slots of 8 bytes
        (``SearchTree``), twice with ``reuse_tree`` (the spare buffers a re-root compacts
        into)."""
        return self.max_nodes * (76 + 16 * (self.n_obs - 1) + 8 * 8) * (2 if self.reuse_tree else 1)

    @property
    def n_obs(self) -> int:
        """Observations that branch the tree: o = 0 only (o = 1 is terminal), or both."""
        return 2 if self.observation == "calibrated" else 1

    def step_rewards(self) -> np.ndarray:
        """``rewards[2·found + revisit]`` for the four kinds of simulated step."""
        move = self.move_cost
        revisit = (self.revisit_penalty if self.revisit_replaces_move_cost
                   else self.move_cost + self.revisit_penalty)
        found_new = self.found_reward + (move if self.found_adds_move_cost else 0.0)
        found_rev = self.found_reward + (revisit if self.found_adds_move_cost else 0.0)
        return np.array([move, revisit, found_new, found_rev], dtype=np.float64)


class POMCPPlanner(Planner):
    """POMCP over (pose, target location) with a numba kernel; reuses the tree across steps."""

    name = "pomcp"
    summary = "POMCP (UCT over action/observation histories, numba kernel)"
    Options = POMCPOptions

    def __init__(self, options: POMCPOptions | None = None) -> None:
        super().__init__(options)
        self.model: SearchModel | None = None
        self.tree: SearchTree | None = None
        self._root_pose: int | None = None
        self._next_pose: np.ndarray | None = None
        self._rewards = self.options.step_rewards()
        self._ucb_tab: np.ndarray | None = None
        self._model_key: tuple | None = None
        self._scene = None
        self._termination = None
        self.detsim = None  # observation=calibrated: detection.DetectorSim
        self._fixed_state = None
        self._detsim_key: tuple | None = None
        self._skip_revisits = False  # the last decision's planning state had PD's revisits=skip
        self._plan_visited = None  # the real trajectory's poses at the last decision
        #: statistics of the last ``plan`` call (simulations run, steps simulated, nodes)
        self.last_stats: dict = {}

    # -- set-up ----------------------------------------------------------------------
    def reset(self, scene: "Scene", start: int, rng: np.random.Generator) -> None:
        """Build the kernel's view of the scene and an empty tree rooted at ``start``."""
        self.setup(scene.next_pose, scene.L, start)
        self._scene = scene
        self._termination = None

    def attach(self, target, detector, termination) -> None:
        """``observation=calibrated``: the target class's detection model (the termination's
        when it keeps one, else the detector's calibration) and the termination rule whose
        planning state (posterior, look-alike evidence, exit threshold) each decision reads."""
        if self.options.observation != "calibrated":
            return
        from avskit.detection.model import detection_model

        from .detection import DetectorSim

        self._termination = termination
        state = termination.planning_state() if termination is not None else None
        model = state.model if state is not None else detection_model(target, detector)
        scene = self._scene
        held = self._detsim_key
        if held is None or held[0] is not scene or held[1] != model:  # the scene object is held: no id reuse
            self.detsim = DetectorSim.for_scene(scene.L, scene.poses[:, :2], scene.locations, model)
            self._detsim_key = (scene, model)

    def setup_detector(self, detsim, state=None) -> None:
        """Use these simulated-detector tables and, at every decision, this
        :class:`~avskit.detection.model.DetectorBelief` (None: the tables' own, which
        exits at the first detection) — benchmarks and tests; :meth:`attach` does it for
        an episode."""
        self.detsim = detsim
        self._termination = None
        self._fixed_state = state

    def setup(self, next_pose: np.ndarray, L: np.ndarray, start: int, *,
              allow_stay: bool = False) -> None:
        """Like :meth:`reset` from raw arrays (benchmarks; ``allow_stay`` see :func:`build_model`)."""
        from .kernel import SearchTree

        key = (next_pose, L, allow_stay)
        held = self._model_key
        if held is not None and held[0] is next_pose and held[2] is allow_stay and held[1] is not L:
            # the same moves, another visibility (a map built online grew): repack L only
            self.model = self.model._replace(seen=pack_bits(np.asarray(L, dtype=bool).T))
            self._model_key = key
        elif held is None or not all(x is y for x, y in zip(key, held)):
            # a new scene (the arrays are held, so identity means the same scene)
            self._next_pose = np.ascontiguousarray(next_pose, dtype=np.int32)
            self.model = build_model(self._next_pose, L, allow_stay=allow_stay)
            self._model_key = key
        if self._ucb_tab is None:
            from .kernel import ucb_tables

            self._ucb_tab = ucb_tables()
        o = self.options
        if self.tree is None or self.tree.n_actions != self.model.n_actions:
            self.tree = SearchTree(self.model.n_actions, o.max_nodes, 8 * o.max_nodes, o.n_obs)
        else:
            self.tree.clear()
        self._root_pose = int(start)

    # -- planning --------------------------------------------------------------------
    def plan(self, particles: np.ndarray, pose: int, visited: np.ndarray,
             rng: np.random.Generator) -> int:
        """Run ``n_sims`` simulations from the root belief; the action with the best mean Q.

        ``visited`` (n,) bool: poses of the real trajectory (the current pose counts as
        visited whatever it says). The tree is reused when ``pose`` is the pose its root
        was moved to by :meth:`observe`; otherwise it starts afresh.
        """
        from .detector_kernel import simulate_detector
        from .kernel import M_NODES, M_STEPS, announce_compilation, best_action, simulate

        if self.model is None or self.tree is None:
            raise RuntimeError("pomcp: plan() before reset()")
        m, o, tree = self.model, self.options, self.tree
        pose = int(pose)
        if m.nlegal[pose] == 0:
            raise RuntimeError(f"pomcp: pose {pose} has no legal action")
        if not o.reuse_tree or self._root_pose != pose:
            tree.clear()
            self._root_pose = pose
        particles = np.ascontiguousarray(particles, dtype=np.int32).reshape(-1)
        if particles.size == 0:
            raise ValueError("pomcp: plan() needs at least one particle")
        vis = np.asarray(visited, dtype=bool).reshape(-1).copy()
        if vis.shape[0] != m.n_poses:
            raise ValueError(f"pomcp: visited must have {m.n_poses} entries, got {vis.shape[0]}")
        vis[pose] = True
        self._plan_visited = vis
        bits = pack_bits(vis)
        state = np.array([rng.integers(0, 2**63, dtype=np.int64)], dtype=np.uint64)
        steps0 = int(tree.meta[M_STEPS])
        left = o.n_sims
        common = (m.succ, m.acts, m.nlegal, m.roll, m.roll_uniform, m.seen, self._rewards, self._ucb_tab,
                  float(o.discount), float(o.ucb_c), int(o.max_depth), int(o.expand_count),
                  bool(o.revisit_in_simulation), o.untried_order == "random", particles, pose, bits, state)
        detector = self._detector_arrays() if o.observation == "calibrated" else None
        if detector is None:
            announce_compilation(simulate, "the POMCP kernel")
        else:
            announce_compilation(simulate_detector, "the POMCP kernel with the calibrated detector")
        while left > 0:
            if detector is None:
                done = simulate(*common, left, *tree.arrays)
            else:
                done = simulate_detector(*common, left, *detector, *tree.arrays)
            left -= done
            if left > 0:
                tree.grow()
        action = best_action(0, m.acts[pose], m.nlegal[pose], tree.ch_n, tree.ch_q)
        self.last_stats = {"sims": o.n_sims, "steps": int(tree.meta[M_STEPS]) - steps0,
                           "nodes": int(tree.meta[M_NODES])}
        return int(action)

    def _detector_arrays(self) -> tuple:
        """The simulated detector's arguments of :func:`.detector_kernel.simulate_detector`."""
        if self.detsim is None:
            raise RuntimeError("pomcp: observation=calibrated needs attach() (or setup_detector()) before plan()")
        d = self.detsim
        state = self._termination.planning_state() if self._termination is not None else self._fixed_state
        self._skip_revisits = state is not None and state.skip_revisits
        det, prior, la0, bg0, hot, pla = d.arrays(state)
        o = self.options
        return (d.r_tab, d.log_r, d.fov_ptr, d.fov_idx, d.fov_bits, det, prior, la0, bg0, hot, pla,
                float(o.wrong_exit_reward), ROLLOUT_EXITS.index(o.rollout_exit))

    def root_statistics(self) -> tuple[np.ndarray, np.ndarray]:
        """Visit counts and mean Q per action at the root (NaN where untried), for inspection."""
        if self.tree is None:
            raise RuntimeError("pomcp: no tree")
        n = self.tree.ch_n[0].astype(np.int64)
        q = np.where(n > 0, self.tree.ch_q[0] / np.maximum(n, 1), np.nan)
        return n, q

    def observe(self, action: int, detected: bool) -> np.ndarray | None:
        """Move the root to the (a, o) child; return the particles stored there, or None.

        o = 1 is terminal in simulation, so (a, 1) has no node: the tree is reset and None
        returned. A missing (a, 0) child also resets the tree. With ``observation=calibrated``
        and PD's ``revisits=skip``, a detection at a pose visited before is o = 0, as the
        simulations saw it (PD does not count it).
        """
        from .kernel import node_particles

        tree = self.tree
        if tree is None or self._root_pose is None or self._next_pose is None:
            return None
        new_pose = int(self._next_pose[self._root_pose, int(action)])
        if detected and self._skip_revisits and new_pose >= 0 and self._plan_visited[new_pose]:
            detected = False
        if tree.n_obs == 2:
            child = int(tree.ch_child[0, int(action) + (self.model.n_actions if detected else 0)])
        else:
            child = int(tree.ch_child[0, int(action)]) if not detected else -1
        if child < 0:
            tree.clear()
            self._root_pose = new_pose if new_pose >= 0 else None
            return None
        out = node_particles(child, tree.node_head, tree.node_cnt, tree.part_val, tree.part_next)
        if self.options.reuse_tree:
            tree.reroot(child)
        else:
            tree.clear()
        self._root_pose = new_pose
        return out
