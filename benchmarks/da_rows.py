"""POMP-DA-PD beside the paper's methods: SR, APL, localisation errors and paired differences.

    python benchmarks/da_rows.py results/sim            # one run with every method
    python benchmarks/da_rows.py results/tdid results/tdid-da   # rows from several runs

Reads ``episodes.jsonl`` of each folder (a method's records may come from different runs of
the same episodes: the seeds depend only on the scene, target and start), and prints per
method the episode-mean SR, APL over successful episodes and localisation errors, then
the differences the issue asks for, paired over identical episodes (mean ± standard
error): POMP-DA-PD − POMP, its ratio to POMP, − POMP-BE-PD, and its localisation errors −
POMP's. ``--json`` writes them as one object.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

DA = "pomp-da-pd"


def load(folders: list[Path]) -> dict[str, dict[tuple, dict]]:
    rows: dict[str, dict[tuple, dict]] = {}
    for folder in folders:
        for line in (folder / "episodes.jsonl").read_text().splitlines():
            r = json.loads(line)
            rows.setdefault(r["method"], {})[(r["scene"], r["target"], r["start"])] = r
    return rows


def paired(a: dict, b: dict, value) -> tuple[float, float, int]:
    """Mean and standard error of value(b) − value(a) over the episodes both have."""
    keys = sorted(set(a) & set(b))
    d = [value(b[k]) - value(a[k]) for k in keys]
    n = len(d)
    mean = sum(d) / n
    var = sum((x - mean) ** 2 for x in d) / (n - 1) if n > 1 else 0.0
    return mean, math.sqrt(var / n), n


def ratio(a: dict, b: dict) -> tuple[float, float]:
    """SR(b) / SR(a) over the common episodes, with a delta-method standard error."""
    keys = sorted(set(a) & set(b))
    n = len(keys)
    xa = [float(a[k]["success"]) for k in keys]
    xb = [float(b[k]["success"]) for k in keys]
    ma, mb = sum(xa) / n, sum(xb) / n
    cov = sum((p - ma) * (q - mb) for p, q in zip(xa, xb)) / (n - 1)
    va = sum((p - ma) ** 2 for p in xa) / (n - 1)
    vb = sum((q - mb) ** 2 for q in xb) / (n - 1)
    r = mb / ma
    se = abs(r) * math.sqrt(max(vb / mb ** 2 + va / ma ** 2 - 2 * cov / (ma * mb), 0.0) / n)
    return r, se


def success(r: dict) -> float:
    return float(r["success"])


def localisation(r: dict) -> float:
    return float(r["error_type"] == "localisation")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folders", nargs="+", type=Path)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = load(args.folders)
    out: dict = {"methods": {}, "differences": {}}
    print(f"{'method':12s} {'N':>5s} {'SR':>6s} {'APL':>6s} {'loc %':>6s}")
    for m, recs in rows.items():
        v = list(recs.values())
        ok = [r for r in v if r["success"]]
        s = {"n": len(v), "sr": len(ok) / len(v), "apl": sum(r["path_length"] for r in ok) / max(len(ok), 1),
             "localisation": sum(map(localisation, v)) / len(v)}
        out["methods"][m] = s
        print(f"{m:12s} {s['n']:5d} {s['sr']:6.3f} {s['apl']:6.1f} {100 * s['localisation']:6.1f}")
    if DA not in rows:
        return 0
    print()
    for base in ("pomp", "pomp-pd", "pomp-be-pd"):
        if base not in rows:
            continue
        d, se, n = paired(rows[base], rows[DA], success)
        out["differences"][f"SR {DA} - {base}"] = [d, se, n]
        print(f"SR  {DA} − {base:10s} {d:+.3f} ± {se:.3f}  ({n} episodes)")
    if "pomp" in rows:
        r, se = ratio(rows["pomp"], rows[DA])
        out["differences"][f"SR {DA} / pomp"] = [r, se]
        print(f"SR  {DA} / pomp        {r:.3f} ± {se:.3f}")
        d, se, n = paired(rows["pomp"], rows[DA], localisation)
        out["differences"][f"localisation {DA} - pomp"] = [d, se, n]
        print(f"loc {DA} − pomp        {d:+.3f} ± {se:.3f}")
        both = {k for k in rows["pomp"] if k in rows[DA] and rows["pomp"][k]["success"] and rows[DA][k]["success"]}
        d, se, n = paired({k: rows["pomp"][k] for k in both}, {k: rows[DA][k] for k in both},
                          lambda r: float(r["path_length"]))
        out["differences"][f"APL {DA} - pomp (both solved)"] = [d, se, n]
        print(f"APL {DA} − pomp        {d:+.2f} ± {se:.2f} moves ({n} episodes both solved)")
    if args.json:
        json.dump(out, sys.stdout, indent=2)
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
