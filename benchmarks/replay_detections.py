"""Replay a detector's exported detections with one property of its errors removed, and see
which property the methods' results depend on (issue 29: the experiment that tells the
world from the method).

    avskit detectors export -d tdid -s easy-1,medium-2 --out dets/tdid
    python benchmarks/replay_detections.py --detections dets/tdid --methods pomp,pomp-pd \\
        --max-episodes 30 --out results/replay-tdid

Variants (``--variants``; :mod:`replay_transforms` says exactly what each keeps):

* ``recorded``: the files as exported;
* ``shuffled``: per (scene, target), the frames' detection outcomes permuted among the frames
  of one stratum (in view or not, distance bin, ...): r per distance bin and f kept, the
  correlation between adjacent views removed;
* ``sim-fp``: the true detections kept, the false positives replaced by independent ones at
  the file's per-frame rates (f out of view, the wrong-detection rate in view).

Each variant is written to ``OUT/variants/<variant>/<scene>.json`` (the calibration file the
export named copied beside it) and evaluated with ``--detector precomputed --detector-opt
file=OUT/variants/<variant>`` into ``OUT/eval/<variant>``. Printed: the measured properties
of each variant's detections (r, f, the in-view wrong rate, P(o | o at an adjacent pose) and
P(o | no o at an adjacent pose), each beside its value if views were independent), then one
markdown table, variant × method: episodes, SR ± SE, the paired SR difference against
``--reference`` ± SE with its 95 % interval (:func:`avskit.results.paired.paired_difference`),
and against the same method on the recorded detections. Without ``--out`` everything goes to
a temporary folder, removed at the end. ``--json``: one JSON object instead.
"""
from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # replay_transforms, beside this file

from replay_transforms import VARIANTS, empty_counts, scene_properties, summarise, transform  # noqa: E402


def write_variant(variant: str, files: dict[str, Path], scenes: dict, out: Path, seed: int) -> dict:
    """Write ``variant`` of every scene's file into ``out``; returns its summed properties."""
    out.mkdir(parents=True, exist_ok=True)
    counts = empty_counts()
    for name, path in files.items():
        data = json.loads(path.read_text())
        new = transform(variant, data, scenes[name], seed)
        calib = data.get("calibration")
        if calib and not Path(calib).is_absolute() and (path.parent / calib).is_file():
            shutil.copy2(path.parent / calib, out / calib)
        if variant == "recorded":
            shutil.copy2(path, out / path.name)
        else:
            (out / path.name).write_text(json.dumps(new, separators=(",", ":")))
        scene_properties(new, scenes[name], counts)
    return summarise(counts)


def evaluate(folder: Path, out: Path, args) -> list[dict]:
    from avskit.evaluation import EvalConfig, run_eval

    opts: dict[str, dict[str, str]] = {}
    for item in args.set:
        key, _, value = item.partition("=")
        slot, _, name = key.partition(".")
        opts.setdefault(slot, {})[name] = value
    cfg = EvalConfig(scenes=args.scene_list, methods=args.method_list, detector="precomputed",
                     detector_options={"file": str(folder)}, component_options=opts, sims=args.sims,
                     seed=args.seed, max_episodes=args.max_episodes)
    return run_eval(cfg, out, workers=args.jobs, overwrite=True, progress=False).records


def sr_values(records: list[dict], method: str) -> dict:
    from avskit.results.paired import episode_key

    return {episode_key(r): float(bool(r["success"])) for r in records if r["method"] == method}


def mean_se(x: list[float]) -> tuple[float, float]:
    n = len(x)
    if not n:
        return math.nan, math.nan
    m = sum(x) / n
    if n < 2:
        return m, math.nan
    return m, math.sqrt(sum((v - m) ** 2 for v in x) / (n - 1) / n)


def compare(xa: dict, xb: dict) -> dict:
    from avskit.results.paired import paired_difference

    n, _, _, diff, se, low, high = paired_difference(xa, xb)
    return {"n": n, "diff": diff, "se": se, "ci_low": low, "ci_high": high}


def results_table(records: dict[str, list[dict]], methods: list[str], reference: str) -> list[dict]:
    """One row per (variant, method): N, SR ± SE, − reference, − the same method recorded."""
    rows = []
    for variant, recs in records.items():
        for m in methods:
            x = sr_values(recs, m)
            sr, se = mean_se(list(x.values()))
            row = {"variant": variant, "method": m, "n": len(x), "sr": sr, "sr_se": se}
            if m != reference:
                row["vs_reference"] = compare(x, sr_values(recs, reference))
            if variant != "recorded" and "recorded" in records:
                row["vs_recorded"] = compare(x, sr_values(records["recorded"], m))
            rows.append(row)
    return rows


def _f(v, digits=3, sign=False) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:+.{digits}f}" if sign else f"{v:.{digits}f}"


def _diff(c: dict | None) -> str:
    if not c:
        return "–"
    return (f"{_f(c['diff'], sign=True)} ± {_f(c['se'])} "
            f"[{_f(c['ci_low'], sign=True)}, {_f(c['ci_high'], sign=True)}]")


def format_properties(props: dict[str, dict]) -> list[str]:
    lines = ["| variant | r | f (out of view) | wrong in view | P(o \\| o adjacent) (indep.) | "
             "P(o \\| no o adjacent) (indep.) | pairs | r by distance bin |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for v, p in props.items():
        bins = ", ".join(f"{b['min']:g}–{'∞' if b['max'] is None else format(b['max'], 'g')} m: {_f(b['recall'], 2)}"
                         for b in p["recall_by_distance"] if b["frames"])
        lines.append(f"| {v} | {_f(p['recall'])} | {_f(p['fp_rate'])} | {_f(p['fp_rate_in_view'])} | "
                     f"{_f(p['p_o_after_o'])} ({_f(p['p_o_after_o_indep'])}) | "
                     f"{_f(p['p_o_after_miss'])} ({_f(p['p_o_after_miss_indep'])}) | {p['pairs']} | {bins} |")
    return lines


def format_results(rows: list[dict], reference: str) -> list[str]:
    lines = [f"| variant | method | N | SR ± SE | SR − {reference} ± SE [95 %] | SR − recorded ± SE [95 %] |",
             "| --- | --- | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['method']} | {r['n']} | {_f(r['sr'])} ± {_f(r['sr_se'])} | "
                     f"{_diff(r.get('vs_reference'))} | {_diff(r.get('vs_recorded'))} |")
    return lines


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--detections", required=True, help="a folder of <scene>.json files (avskit detectors export)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--methods", default="pomp,pomp-pd")
    ap.add_argument("--reference", default="pomp", help="the method the paired differences are against")
    ap.add_argument("--scenes", default="", help="comma-separated; default: every scene of the folder")
    ap.add_argument("--max-episodes", type=int, default=None)
    ap.add_argument("--seed", type=int, default=0, help="the evaluation's seed and the transforms'")
    ap.add_argument("--sims", type=int, default=None, help="POMCP simulations per move (default: the methods')")
    ap.add_argument("--set", action="append", default=[], help="SLOT.NAME=V for the methods (repeatable)")
    ap.add_argument("-j", "--jobs", type=int, default=None, help="eval worker processes (default: all cores)")
    ap.add_argument("--out", default=None, help="keep the variant folders and the eval folders here")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the tables")
    args = ap.parse_args(argv)
    args.variant_list = [v for v in args.variants.split(",") if v]
    args.method_list = [m for m in args.methods.split(",") if m]
    if args.reference not in args.method_list:  # evaluated too: the differences need it
        args.method_list.insert(0, args.reference)
    bad = [v for v in args.variant_list if v not in VARIANTS]
    if bad:
        ap.error(f"unknown variant(s) {', '.join(bad)} (known: {', '.join(VARIANTS)})")
    return args


def run(args) -> dict:
    """Write the variants, evaluate them; ``{"properties", "results", "reference", "out"}``."""
    from avskit.api import load_scene
    from avskit_detectors.precomputed import files_of

    files = files_of(args.detections)
    if None in files:
        raise SystemExit(f"error: --detections {args.detections} must be a folder of <scene>.json files")
    wanted = [s for s in args.scenes.split(",") if s] or sorted(files)
    missing = [s for s in wanted if s not in files]
    if missing:
        raise SystemExit(f"error: {args.detections} has no file of scene(s) {', '.join(missing)}")
    files = {s: files[s] for s in wanted}
    args.scene_list = wanted
    scenes = {s: load_scene(s) for s in wanted}
    out = Path(args.out)
    props, records = {}, {}
    for v in args.variant_list:
        folder = out / "variants" / v
        props[v] = write_variant(v, files, scenes, folder, args.seed)
        records[v] = evaluate(folder, out / "eval" / v, args)
    return {"properties": props, "results": results_table(records, args.method_list, args.reference),
            "reference": args.reference}


def _clean(obj):
    if isinstance(obj, float) and math.isnan(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_clean(v) for v in obj]
    return obj


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    keep = args.out is not None
    if not keep:
        args.out = tempfile.mkdtemp(prefix="avskit-replay-")
    try:
        res = run(args)
    finally:
        if not keep:
            shutil.rmtree(args.out, ignore_errors=True)
    if args.json:
        print(json.dumps(_clean(res), indent=1))
        return 0
    print("**Measured properties of the detections** (o: a confident detection in view; "
          "adjacent: one move apart, in the same stratum; indep.: the value if views were independent)\n")
    print("\n".join(format_properties(res["properties"])))
    print("\n**Success per variant** (paired over identical episodes; ± one standard error)\n")
    print("\n".join(format_results(res["results"], res["reference"])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
