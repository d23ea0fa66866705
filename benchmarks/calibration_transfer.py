"""Does a detector's calibration on tuning scenes predict the benchmark's? (issue 29)

    python benchmarks/calibration_transfer.py --detector sim \\
        --tune syn_easy_1-52,syn_easy_2-57,syn_medium_1-56,syn_medium_2-58,syn_medium_3-52,syn_hard_1-51,syn_hard_2-53,syn_hard_3-56 \\
        --bench benchmark --max-frames 30

Calibrates the detector on each scene set as ``avskit detectors calibrate`` does
(:func:`avskit.detection.calibrate.calibrate`: every target of every scene, on all frames
or ``--max-frames`` drawn uniformly per scene) and prints, for both sets, the statistics
PD's model is built from (:func:`avskit.detection.calibrate.search_stats`,
:func:`avskit.detection.calibrate.repeat_stats`), pooled over the set:

* ``r``: recall given the target location in view (n: frames with it in view);
* ``f``: false-positive rate per frame with it out of view (n: those frames);
* ``fp_rate_in_view``: a false detection with it in view (n: frames with it in view);
* ``rho``: how often a false positive comes back at its place (``fp_repeat.repeat``; n: the pairs);
* ``sigma`` (m): the per-axis spread of true positives' map points (n: the true positives).

Each with a standard error: binomial sqrt(p(1-p)/n) for the rates, sigma/sqrt(2n) for
sigma (that of an RMS of n Gaussian 2-D errors). The pairs behind rho are not independent
(one false positive makes several), so its error is a lower bound. A statistic *agrees*
when |tune - bench| <= 2 sqrt(se_tune^2 + se_bench^2). Output: a markdown table, or with
``--json`` one JSON object on stdout. Bad input (an unknown scene or detector, a bad option)
is one line on stderr and exit status 2.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time

#: the statistics compared: (row label, key in the result, what n is counted in)
STATS = (("r (recall in view)", "recall", "frames in view"),
         ("f (FP rate per frame, out of view)", "fp_rate", "frames out of view"),
         ("fp_rate_in_view", "fp_rate_in_view", "frames in view"),
         ("rho (FP repeat)", "rho", "pairs"),
         ("sigma (m)", "sigma", "true positives"))


def binomial_se(p: float | None, n: int) -> float | None:
    """sqrt(p(1-p)/n), None without a value or a count."""
    if p is None or not n:
        return None
    return math.sqrt(p * (1 - p) / n)


def set_stats(calibration: dict) -> dict[str, dict]:
    """{statistic: {value, se, n}} of one calibration (:func:`avskit.detection.calibrate.calibrate`'s dict)."""
    s = calibration["search"]
    inv, out, pairs, tps = s["frames_in_view"], s["frames_out_of_view"], s["fp_repeat"]["pairs"], s["true_positives"]
    rho = s["fp_repeat"]["repeat"]
    sigma = s["sigma"]
    return {
        "recall": {"value": s["recall"], "se": binomial_se(s["recall"], inv), "n": inv},
        "fp_rate": {"value": s["fp_rate"], "se": binomial_se(s["fp_rate"], out), "n": out},
        "fp_rate_in_view": {"value": s["fp_rate_in_view"], "se": binomial_se(s["fp_rate_in_view"], inv), "n": inv},
        "rho": {"value": rho, "se": binomial_se(rho, pairs), "n": pairs},
        "sigma": {"value": sigma, "se": sigma / math.sqrt(2 * tps) if sigma is not None and tps else None, "n": tps},
    }


def clustered_stats(per_scene: list[dict[str, dict]]) -> dict[str, dict]:
    """{statistic: {value, se, n}} pooled over scenes, with a scene-clustered standard error:
    the pooled ratio p = Σ y_s / Σ n_s and sqrt(m/(m − 1) Σ (y_s − p n_s)²) / Σ n_s over the
    m scenes (frames of one scene share its objects and look-alikes, so they are not
    independent draws; this SE counts scenes, not frames). σ is pooled the same way."""
    out = {}
    for key in per_scene[0]:
        parts = [(st[key]["value"] * st[key]["n"], st[key]["n"]) for st in per_scene
                 if st[key]["value"] is not None and st[key]["n"]]
        n = sum(w for _, w in parts)
        m = len(parts)
        if not n:
            out[key] = {"value": None, "se": None, "n": 0, "scenes": m}
            continue
        p = sum(y for y, _ in parts) / n
        se = math.sqrt(m / (m - 1) * sum((y - p * w) ** 2 for y, w in parts)) / n if m > 1 else None
        out[key] = {"value": p, "se": se, "n": n, "scenes": m}
    return out


def compare(tune: dict[str, dict], bench: dict[str, dict]) -> list[dict]:
    """One row per statistic: both values, the difference, its 2-se limit and whether they agree."""
    rows = []
    for label, key, unit in STATS:
        a, b = tune[key], bench[key]
        row = {"statistic": key, "label": label, "n_counts": unit, "tune": a, "bench": b,
               "diff": None, "limit": None, "agree": None}
        if a["value"] is not None and b["value"] is not None:
            row["diff"] = a["value"] - b["value"]
            row["limit"] = 2 * math.sqrt((a["se"] or 0.0) ** 2 + (b["se"] or 0.0) ** 2)
            row["agree"] = abs(row["diff"]) <= row["limit"] + 1e-12
        rows.append(row)
    return rows


def _cell(s: dict) -> str:
    if s["value"] is None:
        return f"n/a (n {s['n']})"
    se = "" if s["se"] is None else f" ± {s['se']:.3f}"
    return f"{s['value']:.3f}{se} (n {s['n']})"


def markdown(rows: list[dict], tune_names: list[str], bench_names: list[str]) -> str:
    """The comparison as a markdown table."""
    lines = [f"tune: {', '.join(tune_names)}", f"bench: {', '.join(bench_names)}", "",
             "| statistic | tune | bench | diff | 2·se | agree |", "| --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        diff = "n/a" if r["diff"] is None else f"{r['diff']:+.3f}"
        lim = "n/a" if r["limit"] is None else f"{r['limit']:.3f}"
        agree = "n/a" if r["agree"] is None else ("yes" if r["agree"] else "no")
        lines.append(f"| {r['label']} | {_cell(r['tune'])} | {_cell(r['bench'])} | {diff} | {lim} | {agree} |")
    return "\n".join(lines)


def calibrate_set(detector, names: list[str], max_frames: int | None, seed: int, label: str = "frames") -> dict:
    """The calibration of ``detector`` on the named scenes (loaded, generated on first use),
    with a progress line on stderr."""
    from avskit.cli.common import load_scenes
    from avskit.detection.calibrate import calibrate
    from avskit.runtime.progress import Progress

    scenes = load_scenes(names)
    total = sum((min(max_frames, s.n) if max_frames else s.n) * len(s.targets) for s in scenes)
    with Progress(label, total, unit="frames/s") as progress:
        return calibrate(detector, scenes, max_frames=max_frames, seed=seed, on_frame=progress.advance)


def run(args) -> dict:
    """Both calibrations and their comparison (the ``--json`` object)."""
    from avskit.api import resolve_scene_names
    from avskit.errors import AvskitError
    from avskit.options import parse_option_pairs
    from avskit.registry import get_registry

    if args.max_frames is not None and args.max_frames < 1:
        raise AvskitError(f"--max-frames must be at least 1, got {args.max_frames}")
    tune_names, bench_names = resolve_scene_names(args.tune), resolve_scene_names(args.bench)
    opts = parse_option_pairs(args.detector_opt)
    out: dict = {"detector": args.detector, "detector_options": opts, "max_frames": args.max_frames,
                 "seed": args.seed, "clustered": bool(args.clustered)}
    stats = {}
    for key, names in (("tune", tune_names), ("bench", bench_names)):
        det = get_registry().create("detector", args.detector, dict(opts))  # a fresh detector per set
        t0 = time.perf_counter()
        if args.clustered:  # one calibration per scene, pooled with a scene-clustered SE
            stats[key] = clustered_stats([set_stats(calibrate_set(det, [n], args.max_frames, args.seed,
                                                                  label=f"{key} {n} frames")) for n in names])
        else:
            stats[key] = set_stats(calibrate_set(det, names, args.max_frames, args.seed, label=f"{key} frames"))
        out[key] = {"scenes": names, "seconds": round(time.perf_counter() - t0, 1), "stats": stats[key]}
    out["rows"] = compare(stats["tune"], stats["bench"])
    return out


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--detector", required=True, help="detector name (sim, tdid, ...)")
    ap.add_argument("--detector-opt", action="append", default=[], metavar="NAME=VALUE",
                    help="detector option (repeatable)")
    ap.add_argument("--tune", required=True, help="tuning scenes: names and groups, as eval's --scenes")
    ap.add_argument("--bench", required=True, help="benchmark scenes (e.g. benchmark)")
    ap.add_argument("--max-frames", type=int, default=None, help="frames per scene, drawn uniformly (default: all)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the frame sample and the detector's rng")
    ap.add_argument("--clustered", action="store_true",
                    help="standard errors over scenes (each scene calibrated alone, pooled) instead of over frames")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    from avskit.errors import AvskitError

    args = parse_args(argv)
    try:
        res = run(args)
    except AvskitError as exc:
        print(f"calibration_transfer: error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
    else:
        print(f"detector {res['detector']}" + "".join(f", {k}={v}" for k, v in res["detector_options"].items())
              + f", max frames per scene {res['max_frames'] or 'all'}, seed {res['seed']}"
              + (", SE clustered by scene" if args.clustered else ", SE over frames") + " "
              f"(tune {res['tune']['seconds']}s, bench {res['bench']['seconds']}s)")
        print(markdown(res["rows"], res["tune"]["scenes"], res["bench"]["scenes"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
