"""Reliability of PD's exits: is an exit at confidence c right a fraction c of the time?

    python benchmarks/pd_reliability.py results/sim results/tdid --png reliability.png

Reads the ``episodes.jsonl`` of each ``avskit eval`` folder (:func:`avskit.results.tables.load_records`).
A record is a PD exit when it carries ``exit_confidence`` (the posterior mass within the merge
radius of the exit location; records without it, or with null, are not PD's and are skipped)
and ended by the termination rule (``exit_reason == "termination"``). An exit is **right** when
its ``error_type`` is not ``"localisation"`` (a success, or a docking error after the right
place). Exits are binned by confidence (``--bins``, default 0, 0.5, 0.9, 0.99, 0.999, 1; a
bin is [lo, hi), the last one closed) and printed per method: exits, fraction right ± its
standard error, mean confidence, |gap| = |fraction right − mean confidence|, and whether
every bin with ≥ 30 exits is within 0.05 (calibrated). ``--png PATH``: a reliability
diagram (matplotlib), one line per method, marker area by exits, the diagonal.
``--json``: one JSON object instead of the table.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

DEFAULT_BINS = (0.0, 0.5, 0.9, 0.99, 0.999, 1.0)
#: a bin with at least this many exits must be within TOLERANCE of the diagonal
MIN_EXITS, TOLERANCE = 30, 0.05


def exits(records: list[dict]) -> list[tuple[str, float, bool]]:
    """(method, exit confidence, right) of every PD exit among ``records``."""
    out = []
    for r in records:
        c = r.get("exit_confidence")
        if c is None or r.get("exit_reason") != "termination":
            continue
        out.append((str(r["method"]), float(c), r.get("error_type") != "localisation"))
    return out


def bin_of(c: float, bins) -> int:
    for i, (lo, hi) in enumerate(zip(bins[:-1], bins[1:])):
        if lo <= c < hi or (i == len(bins) - 2 and c == hi):
            return i
    return -1


def reliability(points: list[tuple[str, float, bool]], bins=DEFAULT_BINS) -> dict[str, dict]:
    """method → {"bins": [{lo, hi, exits, right, right_se, confidence, gap}], "calibrated"}."""
    out: dict[str, dict] = {}
    for m in dict.fromkeys(p[0] for p in points):
        mine = [p for p in points if p[0] == m]
        rows = []
        for i, (lo, hi) in enumerate(zip(bins[:-1], bins[1:])):
            sel = [p for p in mine if bin_of(p[1], bins) == i]
            n = len(sel)
            right = sum(p[2] for p in sel) / n if n else math.nan
            se = math.sqrt(right * (1 - right) / (n - 1)) if n > 1 else math.nan
            conf = sum(p[1] for p in sel) / n if n else math.nan
            rows.append({"lo": lo, "hi": hi, "exits": n, "right": right, "right_se": se,
                         "confidence": conf, "gap": abs(right - conf) if n else math.nan})
        big = [b for b in rows if b["exits"] >= MIN_EXITS]
        out[m] = {"exits": len(mine), "bins": rows,
                  "calibrated": all(b["gap"] <= TOLERANCE for b in big) if big else None}
    return out


def _f(v, digits=3) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def format_table(rel: dict[str, dict]) -> list[str]:
    lines = ["| method | confidence bin | exits | right ± SE | mean confidence | \\|gap\\| |",
             "| --- | --- | ---: | ---: | ---: | ---: |"]
    for m, d in rel.items():
        for b in d["bins"]:
            lines.append(f"| {m} | [{b['lo']:g}, {b['hi']:g}{']' if b['hi'] == 1.0 else ')'} | {b['exits']} | "
                         f"{_f(b['right'])} ± {_f(b['right_se'])} | {_f(b['confidence'], 4)} | {_f(b['gap'])} |")
    lines.append("")
    for m, d in rel.items():
        verdict = {True: "yes", False: "no", None: f"no bin with ≥ {MIN_EXITS} exits"}[d["calibrated"]]
        lines.append(f"- {m}: {d['exits']} exits; every bin with ≥ {MIN_EXITS} exits within {TOLERANCE}: {verdict}")
    return lines


def plot(rel: dict[str, dict], path: str | Path) -> None:
    """A reliability diagram: fraction right against mean confidence, per method."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise SystemExit("error: --png needs matplotlib (pip install matplotlib)") from None
    fig, ax = plt.subplots(figsize=(4.2, 4.0), dpi=150)
    ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls="--", label="perfectly calibrated")
    most = max((b["exits"] for d in rel.values() for b in d["bins"]), default=1) or 1
    for m, d in rel.items():
        pts = [b for b in d["bins"] if b["exits"]]
        if not pts:
            continue
        x, y = [b["confidence"] for b in pts], [b["right"] for b in pts]
        (line,) = ax.plot(x, y, lw=1.2, label=f"{m} ({d['exits']} exits)")
        ax.scatter(x, y, s=[15 + 185 * b["exits"] / most for b in pts], color=line.get_color(),
                   edgecolor="white", linewidth=0.5, zorder=3)
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("PD's exit confidence (mean per bin)")
    ax.set_ylabel("fraction of exits at the target")
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, color="0.85")
    ax.legend(frameon=False, fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def load(folders: list[str]) -> list[dict]:
    from avskit.formats.records import EPISODES_FILE
    from avskit.results.tables import load_records

    records = []
    for spec in folders:
        label, _, f = spec.rpartition("=") if "=" in spec else ("", "", spec)
        path = Path(f) / EPISODES_FILE
        if not path.is_file():
            raise SystemExit(f"error: {f} is not an 'avskit eval' results folder (no {EPISODES_FILE})")
        recs = load_records(path)
        if label:  # LABEL=FOLDER: the folder's methods are named "method (LABEL)"
            recs = [{**r, "method": f"{r['method']} ({label})"} for r in recs]
        records += recs
    return records


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("folders", nargs="+", help="avskit eval results folders, or LABEL=FOLDER (methods named "
                    "'method (LABEL)', to tell detectors apart)")
    ap.add_argument("--bins", default=",".join(f"{b:g}" for b in DEFAULT_BINS),
                    help="increasing bin edges in [0, 1]")
    ap.add_argument("--png", default=None, help="write the reliability diagram here")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    try:
        bins = [float(b) for b in args.bins.split(",")]
    except ValueError:
        ap.error(f"--bins {args.bins!r}: comma-separated numbers")
    if len(bins) < 2 or any(b >= c for b, c in zip(bins, bins[1:])) or bins[0] < 0 or bins[-1] > 1:
        ap.error(f"--bins {args.bins!r}: at least two increasing edges in [0, 1]")
    rel = reliability(exits(load(args.folders)), bins)
    if args.png:
        plot(rel, args.png)
    if args.json:
        clean = json.loads(json.dumps(rel).replace("NaN", "null"))
        print(json.dumps(clean, indent=1))
    elif not rel:
        print("no PD exits (no record with exit_confidence that ended by termination)")
    else:
        print("\n".join(format_table(rel)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
