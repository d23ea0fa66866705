"""Choose PD's settings on scenes that are NOT benchmark scenes (scientific hygiene).

    python benchmarks/tune_pd.py --detector tdid --methods pomp,pomp-pd \\
        --grid termination.confidence=0.5,0.7,0.9 --grid termination.repeats=sticky,independent

Runs ``avskit eval``'s protocol (every target × its AVDB starts, or ``--max-episodes``
per scene) on the tuning scenes for every combination of the ``--grid`` values, and prints
SR / APL / SPL and the error types per method and setting. Methods without the option
(``pomp`` has no ``prob`` termination) run once per setting with identical results; they
are the reference row.

The default tuning scenes (``TUNING_SCENES``) are the benchmark scenes' families, one
per benchmark scene: ``syn_easy_1-52, syn_easy_2-57, syn_medium_1-56, syn_medium_2-58,
syn_medium_3-52, syn_hard_1-51, syn_hard_2-53, syn_hard_3-56``. Each is made with its
benchmark scene's generator parameters and frame size (docs/scenes.md), so a detector
sees there what it sees on the benchmark; its seed (51-60, none of TDID's training or
calibration seeds, distinct within a difficulty) is the one whose layout has the pose
count and low-furniture area (k ≈ 28 per m²) closest to its benchmark scene's, chosen
from the layouts alone, before any detector ran. ``benchmarks/calibration_transfer.py``
checks a detector's calibration there against the benchmark's. The earlier tuning scenes
``easy-14,medium-24,hard-34`` (``QUICK_TUNING_SCENES``: default generator parameters,
frames at the default size), on which the settings and numbers in docs/reproduction.md
were tuned, are ``--scenes easy-14,medium-24,hard-34``.
"""
from __future__ import annotations

import argparse
import itertools
import shutil
import sys
import tempfile
import time

#: the default tuning scenes: the benchmark scenes' families (module docstring)
TUNING_SCENES = ("syn_easy_1-52,syn_easy_2-57,syn_medium_1-56,syn_medium_2-58,syn_medium_3-52,"
                 "syn_hard_1-51,syn_hard_2-53,syn_hard_3-56")
#: the tuning scenes before issue 29 (quick scenes: default generator parameters and frame size)
QUICK_TUNING_SCENES = "easy-14,medium-24,hard-34"


def main(argv: list[str] | None = None) -> int:
    from avskit.evaluation import EvalConfig, run_eval
    from avskit.results.metrics import summarise

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenes", default=TUNING_SCENES,
                    help=f"tuning scenes (default: the benchmark's families; the earlier set: {QUICK_TUNING_SCENES})")
    ap.add_argument("--methods", default="pomp,pomp-pd,pomp-be-pd")
    ap.add_argument("--detector", default="sim")
    ap.add_argument("--grid", action="append", default=[], help="SLOT.NAME=V1,V2,... (repeatable)")
    ap.add_argument("--set", action="append", default=[], help="SLOT.NAME=V held fixed in every setting (repeatable), "
                    "e.g. detector.checkpoint=X.pt with termination.calibration=X.calibration.json")
    ap.add_argument("--max-episodes", type=int, default=None)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    axes = []
    for g in args.grid:
        key, _, values = g.partition("=")
        axes.append([(key, v) for v in values.split(",")])
    scenes = [s for s in args.scenes.split(",") if s]
    methods = [m for m in args.methods.split(",") if m]
    print(f"detector {args.detector}, scenes {','.join(scenes)}" + "".join(f", {f}" for f in args.set))
    print(f"{'setting':<48} {'method':<12} {'N':>5} {'SR':>6} {'APL':>6} {'SPL':>6} {'loc%':>6} {'dock%':>6} {'oth%':>6}")
    for combo in itertools.product(*axes) if axes else [()]:
        opts: dict[str, dict[str, str]] = {}
        for key, v in [tuple(f.split("=", 1)) for f in args.set] + list(combo):
            slot, _, name = key.partition(".")
            opts.setdefault(slot, {})[name] = v
        det_opts = opts.pop("detector", {})  # detector.NAME=V: the detector's options
        cfg = EvalConfig(scenes=scenes, methods=methods, detector=args.detector, detector_options=det_opts,
                         component_options=opts,
                         seed=args.seed, max_episodes=args.max_episodes)
        out = tempfile.mkdtemp(prefix="avskit-tune-")
        t0 = time.perf_counter()
        try:
            res = run_eval(cfg, out, workers=args.workers, overwrite=True, progress=False)
        finally:
            shutil.rmtree(out, ignore_errors=True)
        label = " ".join(f"{k}={v}" for k, v in combo) or "(defaults)"
        for m in methods:
            recs = [r for r in res.records if r["method"] == m]
            s = summarise(recs) if recs else None
            n = len(recs)
            err = {e: sum(r["error_type"] == e for r in recs) / max(n, 1) * 100
                   for e in ("localisation", "docking", "other")}
            print(f"{label:<48} {m:<12} {n:5d} {s.sr:6.3f} {s.apl:6.1f} {s.spl:6.3f} "
                  f"{err['localisation']:6.1f} {err['docking']:6.1f} {err['other']:6.1f}", flush=True)
        print(f"  ({time.perf_counter() - t0:.0f}s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
