"""numba kernels on the floor grid: the online map's (:mod:`avskit.scene.online_map`) and the
line of sight of f_L (:func:`segment_clear`, also :mod:`avskit.scene.visibility`'s). Importing
this module imports numba; the kernels compile on first use (cached on disk).

* :func:`integrate_kernel` — one depth frame into the map in one pass: back-projection of
  every ``stride``-th pixel (the operations of
  :func:`avskit.scene.projection.backproject_depth_image`, in its order), the floor-map
  point counts, the 2D rays and the log-odds update of the cells they touched. Only the
  cells a ray touched are visited (the map window is not swept per frame).
* :func:`visibility_kernel` — f_L for a block of poses × locations (the tests of
  :func:`avskit.scene.visibility.compute_visibility`), with the line of sight traced once
  per (position, location) pair and only where some heading of that position has the
  location in range and in view.

Both give bit for bit what the numpy code they replace gives (``tests/core/episode/test_unknown_map.py``).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np


@nb.njit(cache=True, nogil=True)
def integrate(depth, stride, max_mm, cam, pose, grid, z_bands, seen, band, sup,
              logodds, marks, touched, log_free, log_occ, clamp):  # pragma: no cover - compiled
    """cam: fx, fy, cx, cy, mount height; pose: x, y, cos θ, sin θ; grid: res, i0 col, i0 row,
    origin x, y; z_bands: occlusion zmin, zmax, support zmin, obstacle zmin, zmax; marks: a
    zeroed scratch (left zeroed), touched: (H·W, 2) scratch. Returns the points used."""
    fx, fy, ccx, ccy, mh = cam[0], cam[1], cam[2], cam[3], cam[4]
    px, py, c, s = pose[0], pose[1], pose[2], pose[3]
    res, i0c, i0r, ox, oy = grid[0], int(grid[1]), int(grid[2]), grid[3], grid[4]
    H, W = logodds.shape
    cxc, cyc = (px - ox) / res, (py - oy) / res
    n_pts, n_touch = 0, 0
    for r in range(0, depth.shape[0], stride):
        for col in range(0, depth.shape[1], stride):
            d = depth[r, col]
            if d == 0 or d > max_mm:
                continue
            n_pts += 1
            z = d / 1000.0
            xc = (col - ccx) / fx * z
            yc = (r - ccy) / fy * z
            X = px + xc * s + yc * 0.0 + z * c
            Y = py + xc * -c + yc * 0.0 + z * s
            Z = mh + xc * 0.0 + yc * -1.0 + z * 0.0
            ci = int(math.floor(X / res)) - i0c
            ri = int(math.floor(Y / res)) - i0r
            if 0 <= ci < W and 0 <= ri < H:
                seen[ri, ci] += 1
                if z_bands[0] <= Z <= z_bands[1]:
                    band[ri, ci] += 1
                if z_bands[2] <= Z < z_bands[0]:
                    sup[ri, ci] += 1
            if Z > z_bands[4]:
                continue
            n_touch = _ray(marks, touched, n_touch, cxc, cyc, (X - ox) / res, (Y - oy) / res,
                           Z >= z_bands[3])
    for t in range(n_touch):
        y, x = touched[t, 0], touched[t, 1]
        v = logodds[y, x] + (log_free if marks[y, x] == 1 else log_occ)
        logodds[y, x] = min(max(v, -clamp), clamp)
        marks[y, x] = 0
    return n_pts


@nb.njit(cache=True, nogil=True)
def _traversal(px, py, qx, qy):  # pragma: no cover - compiled
    """The start of a grid traversal from p to q in cell units (Amanatides & Woo): the start
    and end cells, the steps, the t per cell and the t of the first crossing on each axis."""
    x, y = int(math.floor(px)), int(math.floor(py))
    tx, ty = int(math.floor(qx)), int(math.floor(qy))
    dx, dy = qx - px, qy - py
    sx = 1 if dx > 0 else -1
    sy = 1 if dy > 0 else -1
    tdx, tmx = 1e30, 1e30
    if dx != 0.0:
        tdx = abs(1.0 / dx)
        tmx = ((x + 1 - px) if dx > 0 else (px - x)) * tdx
    tdy, tmy = 1e30, 1e30
    if dy != 0.0:
        tdy = abs(1.0 / dy)
        tmy = ((y + 1 - py) if dy > 0 else (py - y)) * tdy
    return x, y, tx, ty, sx, sy, tdx, tdy, tmx, tmy


@nb.njit(cache=True, nogil=True)
def _ray(marks, touched, n_touch, px, py, qx, qy, hit):  # pragma: no cover - compiled
    """Mark the cells of one 2D ray (grid traversal, Amanatides & Woo): 1 passed, 2 an
    obstacle point ended there; new cells are appended to ``touched``."""
    H, W = marks.shape
    x, y, tx, ty, sx, sy, tdx, tdy, tmx, tmy = _traversal(px, py, qx, qy)
    n = abs(tx - x) + abs(ty - y)
    for _ in range(n + 1):
        if x == tx and y == ty:
            break
        if 0 <= x < W and 0 <= y < H and marks[y, x] == 0:
            marks[y, x] = 1
            touched[n_touch, 0], touched[n_touch, 1] = y, x
            n_touch += 1
        if tmx < tmy:
            x += sx
            tmx += tdx
        else:
            y += sy
            tmy += tdy
    if 0 <= tx < W and 0 <= ty < H:
        if marks[ty, tx] == 0:
            touched[n_touch, 0], touched[n_touch, 1] = ty, tx
            n_touch += 1
            marks[ty, tx] = 1
        if hit:
            marks[ty, tx] = 2
    return n_touch



@nb.njit(cache=True, nogil=True)
def visibility(occ, x0, y0, res, poses, rows, pos_of, positions, loc, cols, hfov, max_range, min_range,
               store, flips):  # pragma: no cover - compiled
    """store[cols[b], rows[a]] = location ``loc[cols[b]]`` visible from pose ``poses[rows[a]]``
    (:func:`avskit.scene.visibility.compute_visibility`'s tests, in its operations); True if
    any bit changed. ``pos_of[i]``: the index of pose i's position in ``positions``.

    With ``flips`` (the (H + 1, W + 1) summed-area table of the occlusion cells that changed
    since the block was computed; a 0 × 0 array for none) a pair whose segment's cell box
    holds no changed cell keeps its bit (the traversal never leaves that box)."""
    P, n = positions.shape[0], rows.shape[0]
    half = hfov / 2.0
    two_pi = 2 * math.pi
    # the block's poses grouped by position (a counting sort: positions in order, rows in order within)
    start = np.zeros(P + 1, np.int64)
    for a in range(n):
        start[pos_of[rows[a]] + 1] += 1
    for p in range(P):
        start[p + 1] += start[p]
    fill = start[:P].copy()
    order = np.empty(n, np.int64)
    for a in range(n):
        k = pos_of[rows[a]]
        order[fill[k]] = rows[a]
        fill[k] += 1
    update = flips.shape[0] > 0
    changed = False
    for p in range(P):
        if start[p] == start[p + 1]:
            continue
        ppx, ppy = positions[p, 0], positions[p, 1]
        for j in cols:
            lx, ly = loc[j, 0], loc[j, 1]
            dxw, dyw = lx - ppx, ly - ppy
            dist = math.hypot(dxw, dyw)
            visible_range = dxw * dxw + dyw * dyw <= max_range * max_range and dist <= max_range and dist >= min_range
            if update and not _flipped(flips, x0, y0, res, ppx, ppy, lx, ly):
                continue
            bearing = math.atan2(dyw, dxw)
            traced = False
            clear = False
            for q in range(start[p], start[p + 1]):
                i = order[q]
                bit = False
                if visible_range:
                    diff = bearing - poses[i, 2]
                    diff = (diff + math.pi) % two_pi - math.pi
                    if abs(diff) <= half:
                        if not traced:
                            clear = segment_clear(occ, x0, y0, res, ppx, ppy, lx, ly)
                            traced = True
                        bit = clear
                if store[j, i] != bit:
                    store[j, i] = bit
                    changed = True
    return changed


@nb.njit(cache=True, nogil=True)
def summed_area(mask):  # pragma: no cover - compiled
    """(H + 1, W + 1) int64: the count of True cells above and left of each corner."""
    H, W = mask.shape
    out = np.zeros((H + 1, W + 1), np.int64)
    for r in range(H):
        run = 0
        for c in range(W):
            run += mask[r, c]
            out[r + 1, c + 1] = out[r, c + 1] + run
    return out


@nb.njit(cache=True, nogil=True)
def _flipped(flips, x0, y0, res, ax, ay, bx, by):  # pragma: no cover - compiled
    """Whether the cell box of the segment a → b (clipped to the grid) holds a changed cell."""
    H, W = flips.shape[0] - 1, flips.shape[1] - 1
    c0, c1 = int(math.floor((ax - x0) / res)), int(math.floor((bx - x0) / res))
    r0, r1 = int(math.floor((ay - y0) / res)), int(math.floor((by - y0) / res))
    c0, c1 = max(min(c0, c1), 0), min(max(c0, c1), W - 1)
    r0, r1 = max(min(r0, r1), 0), min(max(r0, r1), H - 1)
    if c0 > c1 or r0 > r1:
        return False
    return flips[r1 + 1, c1 + 1] - flips[r0, c1 + 1] - flips[r1 + 1, c0] + flips[r0, c0] > 0


@nb.njit(cache=True, nogil=True)
def segment_clear(occ, x0, y0, res, ax, ay, bx, by):  # pragma: no cover - compiled
    """The segment a → b crosses no occlusion cell, its end cells excluded
    (:func:`avskit.scene.visibility.line_of_sight`'s traversal)."""
    H, W = occ.shape
    cx, cy, ex, ey, stepx, stepy, tdx, tdy, tmx, tmy = _traversal((ax - x0) / res, (ay - y0) / res,
                                                                  (bx - x0) / res, (by - y0) / res)
    for _ in range(abs(ex - cx) + abs(ey - cy) + 2):
        if cx == ex and cy == ey:
            break
        if tmx < tmy:
            cx += stepx
            tmx += tdx
        else:
            cy += stepy
            tmy += tdy
        if cx == ex and cy == ey:
            break
        if cx < 0 or cy < 0 or cx >= W or cy >= H:
            continue
        if occ[cy, cx]:
            return False
    return True
