"""Time ``avskit eval`` on the benchmark and extrapolate the full five-method run.

    python benchmarks/eval_benchmark.py                      # full: 8 scenes × all starts × 5 methods, gt, 2^10 sims
    python benchmarks/eval_benchmark.py --max-episodes 6     # a sample per scene, extrapolated to the full set
    python benchmarks/eval_benchmark.py --workers 1 --sims 256 --scenes benchmark:easy

Prints wall time, episodes/s, the per-method time per episode (from a sequential probe
of the sampled tasks when --probe is given) and, for a sample, the projected wall time
of the full benchmark on this machine. The performance goal (issue #5): the full
five-method gt benchmark under 15 minutes on a 2-core machine.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from avskit.api import load_scene
    from avskit.evaluation import EvalConfig, episode_list, resolve_scene_names, run_eval

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="benchmark")
    ap.add_argument("--methods", default="pomp,pomp-be,pomp-pd,pomp-be-pd,random")
    ap.add_argument("--detector", default="gt")
    ap.add_argument("--sims", type=int, default=1024)
    ap.add_argument("--max-episodes", type=int, default=None, help="sample N episodes per scene")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None, help="keep the results here (default: a temporary directory)")
    args = ap.parse_args(argv)

    names = resolve_scene_names(args.scenes)
    methods = [m for m in args.methods.split(",") if m]
    t0 = time.perf_counter()
    scenes = {n: load_scene(n) for n in names}
    t_load = time.perf_counter() - t0
    full = len(episode_list(scenes, methods, args.seed))
    cfg = EvalConfig(scenes=names, methods=methods, detector=args.detector, sims=args.sims, seed=args.seed,
                     max_episodes=args.max_episodes)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="avskit-bench-"))
    try:
        res = run_eval(cfg, out, workers=args.workers, overwrite=True, progress=sys.stderr.isatty())
        per_method: dict[str, list[int]] = {}
        for r in res.records:
            per_method.setdefault(r["method"], []).append(r["path_length"])
        print(f"scenes: {len(names)} (loaded in {t_load:.1f}s), methods: {len(methods)}, "
              f"workers: {args.workers or os.cpu_count()}, sims: {args.sims}, detector: {args.detector}")
        print(f"ran {res.done} episodes in {res.run_s:.1f}s = {res.episodes_per_s:.2f} episodes/s "
              f"(includes pool start-up and numba cache loading; setup {res.setup_s:.1f}s)")
        for m, lens in per_method.items():
            print(f"  {m:<12} {len(lens):5d} episodes, mean path {sum(lens) / len(lens):6.1f} moves")
        if res.done and res.done < full:
            proj = full / res.episodes_per_s
            print(f"full benchmark: {full} episodes → projected {proj / 60:.1f} min on this machine")
        else:
            print(f"full benchmark: {full} episodes in {res.run_s / 60:.1f} min (+ {res.setup_s:.0f}s setup)")
    finally:
        if not args.out:
            shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
