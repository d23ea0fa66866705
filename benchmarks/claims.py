"""Check the paper's claims on finished ``avskit eval`` results, with standard errors.

    python benchmarks/claims.py results/gt results/sim results/tdid

For each results folder (one detector, the five methods), prints whether each claim of
the paper holds, as a paired difference over the same (scene, target, start) episodes
(mean difference ± its standard error; "holds" = the difference has the claimed sign and
is more than two standard errors from 0, "not shown" = within two, "reversed" = more than
two the other way):

* PD raises SR under detection errors:     SR(POMP-PD) − SR(POMP) > 0
* PD cuts localisation errors:             loc(POMP-PD) − loc(POMP) < 0
* BE raises SR:                            SR(POMP-BE) − SR(POMP) > 0, and with PD
* BE lowers APL (moves, over episodes both methods solved)
* POMP-BE-PD is best: SR(POMP-BE-PD) − SR(best other) ≥ 0

The PD claims are checked for avskit's own PD presets too (``avskit-pd``, ``pomp-da-pd``)
where the folder has them.

Markdown on stdout (docs/reproduction.md embeds it).
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path


#: avskit's own PD presets (not the paper's): their PD claims are checked too when a run has them
OWN_PD = ("avskit-pd", "pomp-da-pd")


def load(folder: Path) -> dict[str, dict[tuple, dict]]:
    """method → (scene, target, start) → record (first record of a key wins)."""
    out: dict[str, dict[tuple, dict]] = {}
    with open(folder / "episodes.jsonl", "rb") as f:
        for line in f:
            try:
                r = json.loads(line)
                key = (r["scene"], int(r["target"]), int(r["start"]))
                out.setdefault(r["method"], {}).setdefault(key, r)
            except (ValueError, KeyError, TypeError):
                continue
    return out


def paired(a: dict, b: dict, value) -> tuple[float, float, int]:
    """Mean and standard error of value(b) − value(a) over the keys both have (None skipped)."""
    diffs = []
    for key in a.keys() & b.keys():
        va, vb = value(a[key]), value(b[key])
        if va is not None and vb is not None:
            diffs.append(vb - va)
    n = len(diffs)
    if n < 2:
        return float("nan"), float("nan"), n
    m = sum(diffs) / n
    sd = math.sqrt(sum((d - m) ** 2 for d in diffs) / (n - 1))
    return m, sd / math.sqrt(n), n


def verdict(m: float, se: float, sign: int) -> str:
    if math.isnan(m):
        return "n/a"
    if se == 0:
        return "holds" if m * sign > 0 else ("no difference" if m == 0 else "reversed")
    z = m / se
    if z * sign > 2:
        return "holds"
    if z * sign < -2:
        return "reversed"
    return "not shown"


def success(r):
    return float(bool(r["success"]))


def loc_error(r):
    return float(r.get("error_type") == "localisation")


def claims(folder: Path) -> list[str]:
    data = load(folder)
    need = ["pomp", "pomp-be", "pomp-pd", "pomp-be-pd"]
    missing = [m for m in need if m not in data]
    if missing:
        return [f"{folder}: missing methods {', '.join(missing)}"]
    rows = []

    def row(name, a, b, value, sign, fmt="{:+.3f}"):
        m, se, n = paired(data[a], data[b], value)
        rows.append(f"| {name} | {b} − {a} | {fmt.format(m)} ± {se:.3f} | {n} | {verdict(m, se, sign)} |")

    row("PD raises SR", "pomp", "pomp-pd", success, +1)
    row("PD raises SR (with BE)", "pomp-be", "pomp-be-pd", success, +1)
    row("PD cuts localisation errors", "pomp", "pomp-pd", loc_error, -1)
    for own in (m for m in OWN_PD if m in data):  # avskit's own PD presets, where the run has them
        row(f"PD raises SR ({own}, not the paper's)", "pomp", own, success, +1)
        row(f"PD cuts localisation errors ({own})", "pomp", own, loc_error, -1)
    row("BE raises SR", "pomp", "pomp-be", success, +1)
    row("BE raises SR (with PD)", "pomp-pd", "pomp-be-pd", success, +1)
    both = {}
    for a, b in (("pomp", "pomp-be"), ("pomp-pd", "pomp-be-pd")):
        keys = {k for k in data[a].keys() & data[b].keys() if data[a][k]["success"] and data[b][k]["success"]}
        both[(a, b)] = ({k: data[a][k] for k in keys}, {k: data[b][k] for k in keys})
    for (a, b), (da, db) in both.items():
        m, se, n = paired(da, db, lambda r: float(r["path_length"]))
        rows.append(f"| BE lowers APL{' (with PD)' if a == 'pomp-pd' else ''} | {b} − {a}, episodes both solved | "
                    f"{m:+.2f} ± {se:.2f} moves | {n} | {verdict(m, se, -1)} |")
    others = [m for m in ("pomp", "pomp-be", "pomp-pd") if m in data]
    best = max(others, key=lambda m: sum(success(r) for r in data[m].values()) / max(len(data[m]), 1))
    m, se, n = paired(data[best], data["pomp-be-pd"], success)
    rows.append(f"| POMP-BE-PD is best | pomp-be-pd − {best} (best other) | {m:+.3f} ± {se:.3f} | {n} | "
                f"{'holds' if m >= 0 and verdict(m, se, +1) != 'reversed' else verdict(m, se, +1)} |")
    return rows


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0 if argv else 2
    for arg in argv:  # every folder checked before anything is printed
        if not (Path(arg) / "episodes.jsonl").is_file():
            print(f"error: {arg} is not an 'avskit eval' results folder (no episodes.jsonl)", file=sys.stderr)
            return 2
    for arg in argv:
        folder = Path(arg)
        print(f"\n**{folder.name}** (paired over identical episodes; ± one standard error)\n")
        print("| claim | difference | value | episodes | verdict |")
        print("| --- | --- | --- | ---: | --- |")
        for line in claims(folder):
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
