"""Shared test fixtures: a tiny hand-built scene that needs no generator or numba."""
from __future__ import annotations

import math

import numpy as np
import pytest

from avskit.scene import ACTIONS, AVD_CAMERA, Cell, GridMap, Scene, Target


def make_grid_scene(width: int = 4, height: int = 3, spacing: float = 0.5, name: str = "tiny",
                    fov_deg: float = 90.0, max_range: float = 1.2) -> Scene:
    """Poses on a ``width × height`` lattice with 4 headings (E, N, W, S).

    Candidate locations: one row of cells above the lattice (y = height·spacing) and one
    below (y = −spacing). L: within ``max_range`` and ``fov_deg`` (no occlusion).
    Target 1 sits above the top-right corner; its destination is the pose below it
    facing north.
    """
    headings = [0.0, math.pi / 2, math.pi, -math.pi / 2]
    idx = {}
    poses = []
    for r in range(height):
        for c in range(width):
            for h, th in enumerate(headings):
                idx[(c, r, h)] = len(poses)
                poses.append((c * spacing, r * spacing, th))
    n = len(poses)
    step = {0: (1, 0), 1: (0, 1), 2: (-1, 0), 3: (0, -1)}
    nxt = np.full((n, 4), -1, np.int32)
    for (c, r, h), i in idx.items():
        dc, dr = step[h]
        nxt[i, 0] = idx.get((c + dc, r + dr, h), -1)
        nxt[i, 1] = idx.get((c - dc, r - dr, h), -1)
        nxt[i, 2] = idx[(c, r, (h - 1) % 4)]  # clockwise = heading − 90°
        nxt[i, 3] = idx[(c, r, (h + 1) % 4)]
    locs = [(c * spacing, height * spacing) for c in range(width)] + \
           [(c * spacing, -spacing) for c in range(width)]
    locs = np.array(locs, float)
    P = np.array(poses)
    d = locs[None, :, :] - P[:, None, :2]
    dist = np.hypot(d[..., 0], d[..., 1])
    bearing = np.arctan2(d[..., 1], d[..., 0])
    err = np.abs((bearing - P[:, None, 2] + np.pi) % (2 * np.pi) - np.pi)
    L = (dist <= max_range) & (err <= math.radians(fov_deg) / 2)
    cells = np.zeros((height + 2, width), np.uint8)
    cells[0, :] = Cell.CANDIDATE
    cells[-1, :] = Cell.CANDIDATE
    grid = GridMap(cells, (-spacing / 2, -1.5 * spacing), spacing)
    tloc = width - 1
    dest = idx[(width - 1, height - 1, 1)]
    boxes = []
    for i in range(n):
        if L[i, tloc]:
            boxes.append(np.array([[900, 500, 1100, 700, 1, 1]], np.int64))
        else:
            boxes.append(np.zeros((0, 6), np.int64))
    t = Target(1, "red_cup", tloc, np.array([locs[tloc, 0], locs[tloc, 1], 0.8]), np.array([0.1, 0.1, 0.12]),
               np.array([dest]), np.array([idx[(0, 0, 0)], idx[(1, 0, 2)]]))
    return Scene(name, P, nxt, grid, locs, L, AVD_CAMERA, {1: t}, boxes, difficulty="easy", source="test")


@pytest.fixture
def tiny_scene() -> Scene:
    return make_grid_scene()


@pytest.fixture
def registry_plugin():
    """Register an in-process plugin for one test; unregistered in ``finally``."""
    from avskit.registry import get_registry

    reg = get_registry()
    added = []

    def add(obj, name):
        reg.add_plugin(obj, name)
        added.append(name)
        return reg

    try:
        yield add
    finally:
        for name in added:
            reg.remove_plugin(name)


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", default=False,
                     help="also run the slow tests (every benchmark scene generated from scratch)")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="slow: run with --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
