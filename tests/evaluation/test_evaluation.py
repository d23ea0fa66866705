"""The evaluation machinery: episode list, executors, determinism, resume, kill, CLI.

The module also defines tiny in-process components and scenes (names ``t_*``) so that the
tests do not depend on the real planners' speed; it is a plugin module itself
(``--plugin test_evaluation``), importable by spawned workers.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from avskit.hookspecs import hookimpl
from avskit.interfaces import (BeliefUpdater, Detection, Detector, DockingStrategy, Exit, Planner,
                               SceneSource, TerminationRule, legal_actions)
from avskit.scene import Camera, Cell, GridMap, Scene, Target

# --------------------------------------------------------------------------- fakes
HERE = Path(__file__).resolve().parent
PLUGIN = __name__  # "test_evaluation" (or "tests.test_evaluation")
METHOD = "t_uniform+t_first+t_path+t_random"
METHOD_NEVER = "t_uniform+t_never+t_path+t_random"


#: the command line in a subprocess (the main CLI, or this area's standalone app before it exists)
CLI = [sys.executable, "-c", "try:\n from avskit.cli import app\nexcept ImportError:\n"
       " from avskit.cli.eval import standalone_app as f; app = f()\napp()"]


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


def config(**kw):
    from avskit.evaluation import EvalConfig

    base = dict(scenes=["t_easy_1", "t_easy_2", "t_hard_1"], methods=[METHOD, METHOD_NEVER],
                detector="t_noisy", seed=3, max_moves=60, plugins=(PLUGIN,))
    base.update(kw)
    return EvalConfig(**base)


def sorted_lines(path: Path) -> list[str]:
    return sorted(path.read_text().splitlines())


@pytest.fixture(autouse=True)
def _plugin_registered():
    """Register the fakes for the test and remove them afterwards."""
    from avskit.evaluation import register_plugin_modules
    from avskit.registry import get_registry

    register_plugin_modules([PLUGIN], [str(HERE)])
    yield
    get_registry().remove_plugin(f"module:{PLUGIN}")


# --------------------------------------------------------------------------- tests
def test_scene_names_expand():
    from avskit.errors import AvskitError
    from avskit.evaluation import resolve_scene_names

    assert resolve_scene_names("benchmark:easy") == ["syn_easy_1", "syn_easy_2"]
    assert len(resolve_scene_names("benchmark")) == 8
    assert resolve_scene_names("benchmark:hard,syn_hard_1,x") == ["syn_hard_1", "syn_hard_2", "syn_hard_3", "x"]
    assert resolve_scene_names("benchmark:easy", dataset_root="/d") == ["Home_005_2", "Home_015_1"]
    # a bare name is one scene, as in avskit search: the quick scenes
    assert resolve_scene_names("easy,hard-3") == ["easy", "hard-3"]
    with pytest.raises(AvskitError, match="benchmark:medium"):
        resolve_scene_names("benchmark:mediun")


def test_episode_list_protocol_and_sampling():
    from avskit.run.episode import episode_seed
    from avskit.evaluation import episode_list

    scenes = {n: make_scene(n, **FAKE_SCENES[n]) for n in FAKE_SCENES}
    tasks = episode_list(scenes, ["a", "b"], seed=1)
    pairs = sum(len(t.starts) for s in scenes.values() for t in s.targets.values())
    assert len(tasks) == 2 * pairs
    t = tasks[0]
    assert t.seed == episode_seed(1, t.scene, t.target, t.start)
    sub = episode_list(scenes, ["a", "b"], seed=1, max_episodes=2)
    assert len(sub) == 2 * 2 * len(scenes)
    assert sub == episode_list(scenes, ["a", "b"], seed=1, max_episodes=2)  # deterministic
    by_method = {m: [(x.scene, x.target, x.start) for x in sub if x.method == m] for m in "ab"}
    assert by_method["a"] == by_method["b"]


def test_scene_queues_keep_each_worker_to_its_scenes():
    from avskit.evaluation.executors import SceneQueues
    from avskit.evaluation.plan import Task

    sizes = {"a": 6, "b": 4, "c": 3, "d": 1}  # episodes per scene
    tasks = [Task("m", s, 0, i, i) for s, n in sizes.items() for i in range(n)]
    q = SceneQueues(tasks, 2)
    # the largest scene to the least loaded worker: {a, d} (7 episodes) and {b, c} (7)
    assert [t.scene for t in q.queues[0]] == ["a"] * 6 + ["d"]
    assert [t.scene for t in q.queues[1]] == ["b"] * 4 + ["c"] * 3
    ran: dict[int, list] = {0: [], 1: []}
    for w in [0, 1] * 3 + [1] * 5:  # worker 1 runs out first and then helps worker 0
        ran[w].append(q.next(w))
    assert [t.scene for t in ran[0]] == ["a", "a", "a"]
    assert [t.scene for t in ran[1]] == ["b"] * 4 + ["c"] * 3 + ["d"]  # stolen from the end of 0's queue
    left = []
    while (t := q.next(0)) is not None:
        left.append(t)
    assert [t.scene for t in left] == ["a"] * 3 and q.next(1) is None
    assert sorted(ran[0] + ran[1] + left, key=lambda t: (t.scene, t.start)) == tasks  # each task once


def test_workers_1_and_2_identical(tmp_path):
    from avskit.evaluation import run_eval

    r1 = run_eval(config(), tmp_path / "w1", workers=1, progress=False)
    r2 = run_eval(config(), tmp_path / "w2", workers=2, progress=False)
    assert r1.done == r2.done == r1.total > 10
    a, b = sorted_lines(tmp_path / "w1" / "episodes.jsonl"), sorted_lines(tmp_path / "w2" / "episodes.jsonl")
    assert a == b
    assert (tmp_path / "w1" / "episodes.jsonl").read_bytes() != b"" and len(a) == r1.total
    rec = json.loads(a[0])
    assert not any("time" in k or "wall" in k for k in rec)
    outcomes = {json.loads(l)["error_type"] for l in a}
    assert {None, "other"} <= outcomes  # both successes and failures happen
    info = json.loads((tmp_path / "w2" / "run.json").read_text())
    assert info["config"]["methods"][METHOD]["components"]["detector"]["name"] == "t_noisy"
    assert info["runs"][-1]["status"] == "finished" and info["runs"][-1]["episodes_per_s"] > 0
    assert info["runs"][-1]["backend"] == "process-pool"


def test_refuses_overwrite_and_resume_skips(tmp_path):
    from avskit.errors import AvskitError
    from avskit.evaluation import run_eval

    out = tmp_path / "o"
    r = run_eval(config(max_episodes=2), out, workers=1, progress=False)
    with pytest.raises(AvskitError, match="--resume"):
        run_eval(config(max_episodes=2), out, workers=1, progress=False)
    again = run_eval(config(max_episodes=2), out, workers=1, progress=False, resume=True)
    assert again.done == 0 and again.skipped == r.total
    # a different seed must not be mixed into the same file
    with pytest.raises(AvskitError, match="seed"):
        run_eval(config(max_episodes=2, seed=99), out, workers=1, progress=False, resume=True)
    fresh = run_eval(config(max_episodes=2, seed=99), out, workers=1, progress=False, overwrite=True)
    assert fresh.done == fresh.total


def test_torn_last_line_dropped_on_resume(tmp_path):
    from avskit.evaluation import read_jsonl, run_eval

    ref = tmp_path / "ref"
    run_eval(config(), ref, workers=1, progress=False)
    full = sorted_lines(ref / "episodes.jsonl")
    out = tmp_path / "cut"
    out.mkdir()
    lines = (ref / "episodes.jsonl").read_text().splitlines(keepends=True)
    (out / "episodes.jsonl").write_text("".join(lines[:5]) + lines[5][: len(lines[5]) // 2])
    recs, bad = read_jsonl(out / "episodes.jsonl")
    assert len(recs) == 5 and bad == 1
    r = run_eval(config(), out, workers=1, progress=False, resume=True)
    assert r.skipped == 5 and r.done == len(full) - 5
    assert sorted_lines(out / "episodes.jsonl") == full


def test_kill_and_resume(tmp_path):
    """SIGKILL an eval mid-run, resume it, get exactly the uninterrupted episode set."""
    from avskit.evaluation import run_eval

    ref = tmp_path / "ref"
    run_eval(config(detector_options={"delay": "0.002"}), ref, workers=1, progress=False)
    full = sorted_lines(ref / "episodes.jsonl")
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    cmd = CLI + ["eval", "--out", str(out),
           "--scenes", "t_easy_1,t_easy_2,t_hard_1", "--methods", f"{METHOD},{METHOD_NEVER}",
           "--detector", "t_noisy", "--detector-opt", "delay=0.002", "--seed", "3", "--max-moves", "60",
           "--plugin", PLUGIN.split(".")[-1], "--workers", "2"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    ep = out / "episodes.jsonl"
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            if ep.exists() and ep.read_text().count("\n") >= 4:
                break
            if proc.poll() is not None:
                pytest.fail("eval finished before it could be killed: " + proc.stderr.read().decode())
            time.sleep(0.02)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)  # the spawned workers, if still there
        except ProcessLookupError:
            pass
    partial = ep.read_text().count("\n")
    assert 4 <= partial < len(full)
    with open(ep, "a") as f:  # simulate a torn write at the moment of the kill
        f.write('{"scene": "t_easy_1", "tar')
    r = run_eval(config(detector_options={"delay": "0.002"}, plugins=(PLUGIN.split(".")[-1],)), out,
                 workers=2, progress=False, resume=True)
    assert r.skipped == partial
    assert sorted_lines(ep) == full


def default_sigint() -> None:
    """In a child about to run the CLI: Ctrl-C as a terminal user has it. A test suite
    started as a background job (``cmd &`` in a script) runs with SIGINT ignored, and an
    ignored signal stays ignored in every child, so the CLI would never see one."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize("workers", ["1", "2"])
def test_sigint_exits_130_cleanly(tmp_path, workers):
    out = tmp_path / "int"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    cmd = CLI + ["eval", "--out", str(out), "--scenes", "t_hard_1",
           "--methods", METHOD_NEVER, "--detector", "t_noisy", "--detector-opt", "delay=0.005",
           "--plugin", PLUGIN.split(".")[-1], "--workers", workers]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=default_sigint)
    ep = out / "episodes.jsonl"
    deadline = time.time() + 60
    while time.time() < deadline and not (ep.exists() and ep.stat().st_size > 0):
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    err = err.decode().strip()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "--resume" in err and "Traceback" not in err
    assert len(err.splitlines()) == 1
    json.loads(ep.read_text().splitlines()[-1])  # every line on disk is complete


def _cli():
    try:
        from avskit.cli import app
        return app
    except ImportError:  # pragma: no cover - before the main CLI exists
        from avskit.cli.eval import standalone_app
        return standalone_app()


def test_cli_eval_and_report(tmp_path):
    from typer.testing import CliRunner

    runner = CliRunner()
    out = tmp_path / "cli"
    args = ["eval", "--out", str(out), "--scenes", "t_easy_1,t_hard_1", "--methods", f"{METHOD},{METHOD_NEVER}",
            "--detector", "t_noisy", "--plugin", PLUGIN, "--workers", "1", "--max-episodes", "3", "--plots"]
    res = runner.invoke(_cli(), args)
    assert res.exit_code == 0, res.output
    for f in ("episodes.jsonl", "run.json", "summary.md", "summary.csv", "fig_success_by_path_length.png",
              "fig_errors.png"):
        assert (out / f).exists(), f
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 2 * 2 * 3
    assert "episodes/s" in res.output
    # again without --resume: refused, one line, exit 2
    res = runner.invoke(_cli(), args)
    assert res.exit_code == 2
    assert "--resume" in res.output and "Traceback" not in res.output
    (out / "summary.md").unlink()
    res = runner.invoke(_cli(), ["report", str(out)])
    assert res.exit_code == 0, res.output
    assert "Average" in (out / "summary.md").read_text()
    # user errors: unknown method, bad option
    res = runner.invoke(_cli(), ["eval", "--out", str(tmp_path / "x"), "--scenes", "t_easy_1",
                                 "--methods", "pomp-bee", "--plugin", PLUGIN])
    assert res.exit_code == 2 and "unknown method" in res.output
    res = runner.invoke(_cli(), ["eval", "--out", str(tmp_path / "y"), "--scenes", "t_easy_1",
                                 "--methods", METHOD, "-o", "planner.nope=1", "--plugin", PLUGIN])
    assert res.exit_code == 2 and "planner.nope" in res.output


def test_missing_ray_message(monkeypatch, tmp_path):
    import builtins

    from avskit.errors import MissingExtraError
    from avskit.evaluation import run_eval

    real = builtins.__import__

    def fake_import(name, *a, **kw):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(MissingExtraError, match=r'pip install "avskit\[ray\]"'):
        run_eval(config(max_episodes=1), tmp_path / "r", ray_address="local", progress=False)


def test_module_import_is_light():
    code = ("import sys, avskit.cli.eval, avskit.evaluation, avskit.results.tables, avskit.results.plots; "
            "bad = [m for m in ('numba', 'torch', 'matplotlib', 'ray') if m in sys.modules]; print(bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_component_bug_names_the_episode(tmp_path):
    from typer.testing import CliRunner

    from avskit.evaluation import EpisodeFailed, run_eval

    with pytest.raises(EpisodeFailed, match=r"scene t_easy_1, target 2, start \d+, seed \d+\): ComponentError: "
                                            r"detector 't_noisy' .* raised ValueError in reset\(\): boom"):
        run_eval(config(scenes=["t_easy_1"], detector_options={"crash_target": "2"}), tmp_path / "a",
                 workers=1, progress=False)
    lines = (tmp_path / "a" / "episodes.jsonl").read_text().splitlines()
    assert lines and all(json.loads(l)["target"] == 1 for l in lines)  # target 1 came first, saved
    res = CliRunner().invoke(_cli(), ["eval", "--out", str(tmp_path / "b"), "--scenes", "t_easy_1",
                                      "--methods", METHOD, "--detector", "t_noisy", "--detector-opt",
                                      "crash_target=1", "--plugin", PLUGIN, "--workers", "2"])
    assert res.exit_code == 4  # ExitCode.COMPONENT: one line, no traceback
    assert "ValueError in reset(): boom" in res.output and "target 1" in res.output
    assert "Traceback" not in res.output


def test_dead_worker_stops_the_run_without_hanging(tmp_path):
    from avskit.evaluation import WorkerCrashed, read_jsonl, run_eval

    t0 = time.time()
    with pytest.raises(WorkerCrashed, match="--resume"):
        run_eval(config(scenes=["t_hard_1"], detector_options={"die_target": "3"}), tmp_path / "d",
                 workers=2, progress=False)
    assert time.time() - t0 < 60
    recs, bad = read_jsonl(tmp_path / "d" / "episodes.jsonl")
    assert bad == 0 and all(r["target"] != 3 for r in recs)
    run = json.loads((tmp_path / "d" / "run.json").read_text())["runs"][-1]
    assert run["status"] == "failed"


@pytest.mark.parametrize("numba_first", [False, True])
def test_workers_cap_numba_threads(numba_first):
    # a worker's numba team (the synthetic frame renderer) must not spin on the other
    # workers' cores: limit_threads caps it whether numba is imported already or not
    code = ("import os\n"
            + ("import numba\n" if numba_first else "")
            + "from avskit.runtime.threads import limit_threads\n"
            "limit_threads(1)\n"
            "import numba\n"
            "print(numba.get_num_threads())\n")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "1"


def test_workers_keep_freed_memory(monkeypatch):
    """Eval workers tune glibc's malloc (avskit/threads.py); opt-out and non-glibc are no-ops."""
    import sys

    from avskit.runtime.threads import keep_freed_memory

    monkeypatch.setenv("AVSKIT_MALLOC", "default")
    assert keep_freed_memory() is False
    monkeypatch.delenv("AVSKIT_MALLOC")
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL("libc.so.6").mallopt
        except (OSError, AttributeError):
            pytest.skip("not glibc")
        assert keep_freed_memory() is True
    monkeypatch.setattr(sys, "platform", "darwin")
    assert keep_freed_memory() is False
