"""One compact Markdown table per results folder, from its ``summary.csv``.

    python benchmarks/table.py results/gt results/sim results/tdid

Rows: methods; columns: SR / APL / SPL averaged over scenes (± standard error, the
paper's convention) and the failure types (% of the method's episodes). Used by
docs/reproduction.md.
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path


def table(folder: Path) -> str:
    with open(folder / "summary.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    overall = {r["method"]: r for r in rows if r["level"] == "overall"}
    pooled = {r["method"]: r for r in rows if r["level"] == "pooled"}
    out = ["| method | N | SR ↑ | APL ↓ | SPL ↑ | localisation | docking | other |",
           "| --- | ---: | --- | --- | --- | ---: | ---: | ---: |"]
    for m, r in overall.items():
        p = pooled.get(m, r)
        n = int(p["n"])
        err = [100 * int(p[f"err_{e}"]) / n for e in ("localisation", "docking", "other")]
        out.append(f"| {m} | {n} | {float(r['sr']):.2f} ± {float(r['sr_se']):.2f} | "
                   f"{float(r['apl']):.1f} ± {float(r['apl_se']):.1f} | {float(r['spl']):.2f} ± {float(r['spl_se']):.2f} | "
                   f"{err[0]:.1f} % | {err[1]:.1f} % | {err[2]:.1f} % |")
    return "\n".join(out)


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    try:
        tables = [(Path(a).name, table(Path(a))) for a in argv]  # all read before anything is printed
    except (OSError, KeyError, ValueError) as exc:
        print(f"error: cannot read a results folder's summary.csv ({type(exc).__name__}: {exc})", file=sys.stderr)
        return 2
    for name, text in tables:
        print(f"\n**{name}**\n")
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
