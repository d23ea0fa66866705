"""Shared fakes and builders for the tests (importable as ``import fakes``: ``tests/`` is
on ``sys.path`` through ``tests/conftest.py``).

It is also a plugin module: the hook implementations at the bottom register tiny
in-process components and scenes (names ``t_*``) so that evaluation tests do not depend on
the real planners' speed. Evaluation runs load it with ``plugins=(PLUGIN,)`` /
``--plugin fakes``; spawned eval workers import it through the run's ``plugin_paths``
(this folder), and subprocesses started by a test get :func:`subprocess_env`.
Nothing here is a test; no test module imports another test module.
"""
from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
import types
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avskit.hookspecs import hookimpl
from avskit.interfaces import (BeliefUpdater, Detection, Detector, DockingStrategy, Exit, Observation, Planner,
                               SceneSource, TerminationRule, legal_actions)
from avskit.scene import AVD_CAMERA, Camera, Cell, GridMap, Scene, Target

#: this folder (on sys.path in the tests, in PYTHONPATH for their subprocesses)
HERE = Path(__file__).resolve().parent
#: the repository root
REPO = HERE.parent
#: the plugin module name of this file (``--plugin fakes``)
PLUGIN = __name__
METHOD = "t_uniform+t_first+t_path+t_random"
METHOD_NEVER = "t_uniform+t_never+t_path+t_random"
#: the ``avskit`` command in a subprocess (the console script's entry point)
CLI = [sys.executable, "-c", "from avskit.cli import main; main()"]


def subprocess_env(**extra: str) -> dict:
    """The environment of a subprocess that must import this module (``--plugin fakes``)."""
    path = os.pathsep.join(p for p in [str(HERE), os.environ.get("PYTHONPATH", "")] if p)
    return dict(os.environ, PYTHONPATH=path, **extra)


def default_sigint() -> None:
    """In a child about to run the CLI: Ctrl-C as a terminal user has it. A test suite
    started as a background job (``cmd &`` in a script) runs with SIGINT ignored, and an
    ignored signal stays ignored in every child, so the CLI would never see one."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def cli_app():
    """The CLI's Typer app (for typer's CliRunner)."""
    from avskit.cli import app

    return app


# --------------------------------------------------------------------------- scenes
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


# --------------------------------------------------------------------------- evaluation fakes
def make_scene(name: str = "t_easy_1", size: int = 5, n_targets: int = 3, starts: int = 3,
               difficulty: str | None = None) -> Scene:
    """A size×size lattice of positions (0.5 m apart) × 4 headings in a walled room;
    candidate cells along the walls; targets on candidate cells."""
    seed = sum(name.encode())
    rng = np.random.default_rng(seed)
    res = 0.25
    cells_n = size * 2 + 4
    cells = np.full((cells_n, cells_n), int(Cell.EMPTY), np.uint8)
    cells[0, :] = cells[-1, :] = cells[:, 0] = cells[:, -1] = int(Cell.OCCLUSION)
    cells[1, 1:-1] = cells[-2, 1:-1] = cells[1:-1, 1] = cells[1:-1, -2] = int(Cell.CANDIDATE)
    grid = GridMap(cells, (0.0, 0.0), res)
    rc = np.argwhere(cells == int(Cell.CANDIDATE))
    locations = grid.cell_to_world(rc)
    heads = np.array([0, np.pi / 2, np.pi, 3 * np.pi / 2])
    poses, index = [], {}
    for i in range(size):
        for j in range(size):
            for h in range(4):
                index[(i, j, h)] = len(poses)
                poses.append((0.75 + 0.5 * i, 0.75 + 0.5 * j, heads[h]))
    poses = np.array(poses)
    n = len(poses)
    step = [(1, 0), (0, 1), (-1, 0), (0, -1)]
    nxt = np.full((n, 4), -1, np.int32)
    for (i, j, h), p in index.items():
        di, dj = step[h]
        if (i + di, j + dj, h) in index:
            nxt[p, 0] = index[(i + di, j + dj, h)]
        if (i - di, j - dj, h) in index:
            nxt[p, 1] = index[(i - di, j - dj, h)]
        nxt[p, 2] = index[(i, j, (h - 1) % 4)]
        nxt[p, 3] = index[(i, j, (h + 1) % 4)]
    d = locations[None, :, :] - poses[:, None, :2]
    dist = np.hypot(d[..., 0], d[..., 1])
    ang = np.arctan2(d[..., 1], d[..., 0]) - poses[:, None, 2]
    ang = (ang + np.pi) % (2 * np.pi) - np.pi
    L = (np.abs(ang) <= np.radians(40)) & (dist <= 2.0)
    targets = {}
    locs = rng.choice(len(locations), size=n_targets, replace=False)
    boxes = [[] for _ in range(n)]
    for t, j in enumerate(locs, start=1):
        j = int(j)
        dest = np.flatnonzero(L[:, j] & (dist[:, j] <= 1.1) & (np.abs(ang[:, j]) <= np.radians(25)))
        if dest.size == 0:
            dest = np.array([int(np.argmin(np.where(L[:, j], dist[:, j], np.inf)))])
        st = rng.choice(np.setdiff1d(np.arange(n), dest), size=starts, replace=False)
        pos = np.array([locations[j, 0], locations[j, 1], 0.5])
        targets[t] = Target(t, f"obj{t}", j, pos, np.array([0.1, 0.1, 0.2]), dest, np.sort(st))
        for p in np.flatnonzero(L[:, j]):
            boxes[p].append([100, 100, 200, 220, t, 1])
    gt = [np.array(b, dtype=np.int64).reshape(-1, 6) for b in boxes]
    diff = difficulty or next((x for x in ("easy", "medium", "hard") if x in name), None)
    return Scene(name, poses, nxt, grid, locations, L, Camera(640, 480, 500, 500, 320, 240), targets, gt,
                 difficulty=diff, source="t_fake")


FAKE_SCENES = {"t_easy_1": dict(size=4), "t_easy_2": dict(size=4, n_targets=2),
               "t_hard_1": dict(size=6, n_targets=3, starts=4)}


class FakeSource(SceneSource):
    # sorts before "avd": api.load_scene asks the sources in name order after "synthetic"
    name = "_t_fake"

    def list_scenes(self):
        return [{"name": n} for n in FAKE_SCENES]

    def has_scene(self, name):
        return name in FAKE_SCENES

    def load(self, name):
        return make_scene(name, **FAKE_SCENES[name])


class NoisyGT(Detector):
    """GT boxes plus, with probability ``fp``, a false detection at a random location;
    ``delay`` seconds of sleep per frame (to make runs slow enough to kill)."""

    name = "t_noisy"

    @dataclass(frozen=True)
    class Options:
        fp: float = 0.05
        delay: float = 0.0
        crash_target: int = -1  # raise in episodes of this target (a component bug)
        die_target: int = -1  # the worker process dies (like an OOM kill) on this target

    def reset(self, scene, target, rng):
        self.rng = rng
        if target.instance_id == self.options.die_target:
            os._exit(9)
        if target.instance_id == self.options.crash_target:
            raise ValueError("boom")

    def detect(self, scene, pose, target):
        if self.options.delay:
            time.sleep(self.options.delay)
        out = [Detection(tuple(map(float, b[:4])), 1.0, target.instance_id,
                         (float(target.position[0]), float(target.position[1])), target.location)
               for b in scene.boxes_of(pose, target.instance_id)]
        if self.rng.random() < self.options.fp:
            j = int(self.rng.integers(scene.k))
            out.append(Detection((0, 0, 10, 10), 0.95, target.instance_id,
                                 (float(scene.locations[j, 0]), float(scene.locations[j, 1])), j))
        return out


class UniformBelief(BeliefUpdater):
    name = "t_uniform"

    def reset(self, scene, first, rng):
        self.unseen = ~first.fov.copy()
        return self._draw(rng)

    def update(self, step, rng):
        if not step.observation.detected:
            self.unseen &= ~step.observation.fov
        return self._draw(rng)

    def _draw(self, rng):
        idx = np.flatnonzero(self.unseen)
        if idx.size == 0:
            idx = np.arange(self.unseen.size)
        return rng.choice(idx, 32).astype(np.int32)


class FirstDetection(TerminationRule):
    name = "t_first"

    def reset(self, scene, target, detector):
        self.R = np.full(scene.k, 1.0 / scene.k)

    def update(self, obs):
        self.R = 0.5 * self.R + 0.5 * (obs.fov / max(1, obs.fov.sum()))
        if obs.detected:
            d = obs.detections[0]
            return Exit(d.location, d.point, "detected")
        return None

    def state(self):
        return {"R": self.R, "tau": 0.1}


class NeverTerminate(TerminationRule):
    name = "t_never"

    def reset(self, scene, target, detector):
        pass

    def update(self, obs):
        return None


class PathDocking(DockingStrategy):
    """Greedy descent on BFS distances to poses that see the location from ≤ 1.1 m."""

    name = "t_path"

    def dock(self, env, exit):
        sc = env.scene
        j = exit.location
        dist = np.hypot(*(sc.locations[j][None, :] - sc.poses[:, :2]).T)
        goals = np.flatnonzero(sc.L[:, j] & (dist <= 1.1))
        if goals.size == 0:
            return "no_path"
        dd = sc.distances_to(goals)
        if dd[env.pose] < 0:
            return "no_path"
        while dd[env.pose] > 0:
            if env.moves_left <= 0:
                return "step_limit"
            row = sc.next_pose[env.pose]
            a = int(min((a for a in range(len(row)) if row[a] >= 0), key=lambda a: dd[row[a]]))
            env.step(a)
        return "reached"


class RandomWalk(Planner):
    name = "t_random"

    def reset(self, scene, start, rng):
        self.next_pose = scene.next_pose

    def plan(self, particles, pose, visited, rng):
        legal = legal_actions(self.next_pose, pose)
        return int(legal[rng.integers(legal.size)])


def config(**kw):
    """An :class:`~avskit.evaluation.EvalConfig` over the fake scenes, methods and detector."""
    from avskit.evaluation import EvalConfig

    base = dict(scenes=["t_easy_1", "t_easy_2", "t_hard_1"], methods=[METHOD, METHOD_NEVER],
                detector="t_noisy", seed=3, max_moves=60, plugins=(PLUGIN,))
    base.update(kw)
    return EvalConfig(**base)


def sorted_lines(path: Path) -> list[str]:
    return sorted(path.read_text().splitlines())


def register_fakes() -> None:
    """Register this module's components (idempotent), as an eval run does."""
    from avskit.evaluation.plan import register_plugin_modules

    register_plugin_modules([PLUGIN], [str(HERE)])


def unregister_fakes() -> None:
    from avskit.registry import get_registry

    reg = get_registry()
    if reg.pm.get_plugin(f"module:{PLUGIN}") is not None:
        reg.remove_plugin(f"module:{PLUGIN}")


# --------------------------------------------------------------------------- in-process plugins
class EchoBelief(BeliefUpdater):
    name = "echo-test"

    @dataclass(frozen=True)
    class Options:
        n: int = 3
        scale: float = 1.0

    def reset(self, scene, first, rng):
        return np.zeros(self.options.n, np.int32)

    def update(self, step, rng):
        return np.zeros(self.options.n, np.int32)


def make_plugin(*classes, hook="register_belief_updaters"):
    mod = types.SimpleNamespace()

    @hookimpl
    def impl(register):
        for c in classes:
            register(c)

    setattr(mod, hook, impl)
    return mod

class TinySource(SceneSource):
    """The grid scene of :func:`make_grid_scene` as scene ``tiny``."""

    name = "tiny-test"

    def list_scenes(self):
        return [{"name": "tiny", "difficulty": "easy"}]

    def has_scene(self, name):
        return name == "tiny"

    def load(self, name):
        return make_grid_scene()


def observation(scene: Scene, pose: int, detected: bool = False) -> Observation:
    """The observation at ``pose``: its FOV row, and one detection at location 0 if ``detected``."""
    dets = (Detection((0, 0, 1, 1), 1.0, 1, (0.0, 0.0), 0),) if detected else ()
    return Observation(pose, dets, scene.L[pose])


# --------------------------------------------------------------------------- episode records
def rec(scene, method, success, path, shortest, error=None, target=1, start=0):
    return {"scene": scene, "method": method, "target": target, "start": start, "success": success,
            "path_length": path, "actions": [0] * path, "shortest_path_length": shortest,
            "error_type": None if success else (error or "other")}


def records():
    # scene e1 (easy), method A: 3 episodes
    r = [rec("e1", "A", True, 10, 5, start=0), rec("e1", "A", True, 4, 4, start=1),
         rec("e1", "A", False, 50, 6, "localisation", start=2),
         # scene h1 (hard), method A: 2 episodes
         rec("h1", "A", True, 20, 10, start=0), rec("h1", "A", False, 200, 8, "docking", start=1),
         # method B everywhere fails or succeeds once
         rec("e1", "B", False, 200, 5, "other", start=0), rec("e1", "B", True, 5, 4, start=1),
         rec("e1", "B", False, 30, 6, "localisation", start=2),
         rec("h1", "B", True, 12, 10, start=0), rec("h1", "B", True, 8, 8, start=1)]
    return r


DIFF = {"e1": "easy", "h1": "hard"}


# --------------------------------------------------------------------------- AVD conventions
MOVES = ("forward", "backward", "left", "right", "rotate_ccw", "rotate_cw")


def official_scene_name(image_name: str) -> str:
    """The folder the official loader reads an image from (written here from its convention)."""
    kind = "Home" if image_name[0] == "0" else "Office"
    return kind + "_" + image_name[1:4] + "_" + image_name[4]


def check_official_conventions(root: Path, scene: str) -> int:
    """Read ``root/scene`` the way the official loader does; returns the number of boxes checked."""
    import cv2

    images = sorted((root / scene / "jpg_rgb").iterdir())
    assert images
    ann = json.loads((root / scene / "annotations.json").read_text())
    assert sorted(ann) == [p.name for p in images]
    n_boxes = 0
    for p in images:
        folder = official_scene_name(p.name)
        assert folder == scene, f"{p.name} is looked up in {folder}, the scene is {scene}"
        img = cv2.imread(str(root / folder / "jpg_rgb" / p.name))
        assert img is not None
        H, W = img.shape[:2]
        for b in ann[p.name]["bounding_boxes"]:
            xmin, ymin, xmax, ymax, iid, diff = b
            assert all(isinstance(v, int) for v in b) and iid > 0 and 1 <= diff <= 5
            assert 0 <= xmin <= xmax < W and 0 <= ymin <= ymax < H, (p.name, b, (W, H))
            crop = img[ymin:ymax, xmin:xmax, :]
            assert crop.shape == (ymax - ymin, xmax - xmin, 3)
            n_boxes += 1
        for key in MOVES:
            nxt = ann[p.name][key]
            assert nxt == "" or (nxt in ann and (root / scene / "jpg_rgb" / nxt).exists()), (p.name, key, nxt)
    avdb = root / scene / "AVDB"
    for fname in ("destination_images.json", "AOS_initial_positions.json"):
        for tid, names in json.loads((avdb / fname).read_text()).items():
            assert names and all(n in ann for n in names), (fname, tid)
    for tid, starts in json.loads((avdb / "shortest_path_lengths.json").read_text()).items():
        assert all(s in ann and len(v) == 2 for s, v in starts.items())
    # the official visualiser indexes image_structs records by position: [3] world_pos, [4] direction
    import scipy.io

    m = scipy.io.loadmat(str(root / scene / "image_structs.mat"))
    structs = m["image_structs"][0]
    assert sorted(str(c[0][0]) for c in structs) == [p.name for p in images]
    for c in structs:
        assert c[3].shape == (3, 1) and c[4].shape == (3, 1) and np.isclose(np.linalg.norm(c[4]), 1.0)
    assert np.isfinite(float(m["scale"][0][0]))
    present = (root / scene / "present_instance_names.txt").read_text()
    assert present and present.endswith("\n")  # the AVD tools strip each line's last character
    return n_boxes


# --------------------------------------------------------------------------- plugin hooks (``--plugin fakes``)
@hookimpl
def register_scene_sources(register):
    register(FakeSource)


@hookimpl
def register_detectors(register):
    register(NoisyGT)


@hookimpl
def register_belief_updaters(register):
    register(UniformBelief)


@hookimpl
def register_termination_rules(register):
    register(FirstDetection)
    register(NeverTerminate)


@hookimpl
def register_docking_strategies(register):
    register(PathDocking)


@hookimpl
def register_planners(register):
    register(RandomWalk)
