"""Time the five-method benchmark with the ``tdid`` detector, cold and warm detection cache.

    python benchmarks/tdid_benchmark.py                         # full: 8 scenes, 5 methods
    python benchmarks/tdid_benchmark.py --max-episodes 10       # a sample per scene
    python benchmarks/tdid_benchmark.py --check --max-episodes 4 --scenes syn_easy_1
    python benchmarks/tdid_benchmark.py --cold-only --against results/tdid   # same records as a kept run?

Runs ``avskit eval --detector tdid`` with a fresh detection cache (``$AVSKIT_CACHE`` is
pointed at a temporary folder; the benchmark scenes are linked in from the user cache so
they are not regenerated), then again with the cache warm, and prints wall time and
episodes/s of both. ``--check`` also runs with ``cache=false`` and with one worker, and
verifies that all runs give identical episode records (the cache and the worker count
must not change a result). The goal (issue #9): the full benchmark in ≤ 15 min on 2 cores.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _records(out: Path) -> list[str]:
    lines = []
    for line in (out / "episodes.jsonl").read_text().splitlines():
        d = json.loads(line)
        for volatile in ("config_id",):  # differs with the detector option cache=false by design
            d.pop(volatile, None)
        lines.append(json.dumps(d, sort_keys=True))
    return sorted(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="benchmark")
    ap.add_argument("--methods", default="pomp,pomp-be,pomp-pd,pomp-be-pd,random")
    ap.add_argument("--max-episodes", type=int, default=None)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--check", action="store_true", help="also cache=false and 1 worker; compare records")
    ap.add_argument("--cold-only", action="store_true", help="only the cold-cache run")
    ap.add_argument("--against", default=None, help="an earlier run's output folder: compare its records too")
    args = ap.parse_args(argv)

    from avskit.runtime.paths import cache_root

    user_cache = cache_root()
    tmp = Path(tempfile.mkdtemp(prefix="avskit-tdid-bench-"))
    try:
        cache = tmp / "cache"
        cache.mkdir()
        if (user_cache / "synthetic").exists():  # reuse the generated scenes, not the detections
            os.symlink(user_cache / "synthetic", cache / "synthetic")
        os.environ["AVSKIT_CACHE"] = str(cache)
        from avskit.evaluation import EvalConfig, resolve_scene_names, run_eval

        names = resolve_scene_names(args.scenes)
        methods = [m for m in args.methods.split(",") if m]

        def run(label, workers, detector_options):
            cfg = EvalConfig(scenes=names, methods=methods, detector="tdid", detector_options=detector_options,
                             max_episodes=args.max_episodes)
            out = tmp / label
            t0 = time.perf_counter()
            res = run_eval(cfg, out, workers=workers, overwrite=True, progress=sys.stderr.isatty())
            wall = time.perf_counter() - t0
            print(f"{label:<22} {res.done:6d} episodes  {wall / 60:6.2f} min  {res.done / wall:6.2f} episodes/s",
                  flush=True)
            return out

        print(f"scenes {len(names)}, methods {len(methods)}, workers {args.workers or os.cpu_count()}")
        cold = run("cold cache", args.workers, {})
        runs = {"cold": _records(cold)}
        if not args.cold_only:
            runs["warm"] = _records(run("warm cache", args.workers, {}))
        if args.against:
            runs[f"records of {args.against}"] = _records(Path(args.against))
        if args.check:
            runs["no cache"] = _records(run("no cache", args.workers, {"cache": "false"}))
            runs["1 worker"] = _records(run("warm cache, 1 worker", 1, {}))
        ok = True
        for label, recs in runs.items():
            if recs != runs["cold"]:
                ok = False
                diff = next((a, b) for a, b in zip(runs["cold"], recs) if a != b) if len(recs) == len(runs["cold"]) \
                    else (len(runs["cold"]), len(recs))
                print(f"{label} differs from cold: {str(diff)[:400]}")
        print("records identical across runs:", "yes" if ok else "NO")
        return 0 if ok else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
