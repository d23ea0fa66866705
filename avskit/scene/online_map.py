"""The floor map built online from the depth frames the agent has seen (``--map unknown``).

An :class:`OnlineMap` holds, on a world-aligned grid around the start (``extent`` metres
each way, cells of :attr:`FloorMapParams.resolution`):

* **occupancy** in log-odds: every ``stride``-th depth pixel of an observed frame is
  back-projected (as :func:`avskit.scene.floor_map.points_from_depth` does) and the 2D ray from
  the camera to its floor cell is traversed: the cells it crosses get ``log_free``, the
  cell it ends in ``log_occ`` if the point lies in the obstacle band
  [``obstacle_zmin``, ``obstacle_zmax``] (furniture, walls), ``log_free`` if it is floor.
  Points above the band (ceiling) end no ray: a ray to the ceiling passes over furniture.
  One update per cell and frame (a hit wins over a pass), clamped to ±``log_clamp``.
  A cell is *free* below 0, *occupied* above 0, *unknown* at 0 (never touched); cells
  within the robot's footprint of a known pose's position are free.
* the **floor-map cells** of :mod:`avskit.scene.floor_map` (occlusion / candidate /
  empty) by the very rule the full map uses, from the point counts of the frames seen so
  far: with every frame of a scene seen, the online map's cells are the full map's.
* **frontier cells**: free cells 4-adjacent to an unknown region of at least
  ``min_unknown_cells`` cells (smaller holes inside explored space are not frontiers);
  one **frontier pseudo-location** per ``frontier_bin`` × ``frontier_bin`` world-aligned
  bin that holds frontier cells (the frontier cell nearest the bin's frontier mean): the
  place that stands for the unexplored space behind it.

Nothing here reads a scene: the caller feeds depth frames with their poses.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from avskit.scene.floor_map import FloorMapParams, _Accumulator
from avskit.scene.model import Camera, Cell, GridMap


@dataclass(frozen=True)
class OnlineMapParams:
    """Parameters of the online map (module docstring); the floor-map rule's own are ``floor``."""

    floor: FloorMapParams = field(default_factory=FloorMapParams)
    extent: float = 30.0
    log_free: float = -0.4
    log_occ: float = 0.85
    log_clamp: float = 4.0
    obstacle_zmin: float = 0.15
    obstacle_zmax: float = 2.0
    frontier_bin: float = 0.2
    min_unknown_cells: int = 9
    #: pseudo-locations per frontier bin (the prior weight of the unexplored space behind it)
    frontier_copies: int = 1
    #: a detection whose map point is farther than this from every candidate location of
    #: the map built so far is not localised (dropped for this step)
    localise_radius: float = 0.5
    #: docking re-plans on the grown map: after a docking run the view is rebuilt and the
    #: docking strategy runs again towards the exit point, at most this many times (0: once)
    redock: int = 8
    #: while re-planning the docking: with no known pose nearer the exit point facing it and
    #: the agent farther than this from it (m), walk to the known pose nearest the point first
    approach_distance: float = 1.0


class OnlineMap:
    """Occupancy, floor-map cells and frontiers from the depth frames fed to :meth:`integrate`."""

    def __init__(self, camera: Camera, centre_xy, params: OnlineMapParams = OnlineMapParams()) -> None:
        self.p = params
        self.camera = camera
        c = np.asarray(centre_xy, dtype=float)[:2]
        self.acc = _Accumulator(c - params.extent, c + params.extent, params.floor)
        self.res = params.floor.resolution
        self.logodds = np.zeros((self.acc.H, self.acc.W), dtype=np.float32)
        #: world (x0, y0) of the window's cell (0, 0)
        self.origin = (float(self.acc.i0[0] * self.res), float(self.acc.i0[1] * self.res))
        self.frames = 0
        self._foot: dict[str, np.ndarray] = {}
        self._foot_keys: dict[str, set] = {}
        self._marks: np.ndarray | None = None  # the integration kernel's scratch
        self._touched: np.ndarray | None = None

    # -- integration -------------------------------------------------------------------
    def integrate(self, depth_mm: np.ndarray, pose) -> None:
        """Add one depth frame seen from ``pose`` (x, y, θ)."""
        from avskit.scene.map_kernels import integrate

        p, f = self.p, self.p.floor
        depth = np.ascontiguousarray(depth_mm)
        h, w = depth.shape[:2]
        cam = self.camera if (self.camera.width, self.camera.height) == (w, h) else self.camera.scaled(w, h)
        pose = np.asarray(pose, dtype=float)
        th = pose[..., 2]
        if self._marks is None:
            self._marks = np.zeros(self.logodds.shape, dtype=np.uint8)
            self._touched = np.zeros((self.logodds.size, 2), dtype=np.int32)
        acc = self.acc
        integrate(depth, int(f.stride), float(f.max_depth * 1000.0),
                  np.array([cam.fx, cam.fy, cam.cx, cam.cy, cam.mount_height], dtype=np.float64),
                  np.array([pose[0], pose[1], np.cos(th), np.sin(th)], dtype=np.float64),
                  np.array([self.res, acc.i0[0], acc.i0[1], self.origin[0], self.origin[1]], dtype=np.float64),
                  np.array([f.occlusion_zmin, f.occlusion_zmax, f.support_zmin, p.obstacle_zmin, p.obstacle_zmax]),
                  acc.seen.reshape(acc.H, acc.W), acc.band.reshape(acc.H, acc.W), acc.sup.reshape(acc.H, acc.W),
                  self.logodds, self._marks, self._touched, np.float32(p.log_free), np.float32(p.log_occ),
                  np.float32(p.log_clamp))
        self.frames += 1

    # -- queries -----------------------------------------------------------------------
    def cells_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(row, col) window indices of world points (clipped to the window)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        col = np.floor((xy[:, 0] - self.origin[0]) / self.res).astype(np.int64)
        row = np.floor((xy[:, 1] - self.origin[1]) / self.res).astype(np.int64)
        inside = (row >= 0) & (row < self.acc.H) & (col >= 0) & (col < self.acc.W)
        return np.clip(row, 0, self.acc.H - 1), np.clip(col, 0, self.acc.W - 1), inside

    def add_footprint(self, cams_xy: np.ndarray, which: str) -> None:
        """Grow the ``which`` footprint (``"visited"``: where the robot stood, ``"known"``:
        known pose positions) by the robot's footprint around these camera positions."""
        xy = np.asarray(cams_xy, dtype=float).reshape(-1, 2)
        have = self._foot_keys.setdefault(which, set())
        new = [i for i, key in enumerate(map(tuple, np.round(xy, 6))) if key not in have and not have.add(key)]
        mask = self._foot.setdefault(which, np.zeros(self.logodds.shape, dtype=bool))
        if new:
            mask |= self._footprint(xy[new])

    def _footprint(self, cams: np.ndarray) -> np.ndarray:
        """:func:`avskit.scene.floor_map._footprint` on the window, vectorised over the
        stencil (the same operations element by element: the same cells)."""
        H, W = self.logodds.shape
        res, radius = self.res, self.p.floor.footprint_radius
        out = np.zeros((H, W), dtype=bool)
        r = int(math.ceil(radius / res)) + 1
        col = np.floor((cams[:, 0] - self.origin[0]) / res).astype(np.int64)
        row = np.floor((cams[:, 1] - self.origin[1]) / res).astype(np.int64)
        out[np.clip(row, 0, H - 1), np.clip(col, 0, W - 1)] = True
        dr, dc = np.meshgrid(np.arange(-r, r + 1), np.arange(-r, r + 1), indexing="ij")
        cr = row[:, None] + dr.reshape(1, -1)
        cc = col[:, None] + dc.reshape(1, -1)
        ok = (cr >= 0) & (cr < H) & (cc >= 0) & (cc < W)
        x = self.origin[0] + (cc.astype(float) + 0.5) * res
        y = self.origin[1] + (cr.astype(float) + 0.5) * res
        ok &= np.hypot(x - cams[:, 0:1], y - cams[:, 1:2]) <= radius
        out[cr[ok], cc[ok]] = True
        return out

    def footprint(self, which: str) -> np.ndarray:
        """(H, W) bool: the footprint of :meth:`add_footprint`."""
        return self._foot.setdefault(which, np.zeros(self.logodds.shape, dtype=bool))

    def free(self) -> np.ndarray:
        """(H, W) bool: cells the map shows traversable (log-odds < 0, or where the robot stood)."""
        return (self.logodds < 0) | self.footprint("visited")

    def known(self) -> np.ndarray:
        """(H, W) bool: cells that are free or occupied (not unknown)."""
        return (self.logodds != 0) | (self.acc.seen.reshape(self.logodds.shape) > 0) | self.footprint("visited")

    def floor_cells(self) -> GridMap:
        """The floor-map cells (occlusion / candidate / empty) of what was seen, cropped to
        the observed cells plus the margin (:mod:`avskit.scene.floor_map`'s rule, with the
        footprints of the known poses)."""
        acc, p = self.acc, self.p.floor
        H, W, res = acc.H, acc.W, self.res
        seen = acc.seen.reshape(H, W) > 0
        occ = acc.band.reshape(H, W) >= p.min_points
        cand = (acc.sup.reshape(H, W) >= p.min_points) & ~occ
        rad = int(math.floor(p.candidate_dilation / res + 1e-9))
        if rad > 0:
            from scipy.ndimage import binary_dilation

            yy, xx = np.mgrid[-rad:rad + 1, -rad:rad + 1]
            cand = binary_dilation(cand, structure=(xx ** 2 + yy ** 2) <= rad * rad) & seen & ~occ
        foot = self.footprint("known")
        cells = np.full((H, W), Cell.EMPTY, dtype=np.uint8)
        cells[occ] = Cell.OCCLUSION
        cells[cand] = Cell.CANDIDATE
        cells[foot] = Cell.EMPTY
        r0, r1, c0, c1 = self._bbox(seen | foot, int(round(p.margin / res)))
        origin = (float((acc.i0[0] + c0) * res), float((acc.i0[1] + r0) * res))
        return GridMap(np.ascontiguousarray(cells[r0:r1, c0:c1]), origin, res)

    def _bbox(self, mask: np.ndarray, margin: int) -> tuple[int, int, int, int]:
        rows = np.flatnonzero(mask.any(axis=1))
        cols = np.flatnonzero(mask.any(axis=0))
        H, W = mask.shape
        if rows.size == 0:
            return 0, H, 0, W
        return (max(rows[0] - margin, 0), min(rows[-1] + margin + 1, H),
                max(cols[0] - margin, 0), min(cols[-1] + margin + 1, W))

    def frontier_cells(self) -> np.ndarray:
        """(m, 2) window (row, col) of the frontier cells (module docstring)."""
        from scipy.ndimage import label

        known = self.known()
        r0, r1, c0, c1 = self._bbox(known, 2)
        known = known[r0:r1, c0:c1]
        free = self.free()[r0:r1, c0:c1]
        unknown = ~known
        lab, n = label(unknown)
        if n == 0:
            return np.zeros((0, 2), np.int64)
        sizes = np.bincount(lab.reshape(-1))
        big = sizes >= self.p.min_unknown_cells
        # a region touching the crop's border is part of the unknown outside: big
        for edge in (lab[0], lab[-1], lab[:, 0], lab[:, -1]):
            big[edge] = True
        big[0] = False
        region = big[lab]
        near = np.zeros_like(region)
        near[1:, :] |= region[:-1, :]
        near[:-1, :] |= region[1:, :]
        near[:, 1:] |= region[:, :-1]
        near[:, :-1] |= region[:, 1:]
        rc = np.argwhere(free & near & (self.logodds[r0:r1, c0:c1] <= 0))
        return rc + np.array([r0, c0])

    def frontier_locations(self) -> np.ndarray:
        """(f, 2) world xy of the frontier pseudo-locations, one per bin, in bin order."""
        rc = self.frontier_cells()
        if rc.shape[0] == 0:
            return np.zeros((0, 2))
        b = max(1, int(round(self.p.frontier_bin / self.res)))
        # world-aligned bins: global cell index // b
        gr = rc[:, 0] + int(self.acc.i0[1])
        gc = rc[:, 1] + int(self.acc.i0[0])
        key = (gr // b) * 1_000_003 + (gc // b)
        order = np.argsort(key, kind="stable")
        key, rc = key[order], rc[order].astype(float)
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        counts = np.diff(np.r_[starts, key.size])
        group = np.repeat(np.arange(starts.size), counts)
        mean = np.add.reduceat(rc, starts, axis=0) / counts[:, None]  # integer sums: exact in any order
        d2 = ((rc - mean[group]) ** 2).sum(axis=1)
        first = np.lexsort((d2, group))[starts]  # per bin the nearest cell to its mean, first on ties
        out = rc[first]
        x = self.origin[0] + (out[:, 1] + 0.5) * self.res
        y = self.origin[1] + (out[:, 0] + 0.5) * self.res
        return np.stack([x, y], axis=-1)

    def explored_cells(self) -> int:
        """How many cells the map knows (free or occupied)."""
        return int(self.known().sum())


def visibility_block(grid, poses: np.ndarray, locations: np.ndarray) -> np.ndarray:
    """:func:`avskit.scene.visibility.compute_visibility` at its defaults, in one kernel over
    all poses at once (:func:`visibility_into`: the same bits)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    locations = np.asarray(locations, dtype=np.float64).reshape(-1, 2)
    out = np.zeros((locations.shape[0], poses.shape[0]), dtype=bool)
    positions, pos_of = np.unique(poses[:, :2], axis=0, return_inverse=True)
    visibility_into(out, grid, poses, np.arange(out.shape[1]), pos_of, positions, locations, np.arange(out.shape[0]))
    return out.T


def visibility_into(store: np.ndarray, grid, poses: np.ndarray, rows, pos_of, positions, locations, cols,
                    changed: np.ndarray | None = None, occluded: np.ndarray | None = None) -> bool:
    """Write f_L (:func:`avskit.scene.visibility.compute_visibility` at its defaults) of
    poses ``rows`` × locations ``cols`` into ``store[cols][:, rows]`` (store: locations ×
    poses, C order) in place; True if a bit changed. ``occluded``: ``grid``'s occlusion
    cells as a bool mask, when the caller has it. ``pos_of[i]`` indexes pose i's position in ``positions`` (the grouping that
    traces a line of sight once per position). ``changed`` ((H, W) bool on ``grid``): the
    occlusion cells that changed since the block was last computed — only the pairs whose
    segment may cross one are traced again (:func:`avskit.scene.map_kernels.visibility`)."""
    from avskit.scene.map_kernels import summed_area, visibility
    from avskit.scene.visibility import VisibilityParams

    rows, cols = np.asarray(rows, dtype=np.int64).reshape(-1), np.asarray(cols, dtype=np.int64).reshape(-1)
    if rows.size == 0 or cols.size == 0:
        return False
    if changed is None:
        flips = np.zeros((0, 0), np.int64)
    else:
        flips = summed_area(np.ascontiguousarray(changed))
    vp = VisibilityParams()
    occ = np.ascontiguousarray(grid.cells == Cell.OCCLUSION if occluded is None else occluded)
    return bool(visibility(occ, float(grid.origin[0]), float(grid.origin[1]), float(grid.resolution),
                           np.ascontiguousarray(poses, dtype=np.float64), rows,
                           np.asarray(pos_of, dtype=np.int64).reshape(-1), np.ascontiguousarray(positions, dtype=np.float64),
                           np.ascontiguousarray(locations, dtype=np.float64), cols, float(vp.hfov),
                           float(vp.max_range), float(vp.min_range), store, flips))
