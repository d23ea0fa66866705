"""The floor grid-map rule shared by the synthetic generator and the AVD loader.

The map is built from what the robot's depth camera saw (the AVD loader has nothing else),
so a synthetic scene written to disk and read back gets the very same map:

1. Back-project every ``stride``-th pixel of every depth image (uint16 mm, 0 = missing,
   farther than ``max_depth`` dropped) to world xyz (:func:`points_from_depth`).
2. A cell holding ≥ ``min_points`` points with height in the **occluding band**
   [``occlusion_zmin``, ``occlusion_zmax``] is :attr:`Cell.OCCLUSION`: walls, doors' jambs,
   shelves, wardrobes, fridges. The band starts above counter height (0.95 m) plus the
   tallest object standing on it, so tables and counters do not block sight; it ends below
   door lintels (2.1 m) and the ceiling, so doorways stay open.
3. A cell holding ≥ ``min_points`` points with height in the **support band**
   [``support_zmin``, ``occlusion_zmin``) and not occlusion is a *surface* cell: table and
   counter tops and the objects on them (floor points, z ≈ 0, are below the band).
   Surface cells, dilated by ``candidate_dilation`` metres and kept inside the scanned area
   (cells holding any point), are :attr:`Cell.CANDIDATE`.
4. Cells within ``footprint_radius`` of a camera position are :attr:`Cell.EMPTY` (the robot
   stood there: nothing lies there), overriding 2 and 3.
5. Every other cell — free floor, unobserved space — is :attr:`Cell.EMPTY`: it neither
   blocks sight nor holds a candidate location. (So "empty" means "no object expected",
   which is what the POMCP model needs; traversability comes from the pose graph.)

The grid is aligned to multiples of ``resolution`` in world coordinates (origin =
floor(min / res) · res − margin) so maps of one scene built from different subsets of
data line up.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from avskit.scene.projection import backproject_depth_image
from avskit.scene.model import Camera, Cell, GridMap


@dataclass(frozen=True)
class FloorMapParams:
    """Parameters of the floor-map rule (see the module docstring).

    * ``resolution`` — cell size (m): 0.2.
    * ``occlusion_zmin`` / ``occlusion_zmax`` — occluding height band (m): 1.30 – 2.00.
    * ``support_zmin`` — lowest height of a support surface (m): 0.15 (above floor noise).
    * ``min_points`` — points a cell needs to count as occlusion / surface: 2.
    * ``footprint_radius`` — robot footprint around each camera position (m): 0.15.
    * ``candidate_dilation`` — grow surface cells by this distance (m): 0 (surface cells only).
    * ``stride`` — use every stride-th depth pixel in both directions: 4.
    * ``max_depth`` — ignore depth beyond this (m): 5.0 (AVD depth is unreliable beyond ~7 m).
    * ``margin`` — empty cells around the observed points (m): 0.4.
    """

    resolution: float = 0.2
    occlusion_zmin: float = 1.30
    occlusion_zmax: float = 2.00
    support_zmin: float = 0.15
    min_points: int = 2
    footprint_radius: float = 0.15
    candidate_dilation: float = 0.0
    stride: int = 4
    max_depth: float = 5.0
    margin: float = 0.4


def points_from_depth(depth_uint16_mm: np.ndarray, camera: Camera, pose, stride: int = 4,
                      max_depth: float = FloorMapParams.max_depth) -> np.ndarray:
    """World xyz (m, 3) of every ``stride``-th pixel of a uint16 mm depth image seen from ``pose``.

    ``camera`` may be at any resolution: it is rescaled to the depth image's size.
    """
    h, w = depth_uint16_mm.shape[:2]
    cam = camera if (camera.width, camera.height) == (w, h) else camera.scaled(w, h)
    return backproject_depth_image(depth_uint16_mm, cam, pose, stride=stride, max_depth_m=max_depth)


class _Accumulator:
    """Point counts per cell (any / occluding band / support band) on a world-aligned grid.

    Cells are indexed globally (cell i covers [i·res, (i+1)·res)), so grids built from
    different extents agree; :meth:`grid` crops to the observed cells plus the margin.
    """

    def __init__(self, lo_xy, hi_xy, params: FloorMapParams) -> None:
        self.p = params
        res = params.resolution
        slack = int(round(params.margin / res)) + 1  # so that the final crop never clips the margin
        self.i0 = np.floor(np.asarray(lo_xy, float) / res).astype(np.int64) - slack  # (col, row) of cell (0, 0)
        i1 = np.floor(np.asarray(hi_xy, float) / res).astype(np.int64) + slack + 1
        self.W, self.H = int(i1[0] - self.i0[0]), int(i1[1] - self.i0[1])
        self.seen = np.zeros(self.H * self.W, np.int64)
        self.band = np.zeros(self.H * self.W, np.int64)
        self.sup = np.zeros(self.H * self.W, np.int64)

    def add(self, pts: np.ndarray) -> None:
        if pts.shape[0] == 0:
            return
        p, res = self.p, self.p.resolution
        c = np.floor(pts[:, 0] / res).astype(np.int64) - self.i0[0]
        r = np.floor(pts[:, 1] / res).astype(np.int64) - self.i0[1]
        ok = (c >= 0) & (c < self.W) & (r >= 0) & (r < self.H)
        flat = (r * self.W + c)[ok]
        z = pts[ok, 2]
        n = self.H * self.W
        self.seen += np.bincount(flat, minlength=n)
        self.band += np.bincount(flat[(z >= p.occlusion_zmin) & (z <= p.occlusion_zmax)], minlength=n)
        self.sup += np.bincount(flat[(z >= p.support_zmin) & (z < p.occlusion_zmin)], minlength=n)

    def grid(self, cams: np.ndarray) -> GridMap:
        p, res = self.p, self.p.resolution
        H, W = self.H, self.W
        big = GridMap(np.zeros((H, W), np.uint8), (float(self.i0[0] * res), float(self.i0[1] * res)), res)
        seen = self.seen.reshape(H, W) > 0
        occ = self.band.reshape(H, W) >= p.min_points
        surface = (self.sup.reshape(H, W) >= p.min_points) & ~occ
        cand = surface
        rad = int(math.floor(p.candidate_dilation / res + 1e-9))
        if rad > 0:
            from scipy.ndimage import binary_dilation

            yy, xx = np.mgrid[-rad:rad + 1, -rad:rad + 1]
            cand = binary_dilation(surface, structure=(xx ** 2 + yy ** 2) <= rad * rad) & seen & ~occ
        foot = _footprint(big, cams, p.footprint_radius)
        cells = np.full((H, W), Cell.EMPTY, dtype=np.uint8)
        cells[occ] = Cell.OCCLUSION
        cells[cand] = Cell.CANDIDATE
        cells[foot] = Cell.EMPTY
        # crop to the observed cells (points or footprints) plus the margin, keeping the alignment
        rows, cols = np.nonzero(seen | foot)
        m = int(round(p.margin / res))
        r0, r1 = max(rows.min() - m, 0), min(rows.max() + m + 1, H)
        c0, c1 = max(cols.min() - m, 0), min(cols.max() + m + 1, W)
        origin = (float((self.i0[0] + c0) * res), float((self.i0[1] + r0) * res))
        return GridMap(np.ascontiguousarray(cells[r0:r1, c0:c1]), origin, res)


def build_floor_map(points_xyz: np.ndarray, camera_xy: np.ndarray,
                    params: FloorMapParams = FloorMapParams()) -> GridMap:
    """The floor :class:`GridMap` from back-projected depth points and camera positions."""
    pts = np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    cams = np.asarray(camera_xy, dtype=np.float64).reshape(-1, 2)
    allxy = np.concatenate([pts[:, :2], cams], axis=0)
    if allxy.shape[0] == 0:
        raise ValueError("build_floor_map: no points and no camera positions")
    acc = _Accumulator(allxy.min(axis=0), allxy.max(axis=0), params)
    acc.add(pts)
    return acc.grid(cams)


def _footprint(grid: GridMap, cams: np.ndarray, radius: float) -> np.ndarray:
    """Cells whose centre is within ``radius`` of a camera position (always the camera's own cell)."""
    H, W = grid.shape
    out = np.zeros((H, W), dtype=bool)
    if cams.shape[0] == 0:
        return out
    res = grid.resolution
    r = int(math.ceil(radius / res)) + 1
    rc = grid.world_to_cell(cams)
    out[np.clip(rc[:, 0], 0, H - 1), np.clip(rc[:, 1], 0, W - 1)] = True
    for dr in range(-r, r + 1):
        for dc in range(-r, r + 1):
            cr, cc = rc[:, 0] + dr, rc[:, 1] + dc
            ok = (cr >= 0) & (cr < H) & (cc >= 0) & (cc < W)
            centre = grid.cell_to_world(np.stack([cr, cc], axis=-1))
            ok &= np.hypot(centre[:, 0] - cams[:, 0], centre[:, 1] - cams[:, 1]) <= radius
            out[cr[ok], cc[ok]] = True
    return out


def floor_map_from_depth(depths: Iterable[np.ndarray], poses: np.ndarray, camera: Camera,
                         params: FloorMapParams = FloorMapParams()) -> GridMap:
    """:func:`build_floor_map` over a scene's depth images (one per pose, in pose order), streamed.

    This is the one entry point both the AVD loader (depth PNGs) and the synthetic
    generator (rendered depth, quantised to mm) call, so both get the same map. Equal to
    ``build_floor_map(concatenated points_from_depth(...), poses[:, :2], params)``.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    cams = poses[:, :2]
    if cams.shape[0] == 0:
        raise ValueError("floor_map_from_depth: no poses")
    # every point lies within max_depth · (ray length / z ≤ 2, for any sane camera) of its camera
    reach = 2.0 * params.max_depth
    acc = _Accumulator(cams.min(axis=0) - reach, cams.max(axis=0) + reach, params)
    for i, d in enumerate(depths):
        acc.add(points_from_depth(d, camera, poses[i], params.stride, params.max_depth))
    return acc.grid(cams)


def candidate_locations(grid: GridMap) -> np.ndarray:
    """(k, 2) world xy of the candidate cells' centres, row-major (row = y index, then column)."""
    rc = np.argwhere(grid.cells == Cell.CANDIDATE)
    return grid.cell_to_world(rc).reshape(-1, 2)


def location_cells(grid: GridMap) -> np.ndarray:
    """(k, 2) (row, col) of the candidate cells, in :func:`candidate_locations` order."""
    return np.argwhere(grid.cells == Cell.CANDIDATE)
