"""How the methods' searches end, on finished ``avskit eval`` results (the numbers behind
docs/reproduction.md's account of why PD does or does not pay with a detector).

    python benchmarks/pd_exits.py results/tdid results/tdid-tuned

Per method: the share of episodes whose exploration ended by the termination rule before
PD's deadline (a first confident detection for ``detection``; posterior confidence for
``prob``), ended at the deadline (``prob`` only: the most probable location after
``deadline`` real moves), or ran out of moves; and the success rate and localisation
errors within each group. The deadline is read from the run's configuration; an exit on
confidence in the very move the deadline falls due counts as a deadline exit. Markdown on
stdout.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path


def deadlines(folder: Path) -> dict[str, int]:
    """method → PD's deadline in moves (0 = none or not a ``prob`` termination)."""
    cfg = json.loads((folder / "run.json").read_text())["config"]["methods"]
    out = {}
    for m, spec in cfg.items():
        term = spec.get("components", {}).get("termination", {})
        out[m] = int(term.get("options", {}).get("deadline", 0) or 0) if term.get("name") == "prob" else 0
    return out


def groups(records: list[dict], deadline: int) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {"confident": [], "deadline": [], "out of moves": []}
    for r in records:
        if r["exit_reason"] != "termination":
            out["out of moves"].append(r)
        elif deadline and r["exploration_length"] >= deadline:
            out["deadline"].append(r)
        else:
            out["confident"].append(r)
    return out


def table(folder: Path) -> list[str]:
    recs: dict[str, list[dict]] = {}
    for line in (folder / "episodes.jsonl").read_text().splitlines():
        r = json.loads(line)
        recs.setdefault(r["method"], []).append(r)
    dl = deadlines(folder)
    lines = ["| method | exit | episodes | share | SR in group | localisation errors in group |",
             "| --- | --- | ---: | ---: | ---: | ---: |"]
    for m in [m for m in dl if m in recs] + [m for m in recs if m not in dl]:  # the run's method order
        rs = recs[m]
        for name, g in groups(rs, dl.get(m, 0)).items():
            if not g:
                continue
            sr = sum(bool(r["success"]) for r in g) / len(g)
            loc = sum(r["error_type"] == "localisation" for r in g) / len(g)
            lines.append(f"| {m} | {name} | {len(g)} | {len(g) / len(rs):.0%} | {sr:.2f} | {loc:.0%} |")
    return lines


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    for folder in map(Path, argv):
        print(f"\n**{folder.name}**\n")
        print("\n".join(table(folder)))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
