"""What verification and POMP-DA-PD add to the full ``tdid`` benchmark's time, in one run.

    python benchmarks/verified_cost.py                          # 8 benchmark scenes, every episode
    python benchmarks/verified_cost.py --scenes syn_easy_1 --max-episodes 4
    python benchmarks/verified_cost.py --warm-from /path/to/cache   # another cache's proposals
    python benchmarks/verified_cost.py --out results/verified-cost   # keep both runs' results
    python benchmarks/verified_cost.py --verified-opt verify_scale=0  # crops at the camera's resolution

Two evaluations, one after the other, from the same starting cache:

1. **network alone**: the paper's five methods with ``tdid -o verify=none`` (tdid before
   verification became its default);
2. **verified**: the same five methods and POMP-DA-PD with the default ``tdid``
   (``verify=hist``).

Each starts from a fresh ``$AVSKIT_CACHE`` holding only the network's proposals for the
scenes, copied from ``--warm-from`` (default: the user cache), so that neither run pays
for the network on the frames an earlier run saw, and the verification cache is empty:
run 2 pays for every crop and match it needs. Frames no earlier run saw cost the network
in both runs. Prints both wall times and their ratio (the goal: at most 1.5 for the six
verified methods against the five of the network alone).
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

FIVE = "pomp,pomp-be,pomp-pd,pomp-be-pd,random"


def copy_proposals(src: Path, dst: Path, key: str, scenes: list[str]) -> int:
    """Copy the detection cache files of ``key`` for ``scenes`` (with their SQLite journal
    files); the number of scenes found."""
    found = 0
    dst.mkdir(parents=True, exist_ok=True)
    for name in scenes:
        files = sorted((src / "detections" / "tdid").glob(f"{name}-*-{key}.sqlite*"))
        found += any(f.suffix == ".sqlite" for f in files)
        for f in files:
            shutil.copy2(f, dst / f.name)
    return found


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default="benchmark")
    ap.add_argument("--max-episodes", type=int, default=None)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--warm-from", type=Path, default=None, help="cache whose tdid proposals both runs start from")
    ap.add_argument("--out", type=Path, default=None, help="keep the two runs' results here (network-alone/, verified/)")
    ap.add_argument("--verified-opt", action="append", default=[], metavar="KEY=VALUE",
                    help="a tdid option for the verified run (repeatable)")
    args = ap.parse_args(argv)

    from avskit.runtime.paths import cache_root

    src = args.warm_from or cache_root()
    tmp = Path(tempfile.mkdtemp(prefix="avskit-verified-cost-"))
    try:
        from avskit.api import create_component
        from avskit.evaluation import EvalConfig, resolve_scene_names, run_eval

        names = resolve_scene_names(args.scenes)
        key = create_component("detector", "tdid", verify="none")._cache.model_key
        synthetic = src / "synthetic"

        def fresh_cache(label: str) -> int:
            cache = tmp / f"cache-{label.replace(' ', '-')}"
            cache.mkdir()
            if synthetic.exists():  # the generated scenes, not regenerated
                os.symlink(synthetic.resolve(), cache / "synthetic")
            os.environ["AVSKIT_CACHE"] = str(cache)
            return copy_proposals(src, cache / "detections" / "tdid", key, names)

        def run(label: str, methods: str, detector_options: dict) -> float:
            found = fresh_cache(label)
            cfg = EvalConfig(scenes=names, methods=methods.split(","), detector="tdid",
                             detector_options=detector_options, max_episodes=args.max_episodes)
            t0 = time.perf_counter()
            out = (args.out if args.out is not None else tmp) / label.replace(" ", "-")
            res = run_eval(cfg, out, workers=args.workers, overwrite=True, progress=sys.stderr.isatty())
            wall = time.perf_counter() - t0
            print(f"{label:<14} {methods:<48} {res.done:6d} episodes  {wall:8.1f} s  "
                  f"(proposals warm for {found} of {len(names)} scenes)", flush=True)
            return wall

        print(f"scenes {len(names)}, workers {args.workers or os.cpu_count()}, proposals from {src}")
        alone = run("network alone", FIVE, {"verify": "none"})
        verified = run("verified", FIVE + ",pomp-da-pd", dict(kv.split("=", 1) for kv in args.verified_opt))
        print(f"verified six methods / network-alone five: {verified / alone:.2f} ×")
        return 0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
