"""``--map unknown``: an episode in a home the agent has never mapped (docs/method.md §3).

The agent starts knowing its start pose and the camera only. The runner keeps the real
:class:`~avskit.scene.Scene` (ground truth: the detector's world, targets, success) and
gives every other component a **partial scene** (:class:`MapSession.view`), a
:class:`Scene` built only from what was observed:

* **map**: an :class:`~avskit.scene.online_map.OnlineMap` integrates the depth frame of
  every pose the agent stands at (exploration and docking);
* **poses**: the scene's pose indices, so trajectories and records read as with a known
  map. A pose is *known* when a real move reached it, or when it is where a move from a
  known pose lands (the motion model) and the map shows that cell and the midpoint of the
  move free. Unknown poses have no edges, see nothing and sit at :data:`FAR`; edges of
  the view join known poses only;
* **locations**: the candidate cells of the map built so far (the floor-map rule), then one
  **frontier pseudo-location** per frontier bin: the unexplored space behind a frontier,
  modelled optimistically (the target is there and is seen when the frontier is looked
  at: unknown cells do not occlude);
* **visibility** ``L``: :func:`~avskit.scene.visibility.compute_visibility` on the built
  map for the known poses; frames: only the poses the agent stood at.

The view is rebuilt when the known poses, the locations or the occlusion cells change
(not while docking: the docking strategy plans on the map known at the exit). When it
is, the components whose state is indexed by locations are brought onto the new state
space without losing what they learnt: the termination rule and the belief are reset on
the new view and **replayed** over every observation so far, re-expressed in it (each
past pose's view row from the new ``L``, each detection's map point re-localised to the
nearest new location), which is exact Bayesian bookkeeping for a rule that is a function
of its observations (PD, BE; the standard belief's particles are redrawn consistent with
the whole history); the planner is reset on the new view (POMCP rebuilds its tables and
starts a new tree). Replay draws from a generator of its own: the episode's random
stream is the one a known-map episode would see, step by step.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avskit.errors import AvskitError, SceneError
from avskit.interfaces import SLOTS, Detection, Observation
from avskit.scene import Scene, Target
from avskit.scene.floor_map import candidate_locations
from avskit.scene.model import Cell, GridMap
from avskit.scene.online_map import OnlineMap, OnlineMapParams, visibility_into

#: the values of ``--map``
MAP_MODES = ("known", "unknown")
#: where an unknown pose sits in the partial scene (far from everything, never in view)
FAR = 1.0e6


def check_map_mode(mode: str) -> str:
    """``mode`` if it is one of :data:`MAP_MODES`, else one clear :class:`AvskitError`."""
    if mode not in MAP_MODES:
        raise AvskitError(f"--map must be known or unknown, got {mode!r}")
    return mode


def map_params(pairs, mode: str = "unknown") -> OnlineMapParams | None:
    """``--map-opt NAME=VALUE`` pairs → :class:`OnlineMapParams` (None when none are given).
    Names are its fields (``redock=0``) or the floor-map rule's (``floor.resolution=0.1``);
    one clear :class:`AvskitError` for a bad name or value, or options with ``--map known``."""
    import dataclasses
    import math

    from avskit.options import parse_option_pairs

    given = parse_option_pairs(list(pairs or ()))
    if not given:
        return None
    if mode != "unknown":
        raise AvskitError(f"--map-opt {next(iter(given))}=... needs --map unknown")
    top, floor = {}, {}
    for name, text in given.items():
        owner, field_name, into = (("floor", name[6:], floor) if name.startswith("floor.") else (None, name, top))
        cls = type(OnlineMapParams().floor) if owner else OnlineMapParams
        fields = {f.name: f for f in dataclasses.fields(cls) if f.name != "floor"}
        if field_name not in fields:
            raise AvskitError(f"unknown --map-opt {name!r}; options: {', '.join(sorted(fields))} "
                              "(and floor.NAME for the floor-map rule)")
        default = getattr(cls(), field_name)
        try:
            value = type(default)(text)
        except ValueError:
            raise AvskitError(f"--map-opt {name}={text}: expected a {type(default).__name__}") from None
        if isinstance(value, float) and not math.isfinite(value) or (isinstance(value, (int, float)) and value < 0
                                                                      and field_name not in ("log_free",)):
            raise AvskitError(f"--map-opt {name}={text}: expected a finite value"
                              + ("" if field_name == "log_free" else " ≥ 0"))
        into[field_name] = value
    base = OnlineMapParams()
    if floor:
        top["floor"] = dataclasses.replace(base.floor, **floor)
    return dataclasses.replace(base, **top)


def component_map_modes(comp) -> tuple[str, ...]:
    """The map modes a component declares it runs with (``Component.map_modes``)."""
    return tuple(getattr(comp, "map_modes", MAP_MODES))


def check_components(comps, mode: str, method: str = "") -> None:
    """Refuse a method one of whose components declares it cannot run with ``mode``."""
    for slot in SLOTS:
        comp = getattr(comps, slot)
        modes = component_map_modes(comp)
        if mode not in modes:
            name = getattr(comp, "name", "") or type(comp).__name__
            why = ("it needs the full map before the first move" if mode == "unknown"
                   else "it explores a map built online")
            of = f" (method {method})" if method else ""
            raise AvskitError(f"{slot} {name}{of} cannot run with --map {mode}: {why}; "
                              f"it declares map_modes {', '.join(modes) or 'none'}")


#: Gymnasium observation keys whose size is the number of locations, which grows with an unknown map
GROWING_KEYS = ("belief", "pd", "fov")


def check_gym_map(mode: str, keys) -> str:
    """The Gymnasium env's ``map``: a known mode, and no observation sized by k when unknown."""
    from avskit.errors import OptionError

    if mode not in MAP_MODES:
        raise OptionError(f"map must be known or unknown, got {mode!r}")
    bad = [k for k in keys if k in GROWING_KEYS] if mode == "unknown" else []
    if bad:
        raise OptionError(f"observation {bad[0]!r} has one entry per candidate location, which grow with "
                          "map='unknown'; ask for 'occupancy' (the map built so far) instead")
    if mode == "known" and "occupancy" in keys:
        raise OptionError("observation 'occupancy' is the map built online: it needs map='unknown'")
    return mode


def check_scene(scene: Scene, mode: str) -> None:
    """With ``--map unknown`` the scene must have depth frames (the map is built from them)."""
    if mode != "unknown":
        return
    frames = scene.frames
    if frames is None or not callable(getattr(frames, "depth", None)):
        raise SceneError(f"scene {scene.name!r} has no depth frames: --map unknown builds the map from them")
    try:
        d = frames.depth(0)
    except Exception as exc:  # noqa: BLE001 - a missing file, a broken source: one line
        raise SceneError(f"scene {scene.name!r}: cannot read a depth frame for --map unknown ({exc})") from None
    if d is None or np.asarray(d).ndim != 2:
        raise SceneError(f"scene {scene.name!r} has no depth frames: --map unknown builds the map from them")


class ObservedFrames:
    """The frames of the poses the agent stood at; any other pose is not observed."""

    def __init__(self, frames, visited: np.ndarray) -> None:
        self._frames, self._visited = frames, visited
        if hasattr(frames, "max_crop_scale"):
            self.max_crop_scale = frames.max_crop_scale

    def _check(self, pose: int) -> int:
        pose = int(pose)
        if not (0 <= pose < self._visited.size and self._visited[pose]):
            raise RuntimeError(f"--map unknown: the frame of pose {pose} was not observed")
        return pose

    def bgr(self, pose):
        return self._frames.bgr(self._check(pose))

    def depth(self, pose):
        return self._frames.depth(self._check(pose))

    def target_views(self, instance_id):
        return self._frames.target_views(instance_id)

    def crop(self, pose, box, scale):
        from avskit.scene.model import frame_crop

        return frame_crop(self._frames, self._check(pose), box, scale)


def target_spec(target: Target) -> Target:
    """What the agent is told of the target: its id and name (no location, no destinations)."""
    return Target(target.instance_id, target.name, -1, np.full(3, np.nan), np.asarray(target.extent, float).copy(),
                  np.zeros(0, np.int64))


@dataclass
class RawObservation:
    """One real observation before it is expressed in a view: pose and the confident
    detections' map points (best first)."""

    pose: int
    detections: tuple[Detection, ...]


class MapSession:
    """The online map, the known poses and the partial scene of one episode."""

    def __init__(self, scene: Scene, start: int, params: OnlineMapParams = OnlineMapParams()) -> None:
        self.real = scene
        self.params = params
        n = scene.n
        self.map = OnlineMap(scene.camera, scene.poses[start, :2], params)
        self.known = np.zeros(n, dtype=bool)
        self.known[start] = True
        self.visited = np.zeros(n, dtype=bool)
        self.frozen = False
        self.rebuilds = 0
        self.pairs_computed = 0
        self.view: Scene | None = None
        self._open = np.ones(n, dtype=bool)  # known poses that may have unknown successors
        self._known_before = np.zeros(n, dtype=bool)
        self._view_cols = np.zeros(0, np.int64)
        self._cols: dict = {}
        self._col_xy: list = []
        self._Lstore = np.zeros((64, n), dtype=bool)  # location column × pose (a view's L is its transpose)
        self._rows_done = np.zeros(n, dtype=bool)
        self._ncol_done = 0
        self._occ_before = np.zeros(self.map.logodds.shape, dtype=bool)
        #: the scene's distinct pose positions and each pose's index among them (f_L's grouping)
        self._positions, self._pos_of = np.unique(scene.poses[:, :2], axis=0, return_inverse=True)
        self._pos_of = self._pos_of.reshape(-1)
        self._move_cells = self._cells_of_moves()
        self.arrive(start)
        self.refresh()

    # -- the agent moves ---------------------------------------------------------------
    def arrive(self, pose: int) -> None:
        """The agent stands at ``pose``: it is known and visited, its depth frame is integrated."""
        pose = int(pose)
        self.known[pose] = True
        if not self.visited[pose]:  # a frame seen again adds nothing new (AVD's frames are fixed)
            self.visited[pose] = True
            self.map.add_footprint(self.real.poses[pose:pose + 1, :2], "visited")
            self.map.integrate(self.real.frames.depth(pose), self.real.poses[pose])

    def _grow_known(self) -> None:
        """Known poses: where a move from a known pose lands on a cell the map shows free
        (that cell and the move's midpoint)."""
        sc = self.real
        free = self.map.free().reshape(-1)
        end_cell, mid_cell = self._move_cells
        while True:
            P = np.flatnonzero(self.known & self._open)
            if P.size == 0:
                return
            Q = sc.next_pose[P]
            ok = Q >= 0
            ok[ok] = ~self.known[Q[ok]]
            self._open[P[~ok.any(axis=1)]] = False  # every move from there lands on a known pose
            if not ok.any():
                return
            pi, ai = np.nonzero(ok)
            e, mid = end_cell[P[pi], ai], mid_cell[P[pi], ai]
            good = (e >= 0) & (mid >= 0) & free[e] & free[mid]
            if not good.any():
                return
            self.known[Q[pi, ai][good]] = True

    def _cells_of_moves(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, A) flat map cells of where each move lands and of its midpoint (−1: outside the window)."""
        sc, m = self.real, self.map
        nxt = np.clip(sc.next_pose, 0, None)
        end = sc.poses[nxt, :2]
        mid = 0.5 * (sc.poses[:, None, :2] + end)
        out = []
        for xy in (end, mid):
            r, c, inside = m.cells_of(xy.reshape(-1, 2))
            out.append(np.where(inside, r * m.acc.W + c, -1).reshape(nxt.shape))
        return out[0], out[1]

    # -- the partial scene -------------------------------------------------------------
    def refresh(self) -> bool:
        """Rebuild the view if what the agent knows changed (never while frozen); True if rebuilt."""
        if self.frozen and self.view is not None:
            return False
        self._grow_known()
        sc = self.real
        m = self.map
        new_known = self.known & ~self._known_before
        if new_known.any():
            m.add_footprint(sc.poses[new_known, :2], "known")
        grid = m.floor_cells()
        real_locs = candidate_locations(grid)
        front = m.frontier_locations()
        if real_locs.shape[0] + front.shape[0] == 0:  # nothing to search yet: a place no pose sees
            front = sc.poses[np.flatnonzero(self.visited)[:1], :2].copy()
        copies = range(1, 1 + max(1, int(self.params.frontier_copies)))
        cols = np.concatenate([self._columns(real_locs, 0)] + [self._columns(front, c) for c in copies])
        if len(copies) > 1:  # per frontier bin its copies side by side
            nr, nf = real_locs.shape[0], front.shape[0]
            cols[nr:] = cols[nr:].reshape(len(copies), nf).T.reshape(-1)
        changed = self._update_visibility(new_known)
        if self.view is not None and not changed and not new_known.any() and np.array_equal(cols, self._view_cols):
            return False
        self._known_before = self.known.copy()
        self._view_cols = cols
        self.view = self._build(grid, cols, real_locs.shape[0])
        self.rebuilds += 1
        return True

    def _columns(self, xy: np.ndarray, kind: int) -> np.ndarray:
        """The stable columns of locations (by cell and kind) in the visibility store, new ones appended."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        keys = np.floor(xy / self.map.res + 0.5).astype(np.int64)
        out = np.empty(xy.shape[0], np.int64)
        for i, (kx, ky) in enumerate(keys.tolist()):
            col = self._cols.get((kx, ky, kind))
            if col is None:
                col = self._cols[(kx, ky, kind)] = len(self._col_xy)
                self._col_xy.append((float(xy[i, 0]), float(xy[i, 1])))
            out[i] = col
        return out

    def _update_visibility(self, new_known: np.ndarray) -> bool:
        """Bring the stored visibility (known poses × every location column ever) up to date:
        new columns, new poses, and the pairs within range of a cell whose occlusion changed.
        True if anything was computed."""
        from avskit.scene.visibility import VisibilityParams

        sc, m = self.real, self.map
        ncol = len(self._col_xy)
        if ncol > self._Lstore.shape[0]:
            grown = np.zeros((max(ncol, 2 * self._Lstore.shape[0]), sc.n), dtype=bool)
            grown[:self._Lstore.shape[0]] = self._Lstore
            self._Lstore = grown
        xy = np.asarray(self._col_xy, dtype=float).reshape(-1, 2)
        acc = m.acc
        occ = (acc.band.reshape(acc.H, acc.W) >= self.params.floor.min_points) & ~m.footprint("known")
        occ_grid = GridMap(occ.view(np.uint8) * np.uint8(Cell.OCCLUSION), m.origin, m.res)
        rows_old = np.flatnonzero(self._rows_done)
        did = False

        def block(rows, cols, changed=None) -> bool:
            self.pairs_computed += rows.size * cols.size
            return visibility_into(self._Lstore, occ_grid, sc.poses, rows, self._pos_of, self._positions, xy, cols,
                                   changed, occ)

        # pairs that a changed occlusion cell may cut or open: both ends within range of it,
        # and (in the kernel) the cell inside the segment's cell box
        changed = occ != self._occ_before
        fr, fc = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
        if fr.size and rows_old.size and self._ncol_done:
            # the changed cells' centres span [lo, hi] (grown by the reach)
            reach = VisibilityParams.max_range + m.res
            lo = np.array([m.origin[0] + (fc[0] + 0.5) * m.res, m.origin[1] + (fr[0] + 0.5) * m.res]) - reach
            hi = np.array([m.origin[0] + (fc[-1] + 0.5) * m.res, m.origin[1] + (fr[-1] + 0.5) * m.res]) + reach
            pxy = sc.poses[rows_old, :2]
            rows = rows_old[np.all((pxy >= lo) & (pxy <= hi), axis=1)]
            cxy = xy[:self._ncol_done]
            cols = np.flatnonzero(np.all((cxy >= lo) & (cxy <= hi), axis=1))
            did = block(rows, cols, changed)
        self._occ_before = occ
        if ncol > self._ncol_done and rows_old.size:
            block(rows_old, np.arange(self._ncol_done, ncol))
            did = True
        self._ncol_done = ncol
        rows_new = np.flatnonzero(self.known & ~self._rows_done)
        if rows_new.size:
            block(rows_new, np.arange(ncol))
            self._rows_done[rows_new] = True
            did = True
        return did

    def _build(self, grid, cols: np.ndarray, n_real: int) -> Scene:
        sc, v = self.real, self.view
        n, k = sc.n, cols.size
        known = self.known
        if v is not None and np.array_equal(v.meta["known_poses"], known):  # the same poses: the same arrays
            poses, next_pose, known_poses, gt_boxes = v.poses, v.next_pose, v.meta["known_poses"], v.gt_boxes
        else:
            poses = np.tile(np.array([FAR, FAR, 0.0]), (n, 1))
            poses[known] = sc.poses[known]
            nxt = sc.next_pose
            tgt_known = known[np.clip(nxt, 0, None)]
            next_pose = np.where(known[:, None] & (nxt >= 0) & tgt_known, nxt, -1).astype(np.int32)
            known_poses, gt_boxes = known.copy(), [np.zeros((0, 6), np.int64)] * n
        L = self._Lstore[cols].T  # columns of unknown poses are never computed: all False
        locs = np.asarray(self._col_xy, dtype=float)[cols]
        frontier = np.zeros(k, dtype=bool)
        frontier[n_real:] = True
        return Scene(name=sc.name, poses=poses, next_pose=next_pose, grid=grid, locations=locs, L=L,
                     camera=sc.camera, targets={}, gt_boxes=gt_boxes, image_names=None,
                     frames=ObservedFrames(sc.frames, self.visited), actions=sc.actions,
                     difficulty=sc.difficulty, source=sc.source,
                     meta={"map": "unknown", "frontier": frontier, "n_real_locations": int(n_real),
                           "known_poses": known_poses})

    # -- observations in the current view ----------------------------------------------
    def express(self, raw: RawObservation) -> Observation:
        """A real observation in the current view: its view row, detections re-localised to the
        nearest real location, kept when inside that row (as ``EpisodeEnv.observe`` does)."""
        v = self.view
        fov = v.L[raw.pose]
        n_real = v.meta["n_real_locations"]
        dets = []
        for d in raw.detections:
            if d.point is None or n_real == 0:
                continue
            loc = self.nearest_real(d.point)
            if loc >= 0 and fov[loc]:
                dets.append(Detection(d.box, d.score, d.instance_id, d.point, loc))
        return Observation(raw.pose, tuple(dets), fov)

    def nearest_real(self, point) -> int:
        """The real location of the view nearest to ``point``; −1 if none lies within
        ``localise_radius``."""
        v = self.view
        n_real = v.meta["n_real_locations"]
        if n_real == 0:
            return -1
        diff = v.locations[:n_real] - np.asarray(point, dtype=float)[None, :2]
        d2 = np.einsum("ij,ij->i", diff, diff)
        loc = int(np.argmin(d2))
        return loc if d2[loc] <= self.params.localise_radius ** 2 else -1

    def explored_cells(self) -> int:
        return self.map.explored_cells()


# --------------------------------------------------------------------------- the share explored
_FULL_CELLS: dict = {}


def full_map_cells(scene: Scene, params: OnlineMapParams = OnlineMapParams()) -> int:
    """Cells the online map knows once every pose's frame is integrated (the denominator of
    the share explored), computed once per scene and process (``scene.meta["map_cells"]``,
    if a loader or test sets it, instead)."""
    if scene.meta.get("map_cells"):
        return int(scene.meta["map_cells"])
    key = (scene.name, id(scene.frames), params)
    hit = _FULL_CELLS.get(key)
    if hit is None:
        m = OnlineMap(scene.camera, scene.poses[0, :2], params)
        for i in range(scene.n):
            m.integrate(scene.frames.depth(i), scene.poses[i])
        hit = _FULL_CELLS[key] = max(1, m.explored_cells())
    return hit
