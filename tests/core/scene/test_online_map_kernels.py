"""The online map's kernels (:mod:`avskit.scene.map_kernels`) give what the plain rules give:
a frame's integration against a step-by-step reference (back-projection, point counts, rays,
log-odds), and an incremental visibility update against the visibility computed afresh."""
from __future__ import annotations

import math

import numpy as np
import pytest

from avskit.api import load_scene
from avskit.scene.floor_map import points_from_depth
from avskit.scene.model import Cell, GridMap
from avskit.scene.online_map import OnlineMap, visibility_block, visibility_into


@pytest.fixture(scope="module")
def scene():
    return load_scene("easy")


def reference_integrate(m: OnlineMap, depth, pose) -> None:
    """The online map's rule written out: numpy back-projection and counts, one Python ray per point."""
    p, f = m.p, m.p.floor
    pts = points_from_depth(depth, m.camera, pose, f.stride, f.max_depth)
    m.acc.add(pts)
    pts = pts[pts[:, 2] <= p.obstacle_zmax]
    marks = np.zeros(m.logodds.shape, np.uint8)
    H, W = marks.shape
    cx, cy = (pose[0] - m.origin[0]) / m.res, (pose[1] - m.origin[1]) / m.res
    for x_w, y_w, z in pts:
        qx, qy = (x_w - m.origin[0]) / m.res, (y_w - m.origin[1]) / m.res
        x, y, tx, ty = math.floor(cx), math.floor(cy), math.floor(qx), math.floor(qy)
        dx, dy = qx - cx, qy - cy
        tdx, tdy = (abs(1 / dx) if dx else 1e30), (abs(1 / dy) if dy else 1e30)
        tmx = ((x + 1 - cx) if dx > 0 else (cx - x)) * tdx if dx else 1e30
        tmy = ((y + 1 - cy) if dy > 0 else (cy - y)) * tdy if dy else 1e30
        for _ in range(abs(tx - x) + abs(ty - y) + 1):
            if (x, y) == (tx, ty):
                break
            if 0 <= x < W and 0 <= y < H and marks[y, x] == 0:
                marks[y, x] = 1
            if tmx < tmy:
                x, tmx = x + (1 if dx > 0 else -1), tmx + tdx
            else:
                y, tmy = y + (1 if dy > 0 else -1), tmy + tdy
        if 0 <= tx < W and 0 <= ty < H:
            if z >= p.obstacle_zmin:
                marks[ty, tx] = 2
            elif marks[ty, tx] == 0:
                marks[ty, tx] = 1
    m.logodds[marks == 1] += p.log_free
    m.logodds[marks == 2] += p.log_occ
    np.clip(m.logodds, -p.log_clamp, p.log_clamp, out=m.logodds)


def test_a_frame_is_integrated_as_the_rule_says(scene):
    fast = OnlineMap(scene.camera, scene.poses[0, :2])
    ref = OnlineMap(scene.camera, scene.poses[0, :2])
    for i in np.random.default_rng(3).choice(scene.n, 6, replace=False):
        depth = scene.frames.depth(int(i))
        fast.integrate(depth, scene.poses[i])
        reference_integrate(ref, depth, scene.poses[i])
        assert fast._marks is not None and not fast._marks.any()  # the scratch is left zeroed
    for a, b in ((fast.acc.seen, ref.acc.seen), (fast.acc.band, ref.acc.band), (fast.acc.sup, ref.acc.sup)):
        assert np.array_equal(a, b)
    assert np.array_equal(fast.logodds, ref.logodds)
    assert (fast.logodds > 0).any() and (fast.logodds < 0).any()


def test_an_incremental_visibility_update_is_the_visibility_afresh(scene):
    rng = np.random.default_rng(4)
    cells = scene.grid.cells.copy()
    occ = np.flatnonzero(cells.reshape(-1) == Cell.OCCLUSION)
    free = np.flatnonzero(cells.reshape(-1) == Cell.EMPTY)
    before = GridMap(cells, scene.grid.origin, scene.grid.resolution)
    after_cells = cells.copy().reshape(-1)
    after_cells[rng.choice(occ, 15, replace=False)] = Cell.EMPTY  # walls opened ...
    after_cells[rng.choice(free, 15, replace=False)] = Cell.OCCLUSION  # ... and closed
    after = GridMap(after_cells.reshape(cells.shape), scene.grid.origin, scene.grid.resolution)
    rows = np.sort(rng.choice(scene.n, 200, replace=False))
    cols = np.arange(scene.k)
    positions, pos_of = np.unique(scene.poses[:, :2], axis=0, return_inverse=True)
    store = np.zeros((scene.k, scene.n), bool)  # location × pose
    assert visibility_into(store, before, scene.poses, rows, pos_of, positions, scene.locations, cols)
    assert np.array_equal(store[:, rows].T, visibility_block(before, scene.poses[rows], scene.locations))
    changed = before.cells != after.cells
    moved = visibility_into(store, after, scene.poses, rows, pos_of, positions, scene.locations, cols, changed)
    fresh = visibility_block(after, scene.poses[rows], scene.locations)
    assert moved and np.array_equal(store[:, rows].T, fresh)
    assert not store[:, np.setdiff1d(np.arange(scene.n), rows)].any()  # other poses untouched
    assert not visibility_into(store, after, scene.poses, rows, pos_of, positions, scene.locations, cols,
                               np.zeros_like(changed))  # nothing changed: nothing traced, nothing moved
