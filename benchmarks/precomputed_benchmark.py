"""Time ``precomputed`` against ``tdid`` with a warm detection cache (issue 24).

    nice -n 10 python benchmarks/precomputed_benchmark.py --scenes syn_easy_1
    python benchmarks/precomputed_benchmark.py --scenes syn_easy_1 --max-episodes 10   # a sample

Three commands, in this order, in one session on one machine:

(a) ``avskit detectors export --detector tdid --scenes S --out TMP/export --workers W`` with
    a fresh detection cache (``$AVSKIT_CACHE`` points at a temporary folder; the generated
    scenes are linked in from the user cache), so it is the cost of running TDID once over
    every frame and target; it leaves the cache warm;
(b) ``avskit eval --detector tdid`` (five methods) with that warm cache;
(c) ``avskit eval --detector precomputed --detector-opt file=TMP/export``, same episodes.

Then checks that (b) and (c) wrote identical episode records and prints the wall times
(the whole command) and the episode-running times (``run_s`` of run.json: pool start-up
and episodes, scene loading excluded). The issue's bar: (c) ≤ 1.1 × (b). ``--repeat N``
runs (b) and (c) N times, alternating (b c c b b c ...), and compares the fastest of each:
on a machine shared with other work, one run of each mostly measures the neighbours.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CLI = [sys.executable, "-c", "from avskit.cli import main; main()"]


def records(out: Path) -> list[str]:
    lines = []
    for line in (out / "episodes.jsonl").read_text().splitlines():
        d = json.loads(line)
        d.pop("config_id", None)  # the configuration's id: differs with the detector by design
        lines.append(json.dumps(d, sort_keys=True))
    return sorted(lines)


def timed(args: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    res = subprocess.run(CLI + args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        sys.exit(f"failed ({res.returncode}): avskit {' '.join(args)}\n{res.stderr[-2000:]}")
    return wall


def run_s(out: Path) -> float:
    return float(json.loads((out / "run.json").read_text())["runs"][-1]["run_s"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="syn_easy_1")
    ap.add_argument("--methods", default="pomp,pomp-be,pomp-pd,pomp-be-pd,random")
    ap.add_argument("--max-episodes", type=int, default=None)
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--repeat", type=int, default=1, help="runs of (b) and of (c), alternating; the fastest counts")
    ap.add_argument("--keep", default=None, help="copy the export here (a folder) before cleaning up")
    args = ap.parse_args(argv)

    from avskit.runtime.paths import cache_root

    user_cache = cache_root()
    tmp = Path(tempfile.mkdtemp(prefix="avskit-precomputed-bench-"))
    try:
        cache = tmp / "cache"
        cache.mkdir()
        if (user_cache / "synthetic").exists():  # reuse the generated scenes, not the detections
            os.symlink(user_cache / "synthetic", cache / "synthetic")
        env = dict(os.environ, AVSKIT_CACHE=str(cache))
        common = ["--scenes", args.scenes, "--methods", args.methods, "-j", str(args.workers), "--no-progress"]
        if args.max_episodes:
            common += ["--max-episodes", str(args.max_episodes)]
        export = tmp / "export"
        t_export = timed(["detectors", "export", "--detector", "tdid", "--scenes", args.scenes, "--out", str(export),
                          "--workers", str(args.workers), "--no-progress"], env)
        runs = {"tdid": ["--detector", "tdid"], "precomputed": ["--detector", "precomputed", "--detector-opt",
                                                                f"file={export}"]}
        times: dict[str, list[tuple[float, float]]] = {k: [] for k in runs}
        want = None
        same = True
        for i in range(args.repeat):
            for name in (("tdid", "precomputed") if i % 2 == 0 else ("precomputed", "tdid")):
                out = tmp / f"{name}-{i}"
                wall = timed(["eval", *common, *runs[name], "--out", str(out)], env)
                times[name].append((wall, run_s(out)))
                got = records(out)
                want = got if want is None else want
                same = same and got == want
                shutil.rmtree(out)
        a = want
        t_tdid, r_tdid = (min(x) for x in zip(*times["tdid"]))  # the fastest wall and running time
        t_pc, r_pc = (min(x) for x in zip(*times["precomputed"]))
        size = sum(p.stat().st_size for p in export.glob("*.json"))
        print(f"machine: {platform.node()} ({os.cpu_count()} cores), workers {args.workers}, scenes {args.scenes}, "
              f"methods {args.methods}, episodes {len(a)}")
        print(f"(a) export tdid, cold detection cache: {t_export:7.1f} s wall   ({size / 1e6:.1f} MB of JSON)")
        print(f"(b) eval tdid, warm detection cache:   {t_tdid:7.1f} s wall   {r_tdid:7.1f} s running episodes")
        print(f"(c) eval precomputed (the export):     {t_pc:7.1f} s wall   {r_pc:7.1f} s running episodes")
        if args.repeat > 1:
            for k, v in times.items():
                print(f"    {k} runs (wall s / running s): " + ", ".join(f"{w:.1f}/{r:.1f}" for w, r in v))
        print(f"(c)/(b): {t_pc / t_tdid:.3f} wall, {r_pc / r_tdid:.3f} running episodes (bar: ≤ 1.1)")
        print(f"records identical (every run): {same}")
        if args.keep:
            shutil.copytree(export, args.keep, dirs_exist_ok=True)
        return 0 if same else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
