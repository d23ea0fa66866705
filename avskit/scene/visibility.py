"""The visibility function f_L (paper §3.1, matrix L): which candidate locations each pose sees.

Location j is visible from pose i when

1. its cell centre lies inside the camera's horizontal field of view around the heading,
2. its distance from the pose position is within [``min_range``, ``max_range``], and
3. the 2D segment from the pose position to the location's cell centre crosses no
   :attr:`Cell.OCCLUSION` cell, the location's own cell and the pose's cell excluded
   (exact grid traversal, Amanatides & Woo).

Poses share positions (AVD: 12 headings per position), so the occlusion test runs once
per (distinct position, location) pair in a numba kernel and the angular/range test per
heading is vectorised numpy. numba is imported on first use only.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avskit.scene.model import AVD_CAMERA, Cell, GridMap


@dataclass(frozen=True)
class VisibilityParams:
    """Parameters of f_L.

    * ``hfov`` — horizontal field of view (rad); default AVD's camera (≈ 83.8°).
    * ``max_range`` — farthest visible location (m). 3 m: farther, a small object spans
      too few pixels for a detector (AVD boxes beyond ~3 m are mostly difficulty 4–5).
    * ``min_range`` — nearest visible location (m). 0.4 m: closer, an object on a table
      (≈ 0.75 m) is below the image of a camera at 1 m (vertical half-FOV ≈ 27°).
    """

    hfov: float = AVD_CAMERA.hfov
    max_range: float = 3.0
    min_range: float = 0.4


def _occlusion_kernel():
    """The compiled (positions × locations) line-of-sight kernel (built once, cached on disk)."""
    global _KERNEL
    if _KERNEL is not None:
        return _KERNEL
    import numba as nb

    from avskit.scene.map_kernels import segment_clear

    @nb.njit(cache=True, parallel=True, nogil=True)
    def clear_lines(occ, x0, y0, res, pos, loc, max_range):  # pragma: no cover - compiled
        P = pos.shape[0]
        K = loc.shape[0]
        out = np.zeros((P, K), dtype=np.bool_)
        for p in nb.prange(P):
            for j in range(K):
                dxw = loc[j, 0] - pos[p, 0]
                dyw = loc[j, 1] - pos[p, 1]
                if dxw * dxw + dyw * dyw > max_range * max_range:
                    continue
                out[p, j] = segment_clear(occ, x0, y0, res, pos[p, 0], pos[p, 1], loc[j, 0], loc[j, 1])
        return out

    _KERNEL = clear_lines
    return _KERNEL


_KERNEL = None


def line_of_sight(grid: GridMap, positions: np.ndarray, locations: np.ndarray,
                  max_range: float = np.inf) -> np.ndarray:
    """(P, k) bool: the segment position → location crosses no occlusion cell (within ``max_range``).

    Pairs farther than ``max_range`` are reported False without tracing.
    """
    occ = np.ascontiguousarray(grid.cells == Cell.OCCLUSION)
    pos = np.ascontiguousarray(np.asarray(positions, dtype=np.float64).reshape(-1, 2))
    loc = np.ascontiguousarray(np.asarray(locations, dtype=np.float64).reshape(-1, 2))
    mr = float(max_range) if np.isfinite(max_range) else 1e18
    return _occlusion_kernel()(occ, float(grid.origin[0]), float(grid.origin[1]), float(grid.resolution),
                               pos, loc, mr)


def compute_visibility(grid: GridMap, poses: np.ndarray, locations: np.ndarray, *,
                       hfov: float = VisibilityParams.hfov, max_range: float = VisibilityParams.max_range,
                       min_range: float = VisibilityParams.min_range) -> np.ndarray:
    """f_L: (n, k) bool, L[i, j] = location j visible from pose i (see module docstring).

    ``poses`` (n, 3) x, y, θ; ``locations`` (k, 2) world xy (normally the candidate cells'
    centres). Positions are grouped exactly (poses of one robot position share x, y).
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    locations = np.asarray(locations, dtype=np.float64).reshape(-1, 2)
    n, k = poses.shape[0], locations.shape[0]
    if n == 0 or k == 0:
        return np.zeros((n, k), dtype=bool)
    positions, inverse = np.unique(poses[:, :2], axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    clear = line_of_sight(grid, positions, locations, max_range)  # (P, k)
    out = np.empty((n, k), dtype=bool)
    half = hfov / 2.0
    # per distinct position: distances/bearings once, then every heading of that position
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(positions.shape[0] + 1))
    for p in range(positions.shape[0]):
        idx = order[bounds[p]:bounds[p + 1]]
        d = locations - positions[p]
        dist = np.hypot(d[:, 0], d[:, 1])
        bearing = np.arctan2(d[:, 1], d[:, 0])
        base = clear[p] & (dist <= max_range) & (dist >= min_range)
        diff = bearing[None, :] - poses[idx, 2][:, None]
        diff = (diff + np.pi) % (2 * np.pi) - np.pi
        out[idx] = base[None, :] & (np.abs(diff) <= half)
    return out


def visibility(grid: GridMap, poses: np.ndarray, locations: np.ndarray,
               params: VisibilityParams = VisibilityParams()) -> np.ndarray:
    """:func:`compute_visibility` with a :class:`VisibilityParams`."""
    return compute_visibility(grid, poses, locations, hfov=params.hfov, max_range=params.max_range,
                              min_range=params.min_range)
