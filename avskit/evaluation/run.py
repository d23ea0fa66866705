"""Running (or resuming) an evaluation into a results folder: :func:`run_eval`."""
from __future__ import annotations

import json
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..errors import AvskitError
from .config import EvalConfig, _fingerprint_conflicts, _providers, _versions
from .executors import EpisodeFailed, _PoolRun, _RayRun, _results_inprocess
from .plan import _difficulty_from_name, _plugin_paths, _register_plugins, episode_list, plan_methods
from .progress import _progress
from .store import EPISODES_FILE, RUN_FILE, JsonlWriter, _write_json_atomic, prepare_output, read_jsonl, record_key

class EvalInterrupted(AvskitError):
    """Ctrl-C / SIGTERM during an evaluation; finished episodes are on disk."""

    def __init__(self, done: int, path: Path) -> None:
        super().__init__(f"interrupted: {done} episodes of this run saved in {path}; "
                         "rerun with --resume to finish")
        self.done, self.path = done, path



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


def run_eval(config: EvalConfig, out: str | Path, *, workers: int | None = None,
             ray_address: str | None = None, resume: bool = False, overwrite: bool = False,
             progress: bool = True, command: list[str] | None = None,
             on_result: Callable[[str, bool], None] | None = None,
             log: Callable[[str], None] | None = None) -> EvalResult:
    """Run (or resume) an evaluation into ``out``; returns counts, timing and all records.

    ``workers``: processes (default: all cores); 1 runs in this process. ``ray_address``:
    ``auto``, ``local`` or a cluster address selects the Ray executor.
    """
    from ..api import load_scene

    t0 = time.perf_counter()
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    out = Path(out)
    say = log or (lambda msg: print(msg, file=sys.stderr))
    prepare_output(out, resume, overwrite, check_only=True)  # refuse early, delete nothing yet

    _register_plugins(config.plugins)
    plans = plan_methods(config)
    described = {p.label: {"parts": {k: getattr(p.spec, k) for k in ("belief", "termination", "docking", "planner")},
                           "components": p.build().describe()} for p in plans}
    if config.policies:  # learned policies: one more row each (avskit.evaluation.policies)
        from .policies import plan_policies

        policy_plans = plan_policies(config, {p.label for p in plans})
        described.update({p.label: p.describe() for p in policy_plans})
        plans = plans + policy_plans
    # keyed by Scene.name, the name episode records carry (seeds and resume keys use it)
    scenes = {}
    for name in config.scenes:
        sc = load_scene(name, config.dataset_root)
        scenes[sc.name] = sc
    for p in plans:
        if hasattr(p, "check"):
            p.check(next(iter(scenes.values())))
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
