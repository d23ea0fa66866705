"""Benchmark evaluation: the AVDB episode list, executors and resumable JSONL output.

An evaluation is a list of independent episodes (method × scene × target × start pose,
the AVDB protocol). Each episode's seed is :func:`avskit.episode.episode_seed` of
(global seed, scene, target, start), so a result does not depend on which worker ran it,
in which order, or on which backend:

* ``workers == 1``: in this process;
* local process pool (``spawn``, ``concurrent.futures``): components built once per
  worker in the initializer, scenes shipped once per worker (pickled once here), results
  consumed as they complete; a dead worker stops the run with an error, never a hang;
* Ray (``ray_address``): the same worker code in a ``ray.util.multiprocessing.Pool``; the
  scenes go to the object store once and each actor fetches them once.

Output directory::

    episodes.jsonl   one line per finished episode (EpisodeRecord.to_json(); no timing)
    run.json         effective configuration (components, options, scenes, seeds,
                     versions, command line) and per-invocation wall time / episodes/s
    summary.md/.csv  tables (avskit.results); figures with ``plots`` (avskit.plots)

Each line is written with a single ``os.write`` on an ``O_APPEND`` descriptor the moment
its episode finishes, so a killed run loses at most the episodes in flight; a torn last
line (killed mid-write, or a full disk) is detected and cut off on resume.
"""
from __future__ import annotations

import json
import os
import pickle
import platform
import signal
import sys
import threading
import time
import traceback
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator

from .episode import MAX_MOVES, episode_seed
from .errors import AvskitError, MissingExtraError
from .methods import MethodSpec, resolve_method

EPISODES_FILE = "episodes.jsonl"
RUN_FILE = "run.json"
#: files ``--overwrite`` removes (never anything else in the directory)
OUTPUT_FILES = (EPISODES_FILE, RUN_FILE, "summary.md", "summary.csv",
                "fig_success_by_path_length.png", "fig_errors.png")

DIFFICULTIES = ("easy", "medium", "hard")
#: the benchmark scenes per difficulty: synthetic (default) and the paper's AVD scans
#: (with ``--dataset-root``; paper §5, Table 3).
BENCHMARK_SCENES: dict[str, dict[str, tuple[str, ...]]] = {
    "synthetic": {
        "easy": ("syn_easy_1", "syn_easy_2"),
        "medium": ("syn_medium_1", "syn_medium_2", "syn_medium_3"),
        "hard": ("syn_hard_1", "syn_hard_2", "syn_hard_3"),
    },
    "avd": {
        "easy": ("Home_005_2", "Home_015_1"),
        "medium": ("Home_001_2", "Home_014_2", "Home_016_1"),
        "hard": ("Home_003_2", "Home_004_2", "Home_013_1"),
    },
}


class EvalInterrupted(AvskitError):
    """Ctrl-C / SIGTERM during an evaluation; finished episodes are on disk."""

    def __init__(self, done: int, path: Path) -> None:
        super().__init__(f"interrupted: {done} episodes of this run saved in {path}; "
                         "rerun with --resume to finish")
        self.done, self.path = done, path


class EpisodeFailed(RuntimeError):
    """An episode raised inside a component (a bug, not a user error: exit code 3).

    The message names the episode (method, scene, target, start, seed) so that it can be
    replayed alone with ``avskit viz``; ``worker_traceback`` is the worker's traceback.
    """

    def __init__(self, message: str, worker_traceback: str = "") -> None:
        super().__init__(message)
        self.worker_traceback = worker_traceback


# --------------------------------------------------------------------------- configuration
class WorkerCrashed(RuntimeError):
    """A worker process died; the episodes finished before are on disk (exit code 3)."""


@dataclass(frozen=True)
class MethodPlan:
    """A picklable recipe for one method's components (built in every worker)."""

    label: str
    spec: MethodSpec
    detector: str
    options: dict[str, dict[str, Any]]

    def build(self):
        from .api import build_components

        return build_components(self.spec, detector=self.detector, options=self.options)[1]


@dataclass
class EvalConfig:
    """What to evaluate (everything that determines the episode records)."""

    scenes: list[str]
    methods: list[str]
    detector: str = "gt"
    detector_options: dict[str, str] = field(default_factory=dict)
    #: slot → {option: value} for planner/belief/termination/docking, applied to the
    #: methods whose component in that slot has the option
    component_options: dict[str, dict[str, str]] = field(default_factory=dict)
    sims: int | None = None
    seed: int = 0
    max_moves: int = MAX_MOVES
    max_episodes: int | None = None
    dataset_root: str | None = None
    #: extra plugin modules (importable names) registered here and in every worker
    plugins: tuple[str, ...] = ()


@dataclass(frozen=True)
class Task:
    """One episode to run. ``key`` identifies it in ``episodes.jsonl``."""

    method: str
    scene: str
    target: int
    start: int
    seed: int

    @property
    def key(self) -> tuple[str, str, int, int]:
        return (self.method, self.scene, self.target, self.start)


def record_key(d: dict) -> tuple[str, str, int, int]:
    return (str(d["method"]), str(d["scene"]), int(d["target"]), int(d["start"]))


def resolve_scene_names(text: str | Iterable[str], dataset_root: str | None = None) -> list[str]:
    """``a,b`` → names; ``easy|medium|hard`` → that difficulty's benchmark scenes;
    ``benchmark`` → all 8 (AVD scans with a dataset root, synthetic otherwise)."""
    items = [s.strip() for s in (text.split(",") if isinstance(text, str) else text)]
    table = BENCHMARK_SCENES["avd"] if dataset_root else _synthetic_benchmark()
    out: list[str] = []
    for item in items:
        if not item:
            continue
        if item == "benchmark":
            names = [n for d in DIFFICULTIES for n in table[d]]
        elif item in table:
            names = list(table[item])
        else:
            names = [item]
        out += [n for n in names if n not in out]
    if not out:
        raise AvskitError("no scenes given (--scenes a,b | easy | medium | hard | benchmark)")
    return out


def _synthetic_benchmark() -> dict[str, tuple[str, ...]]:
    """The synthetic source's own benchmark list (``benchmark: True``), else the constants."""
    try:
        from .registry import get_registry

        listed = get_registry().create("scene_source", "synthetic").list_scenes()
        table: dict[str, list[str]] = {}
        for s in listed:
            if s.get("benchmark") and s.get("difficulty") in DIFFICULTIES:
                table.setdefault(s["difficulty"], []).append(s["name"])
        if all(table.get(d) for d in DIFFICULTIES):
            return {d: tuple(table[d]) for d in DIFFICULTIES}
    except Exception:  # no synthetic source: the documented names
        pass
    return BENCHMARK_SCENES["synthetic"]


def _register_plugins(modules: Iterable[str], paths: Iterable[str] = ()) -> None:
    """Import extra plugin modules and register them (idempotent)."""
    import importlib

    from .registry import get_registry

    for p in paths:
        if p not in sys.path:
            sys.path.insert(0, p)
    reg = get_registry()
    for name in modules:
        pname = f"module:{name}"
        if reg.pm.get_plugin(pname) is not None:
            continue
        try:
            module = importlib.import_module(name)
        except ImportError as exc:
            raise AvskitError(f"cannot import plugin module {name!r}: {exc}") from None
        if reg.pm.is_registered(module):  # already registered under another name
            continue
        reg.add_plugin(module, pname)
        bad = [f for f in reg.failures if f.plugin == pname]
        if bad:
            raise AvskitError(f"plugin module {name!r} failed to register: {bad[0].error}")


def _plugin_paths(modules: Iterable[str]) -> list[str]:
    """sys.path entries that make ``modules`` importable in a fresh process."""
    out = []
    for name in modules:
        mod = sys.modules.get(name)
        f = getattr(mod, "__file__", None)
        if not f:
            continue
        p = Path(f).resolve()
        depth = name.count(".") + (1 if p.name == "__init__.py" else 0)
        out.append(str(p.parents[depth]))
    return out


def _accepts(kind: str, component: str, option: str) -> bool:
    import dataclasses

    from .registry import get_registry

    cls = get_registry().get(kind, component).cls
    opts = getattr(cls, "Options", None)
    return opts is not None and dataclasses.is_dataclass(opts) and option in {f.name for f in dataclasses.fields(opts)}


def plan_methods(config: EvalConfig) -> list[MethodPlan]:
    """Resolve method names and distribute options; raises on unknown names/options."""
    plans: list[MethodPlan] = []
    labels: set[str] = set()
    slot_opts = {k: dict(v) for k, v in config.component_options.items()}
    if config.sims is not None:
        slot_opts.setdefault("planner", {})["n_sims"] = str(config.sims)
    used: dict[tuple[str, str], bool] = {(s, o): False for s, opts in slot_opts.items() for o in opts}
    for name in config.methods:
        spec = resolve_method(name)
        if spec.label in labels:
            continue
        labels.add(spec.label)
        options: dict[str, dict[str, Any]] = {}
        for slot in ("planner", "belief", "termination", "docking"):
            comp = getattr(spec, slot)
            for opt, value in slot_opts.get(slot, {}).items():
                if _accepts(slot, comp, opt):
                    options.setdefault(slot, {})[opt] = value
                    used[(slot, opt)] = True
        if config.detector_options:
            options["detector"] = dict(config.detector_options)
        plans.append(MethodPlan(spec.label, spec, config.detector, options))
    if not plans:
        raise AvskitError("no methods given (--methods pomp,pomp-be,pomp-pd,pomp-be-pd,random)")
    unused = [f"{s}.{o}" for (s, o), ok in used.items() if not ok]
    if unused:
        raise AvskitError(f"option {unused[0]} is not accepted by the {unused[0].split('.')[0]} "
                          f"of any method in {', '.join(p.label for p in plans)}")
    return plans


def episode_list(scenes: dict, methods: Iterable[str], seed: int,
                 max_episodes: int | None = None) -> list[Task]:
    """The AVDB protocol: every target × each of its start poses, for every method.

    ``max_episodes`` keeps N (target, start) pairs per scene, drawn without replacement
    by a generator seeded with (seed, scene name), the same pairs for every method.
    """
    import numpy as np

    pairs_by_scene: dict[str, list[tuple[int, int]]] = {}
    for scene in scenes.values():
        name = scene.name
        pairs = []
        for tid in sorted(scene.targets):
            seen = set()
            for s in scene.targets[tid].starts:
                s = int(s)
                if s not in seen:
                    seen.add(s)
                    pairs.append((int(tid), s))
        if max_episodes is not None and len(pairs) > max_episodes:
            rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(name.encode())])
            idx = sorted(rng.choice(len(pairs), size=max_episodes, replace=False).tolist())
            pairs = [pairs[i] for i in idx]
        pairs_by_scene[name] = pairs
    tasks = []
    for name, pairs in pairs_by_scene.items():
        for tid, s in pairs:
            es = episode_seed(seed, name, tid, s)
            for m in methods:
                tasks.append(Task(m, name, tid, s, es))
    return tasks


# --------------------------------------------------------------------------- JSONL
def read_jsonl(path: Path, repair: bool = False) -> tuple[list[dict], int]:
    """Parse ``episodes.jsonl``; return (records, dropped lines).

    A torn last line (no newline or unparseable) is dropped; with ``repair`` the file is
    cut back to the last complete line (or rewritten without any bad line).
    """
    path = Path(path)
    if not path.exists():
        return [], 0
    data = path.read_bytes()
    records: list[dict] = []
    good_end = 0
    bad = 0
    bad_inside = False
    pos = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        chunk = data[pos:end]
        ok = False
        if nl >= 0 and chunk.strip():
            try:
                d = json.loads(chunk)
                record_key(d)
                records.append(d)
                ok = True
            except (ValueError, KeyError, TypeError):
                pass
        elif nl >= 0:  # blank line: harmless
            ok = True
        if ok:
            if bad:
                bad_inside = True
            good_end = end
        else:
            bad += 1
        pos = end
    if repair and bad:
        if bad_inside:
            tmp = path.with_suffix(".jsonl.tmp")
            tmp.write_bytes(b"".join((json.dumps(r, separators=(",", ":")) + "\n").encode() for r in records))
            os.replace(tmp, path)
        else:
            with open(path, "r+b") as f:
                f.truncate(good_end)
    return records, bad


class JsonlWriter:
    """Appends one complete line per ``write`` with a single ``os.write`` (O_APPEND)."""

    def __init__(self, path: Path, fsync_every: float = 2.0) -> None:
        self.path = Path(path)
        self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        self.fsync_every = fsync_every
        self._last_sync = time.monotonic()

    def write(self, line: str) -> None:
        data = (line + "\n").encode()
        n = os.write(self.fd, data)
        while n < len(data):  # short write (rare): finish the line
            n += os.write(self.fd, data[n:])
        now = time.monotonic()
        if now - self._last_sync >= self.fsync_every:
            os.fsync(self.fd)
            self._last_sync = now

    def close(self) -> None:
        if self.fd >= 0:
            try:
                os.fsync(self.fd)
            finally:
                os.close(self.fd)
                self.fd = -1


def _json_default(o):
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


_FAST_FIELDS: tuple[str, ...] | None = None
_FAST_OK: bool | None = None


def _record_dict(record) -> dict:
    """``record.to_json()`` without ``dataclasses.asdict``'s deep copy (≈10× faster).

    Used only after checking, once per process, that it gives exactly ``to_json()``'s
    dict for a real record; otherwise ``to_json()`` is used.
    """
    global _FAST_FIELDS, _FAST_OK
    if _FAST_OK is False:
        return record.to_json()
    if _FAST_FIELDS is None:
        import dataclasses

        _FAST_FIELDS = tuple(f.name for f in dataclasses.fields(record))
    d = {k: getattr(record, k) for k in _FAST_FIELDS}
    d["path_length"] = record.path_length
    if _FAST_OK is None:
        ref = record.to_json()
        _FAST_OK = list(ref.items()) == list(d.items())
        return ref
    return d


def record_line(record) -> str:
    """The JSONL line of one EpisodeRecord: ``to_json()`` as compact JSON (deterministic:
    no timing, fixed key order)."""
    return json.dumps(_record_dict(record), separators=(",", ":"), default=_json_default)


# --------------------------------------------------------------------------- workers
class _Worker:
    """Per-process state: scenes (unpickled on first use) and components per method."""

    def __init__(self, payload: dict, scene_blobs: dict[str, bytes | None]) -> None:
        _register_plugins(payload["plugins"], payload["plugin_paths"])
        self.plans: dict[str, MethodPlan] = {p.label: p for p in payload["plans"]}
        self.max_moves = payload["max_moves"]
        self.dataset_root = payload["dataset_root"]
        self.scene_blobs = scene_blobs
        self.scenes: dict[str, Any] = {}
        self.components = {label: plan.build() for label, plan in self.plans.items()}

    def scene(self, name: str):
        s = self.scenes.get(name)
        if s is None:
            blob = self.scene_blobs.get(name)
            if blob is not None:
                s = pickle.loads(blob)
            else:
                from .api import load_scene

                s = load_scene(name, self.dataset_root)
            self.scenes[name] = s
        return s

    def run(self, task: Task) -> tuple:
        from .episode import run_episode

        try:
            scene = self.scene(task.scene)
            rec = run_episode(scene, scene.targets[task.target], task.start, self.components[task.method],
                              seed=task.seed, method=task.method, max_moves=self.max_moves)
            return ("ok", task.key, record_line(rec), bool(rec.success))
        except KeyboardInterrupt:
            raise
        except Exception as exc:  # reported with the episode's identity
            return ("error", task.key, f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}", task.seed)


_WORKER: _Worker | None = None


def _watch_parent(ppid: int) -> None:
    while True:
        time.sleep(1.0)
        if os.getppid() != ppid:  # parent died (e.g. SIGKILL): do not linger
            os._exit(1)


#: thread-pool variables a worker sets (unless the user did) before torch or numpy start theirs
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def _init_pool_worker(payload: dict, scene_blobs: dict, threads: int = 1) -> None:
    """Build the worker's components; ``threads`` = cores / workers for torch and BLAS.

    Without the limit every worker's torch (``tdid``) starts one OpenMP thread per core,
    and N workers × N spinning threads on N cores ran a tdid evaluation ~10× slower.
    """
    global _WORKER
    for var in THREAD_ENV:
        os.environ.setdefault(var, str(threads))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    _WORKER = _Worker(payload, scene_blobs)


def _init_ray_worker(payload: dict, scenes_ref) -> None:
    global _WORKER
    import ray

    blobs = ray.get(scenes_ref) if isinstance(scenes_ref, ray.ObjectRef) else scenes_ref
    _WORKER = _Worker(payload, blobs)


def _run_task(task: Task) -> tuple:
    assert _WORKER is not None, "worker not initialised"
    return _WORKER.run(task)


def _scene_blobs(scenes: dict) -> dict[str, bytes | None]:
    """Each scene pickled once (None: not picklable, the worker loads it by name)."""
    out: dict[str, bytes | None] = {}
    for name, s in scenes.items():
        try:
            out[name] = pickle.dumps(s, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:
            out[name] = None
    return out


def _results_inprocess(tasks, payload, scenes) -> Iterator[tuple]:
    w = _Worker(payload, {})
    w.scenes.update(scenes)
    for t in tasks:
        yield w.run(t)


class _PoolRun:
    """Local ``spawn`` process pool (``concurrent.futures``): unlike ``multiprocessing.Pool``
    it fails loudly instead of hanging when a worker dies (OOM kill, segfault) or its
    initializer raises."""

    def __init__(self, tasks, payload, scenes, workers: int) -> None:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        threads = max(1, (os.cpu_count() or 1) // workers)
        self.ex = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_pool_worker,
                                      initargs=(payload, _scene_blobs(scenes), threads))
        self.futures = [self.ex.submit(_run_task, t) for t in tasks]

    def __iter__(self):
        from concurrent.futures import as_completed
        from concurrent.futures.process import BrokenProcessPool

        try:
            for f in as_completed(self.futures):
                yield f.result()
        except BrokenProcessPool:
            raise WorkerCrashed("a worker process died (killed by the OS, out of memory, a crash in "
                                "compiled code, or a failing plugin import); the finished episodes are "
                                "saved, rerun with --resume") from None

    def close(self, ok: bool) -> None:
        if ok:
            self.ex.shutdown(wait=True)
            return
        procs = list((getattr(self.ex, "_processes", None) or {}).values())
        self.ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:  # do not wait for the episodes in flight
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(5)


class _RayRun:
    def __init__(self, tasks, payload, scenes, workers: int | None, address: str) -> None:
        try:
            import ray
            from ray.util.multiprocessing import Pool
        except ImportError:
            raise MissingExtraError('the Ray executor needs the ray extra: pip install "avskit[ray]"') from None
        self.ray = ray
        self.started = False
        if not ray.is_initialized():
            env = {"env_vars": {"PYTHONPATH": os.pathsep.join(
                [p for p in payload["plugin_paths"]] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])}}
            kw = dict(include_dashboard=False, logging_level="ERROR", log_to_driver=False,
                      runtime_env=env if payload["plugin_paths"] else None)
            try:
                if address == "local":
                    ray.init(num_cpus=workers, **kw)
                else:
                    ray.init(address=address, **kw)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                raise AvskitError(f"cannot connect to Ray at {address!r}: {exc}") from None
            self.started = True
        n = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.pool = Pool(processes=n, initializer=_init_ray_worker,
                         initargs=(payload, ray.put(_scene_blobs(scenes))))
        self.it = self.pool.imap_unordered(_run_task, tasks, chunksize=1)
        self.workers = n

    def __iter__(self):
        return self.it

    def close(self, ok: bool) -> None:
        try:
            self.pool.terminate()
        finally:
            if self.started:
                self.ray.shutdown()


# --------------------------------------------------------------------------- the run
@dataclass
class EvalResult:
    out: Path
    total: int  # episodes in the plan
    skipped: int  # already in episodes.jsonl (resume)
    done: int  # finished in this invocation
    wall_s: float  # the whole call
    records: list[dict]
    setup_s: float = 0.0  # plugins, components, scenes (generated on a cache miss), episode list
    run_s: float = 0.0  # running the episodes (pool start-up included)

    @property
    def episodes_per_s(self) -> float:
        """Episodes per second while running them (setup excluded)."""
        t = self.run_s or self.wall_s
        return self.done / t if t > 0 else float("nan")


def _versions() -> dict:
    import importlib.metadata as md

    try:
        from . import __version__
    except ImportError:  # a broken editable install (namespace package)
        __version__ = md.version("avskit")
    out = {"avskit": __version__, "python": platform.python_version(), "platform": platform.platform()}
    for dist in ("numpy", "numba", "scipy", "ray"):
        try:
            out[dist] = md.version(dist)
        except md.PackageNotFoundError:
            pass
    return out


def _providers(plans: list[MethodPlan]) -> dict:
    from .registry import get_registry

    reg = get_registry()
    out = {}
    for p in plans:
        for kind, name in (("planner", p.spec.planner), ("belief", p.spec.belief),
                           ("termination", p.spec.termination), ("docking", p.spec.docking),
                           ("detector", p.detector)):
            e = reg.get(kind, name)
            out[f"{kind}:{name}"] = {"plugin": e.plugin, "distribution": e.distribution, "version": e.version}
    return out


def _write_json_atomic(path: Path, obj: dict) -> None:
    from .fileio import atomic_write

    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, default=_json_default) + "\n")


def _fingerprint_conflicts(old: dict, new: dict) -> list[str]:
    """Differences that make resuming into ``old`` mix configurations."""
    probs = []
    for k in ("seed", "max_moves", "detector", "dataset_root"):
        if old.get(k) != new.get(k):
            probs.append(f"{k} {old.get(k)!r} → {new.get(k)!r}")
    om, nm = old.get("methods", {}), new.get("methods", {})
    for label in set(om) & set(nm):
        if om[label].get("components") != nm[label].get("components"):
            probs.append(f"components of {label}")
    return probs


def prepare_output(out: Path, resume: bool, overwrite: bool, check_only: bool = False) -> None:
    """Refuse to clobber an existing result unless ``resume`` or ``overwrite``; with
    ``overwrite`` remove our files (only those, never the directory)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise AvskitError(f"--out {out} exists and is not a directory")
    ep = out / EPISODES_FILE
    existing = ep.exists() and ep.stat().st_size > 0  # a run.json alone holds no results
    if existing and not resume and not overwrite:
        raise AvskitError(f"{out} already holds results; use --resume to continue them or "
                          "--overwrite to replace them")
    if check_only:
        return
    if existing and overwrite and not resume:
        for name in OUTPUT_FILES:
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)


def run_eval(config: EvalConfig, out: str | Path, *, workers: int | None = None,
             ray_address: str | None = None, resume: bool = False, overwrite: bool = False,
             progress: bool = True, command: list[str] | None = None,
             on_result: Callable[[str, bool], None] | None = None,
             log: Callable[[str], None] | None = None) -> EvalResult:
    """Run (or resume) an evaluation into ``out``; returns counts, timing and all records.

    ``workers``: processes (default: all cores); 1 runs in this process. ``ray_address``:
    ``auto``, ``local`` or a cluster address selects the Ray executor.
    """
    from .api import load_scene

    t0 = time.perf_counter()
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    out = Path(out)
    say = log or (lambda msg: print(msg, file=sys.stderr))
    prepare_output(out, resume, overwrite, check_only=True)  # refuse early, delete nothing yet

    _register_plugins(config.plugins)
    plans = plan_methods(config)
    described = {p.label: {"parts": {k: getattr(p.spec, k) for k in ("belief", "termination", "docking", "planner")},
                           "components": p.build().describe()} for p in plans}
    # keyed by Scene.name, the name episode records carry (seeds and resume keys use it)
    scenes = {}
    for name in config.scenes:
        sc = load_scene(name, config.dataset_root)
        scenes[sc.name] = sc
    tasks = episode_list(scenes, [p.label for p in plans], config.seed, config.max_episodes)

    fingerprint = {
        "scenes": {n: {"difficulty": s.difficulty or _difficulty_from_name(n), "source": s.source,
                       "poses": s.n, "locations": s.k, "targets": len(s.targets)} for n, s in scenes.items()},
        "methods": described, "detector": config.detector, "detector_options": config.detector_options,
        "component_options": config.component_options, "sims": config.sims, "seed": config.seed,
        "max_moves": config.max_moves, "max_episodes": config.max_episodes,
        "dataset_root": config.dataset_root, "plugins": list(config.plugins),
        "episodes": len(tasks),
    }
    prepare_output(out, resume, overwrite)  # the configuration is valid: now clear/create
    run_path = out / RUN_FILE
    ep_path = out / EPISODES_FILE
    run_info: dict = {}
    if resume and run_path.exists():
        try:
            run_info = json.loads(run_path.read_text())
        except ValueError:
            run_info = {}
    records: list[dict] = []
    if resume:
        if run_info.get("config"):
            probs = _fingerprint_conflicts(run_info["config"], fingerprint)
            if probs:
                raise AvskitError(f"cannot resume {out}: it was run with another configuration "
                                  f"({'; '.join(probs)}); use another --out or --overwrite")
        records, dropped = read_jsonl(ep_path, repair=True)
        if dropped:
            say(f"resume: dropped {dropped} incomplete line(s) from {ep_path}")
        # keep methods/scenes of earlier runs in the recorded configuration
        if run_info.get("config"):
            old = run_info["config"]
            fingerprint["methods"] = {**old.get("methods", {}), **fingerprint["methods"]}
            fingerprint["scenes"] = {**old.get("scenes", {}), **fingerprint["scenes"]}
    done_keys = {record_key(r) for r in records}
    todo = [t for t in tasks if t.key not in done_keys]
    skipped = len(tasks) - len(todo)

    run_info = {
        "avskit_run": 1,
        "config": fingerprint,
        "providers": {**run_info.get("providers", {}), **_providers(plans)},
        "versions": _versions(),
        "runs": run_info.get("runs", []) if resume else [],
    }
    n_cpu = os.cpu_count() or 1
    n_workers = max(1, min(workers or n_cpu, max(1, len(todo))))
    this_run = {"started_utc": started, "command": command if command is not None else sys.argv,
                "backend": "ray" if ray_address else ("inprocess" if n_workers == 1 else "process-pool"),
                "ray_address": ray_address, "workers": n_workers if not ray_address else workers,
                "resume": resume, "skipped": skipped, "todo": len(todo), "status": "running"}
    run_info["runs"].append(this_run)
    _write_json_atomic(run_path, run_info)

    payload = {"plans": plans, "max_moves": config.max_moves, "dataset_root": config.dataset_root,
               "plugins": list(config.plugins), "plugin_paths": _plugin_paths(config.plugins)}
    if skipped:
        say(f"resume: {skipped} of {len(tasks)} episodes already in {ep_path}, {len(todo)} to run")

    done = 0
    status = "finished"
    t_run = time.perf_counter()
    setup_s = t_run - t0  # plugins, components, scenes (generated on a cache miss), episode list
    writer = JsonlWriter(ep_path)
    runner = None
    prev_term = None
    if threading.current_thread() is threading.main_thread():
        def _on_term(signum, frame):
            raise KeyboardInterrupt
        prev_term = signal.signal(signal.SIGTERM, _on_term)
    ok = False
    try:
        if todo:
            if ray_address:
                runner = _RayRun(todo, payload, scenes, workers, ray_address)
                this_run["workers"] = runner.workers
            elif n_workers == 1:
                runner = None
            else:
                runner = _PoolRun(todo, payload, scenes, n_workers)
            results = iter(runner) if runner is not None else _results_inprocess(todo, payload, scenes)
            with _progress(len(todo), [p.label for p in plans], enabled=progress) as advance:
                for res in results:
                    if res[0] == "error":
                        m, s, tgt, st = res[1]
                        raise EpisodeFailed(f"episode failed (method {m}, scene {s}, target {tgt}, start {st}, "
                                            f"seed {res[3]}): {res[2].splitlines()[0]}", res[2])
                    writer.write(res[2])
                    records.append(json.loads(res[2]))
                    done += 1
                    advance(res[1][0], res[3])
                    if on_result is not None:
                        on_result(res[2], res[3])
        ok = True
    except KeyboardInterrupt:
        status = "interrupted"
        raise EvalInterrupted(done, ep_path) from None
    except BaseException:
        status = "failed"
        raise
    finally:
        if runner is not None:
            try:
                runner.close(ok)
            except Exception:
                pass
        writer.close()
        if prev_term is not None:
            signal.signal(signal.SIGTERM, prev_term)
        now = time.perf_counter()
        wall, run_s = now - t0, now - t_run
        this_run.update(status=status, done=done, wall_s=round(wall, 3), setup_s=round(setup_s, 3),
                        run_s=round(run_s, 3),
                        episodes_per_s=round(done / run_s, 4) if run_s > 0 else None,
                        finished_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
        _write_json_atomic(run_path, run_info)
    return EvalResult(out, len(tasks), skipped, done, wall, records, setup_s, run_s)


def _difficulty_from_name(name: str) -> str | None:
    for table in BENCHMARK_SCENES.values():
        for d, names in table.items():
            if name in names:
                return d
    low = name.lower()
    for d in DIFFICULTIES:
        if d in low:
            return d
    return None


class _progress:
    """Rich progress on stderr: done/total, rate, ETA, running SR per method."""

    def __init__(self, total: int, methods: list[str], enabled: bool = True) -> None:
        self.total, self.methods, self.enabled = total, methods, enabled
        self.n = {m: 0 for m in methods}
        self.ok = {m: 0 for m in methods}
        self.progress = None

    def __enter__(self):
        if self.enabled and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                                       TimeElapsedColumn, TimeRemainingColumn)
            from rich.text import Text

            owner = self

            class _Progress(Progress):  # the bar, then one line of running SR per method
                def get_renderables(self):
                    yield self.make_tasks_table(self.tasks)
                    if owner.sr_text:
                        yield Text(owner.sr_text, style="dim")

            self.sr_text = ""
            self.progress = _Progress(TextColumn("[bold]episodes"), BarColumn(), MofNCompleteColumn(),
                                      TextColumn("{task.fields[rate]}"), TimeElapsedColumn(),
                                      TextColumn("ETA"), TimeRemainingColumn(),
                                      console=Console(stderr=True), transient=False)
            self.progress.__enter__()
            self.task = self.progress.add_task("eval", total=self.total, rate="")
        return self.advance

    def advance(self, method: str, success: bool) -> None:
        self.n[method] = self.n.get(method, 0) + 1
        self.ok[method] = self.ok.get(method, 0) + int(success)
        if self.progress is None:
            return
        t = self.progress.tasks[self.task]
        elapsed = t.elapsed or 1e-9
        done = t.completed + 1
        self.sr_text = "running SR  " + "  ".join(f"{m} {self.ok[m] / self.n[m]:.2f}"
                                                  for m in self.n if self.n[m])
        self.progress.update(self.task, advance=1, rate=f"{done / elapsed:.2f} ep/s")

    def __exit__(self, *exc):
        if self.progress is not None:
            self.progress.__exit__(*exc)
        return False
