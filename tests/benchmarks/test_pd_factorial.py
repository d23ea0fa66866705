"""benchmarks/pd_factorial.py (issue 29): the cells of PD's factorial, and the main effects
and best cell computed from records whose successes are known; one tiny run end to end."""
from __future__ import annotations

import importlib.util
import sys

import pytest

from fakes import REPO


def script():
    if "pd_factorial" not in sys.modules:
        sys.path.insert(0, str(REPO / "benchmarks"))
        spec = importlib.util.spec_from_file_location("pd_factorial", REPO / "benchmarks" / "pd_factorial.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["pd_factorial"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["pd_factorial"]


def test_cells_cross_the_derived_axes_and_vary_the_exit_at_the_plain_cell():
    mod = script()
    cells = mod.cells()
    derived = [c for c in cells if c["model"] == "derived"]
    assert len([c for c in cells if c["model"] == "paper"]) == 2  # deadline 0 and 150
    assert len(derived) == 2 * 3 * 3 * 2 + 1  # crossed axes, and exit=tau once
    assert len({mod.cell_id(c) for c in cells}) == len(cells)
    plain = {k: v[0] for k, v in mod.AXES.items()}
    assert {"model": "derived", **plain} in cells and {"model": "derived", **plain, "exit": "tau"} in cells
    assert all(c["exit"] == "posterior" for c in derived if c != {"model": "derived", **plain, "exit": "tau"})
    assert mod.parse_axes(["classes=", "repeats=independent,sticky"])["repeats"] == ("independent", "sticky")
    assert "classes" not in mod.parse_axes(["classes="])


def _rec(cell, method, start, success):
    return {"cell": cell, "method": method, "scene": "s", "target": 1, "start": start, "success": success,
            "error_type": None if success else "localisation"}


def test_main_effect_pairs_cells_that_differ_in_one_axis_and_the_best_cell_is_the_plainest_tie():
    mod = script()
    axes = {"scores": ("false", "true")}
    base = mod.cell_id({"model": "derived", "scores": "false"})
    more = mod.cell_id({"model": "derived", "scores": "true"})
    recs = [_rec(mod.REFERENCE_CELL, "pomp", s, s < 2) for s in range(4)]
    recs += [_rec(base, "pomp-pd", s, s < 3) for s in range(4)]  # SR 0.75
    recs += [_rec(more, "pomp-pd", s, s < 1) for s in range(4)]  # SR 0.25: scores=true costs 0.5
    text = mod.table(recs, "pomp", axes)
    assert "| scores=true (vs false) | pomp-pd | 1 | -0.500 ±" in text
    assert f"Best cell for pomp-pd: {base} — SR 0.750, +0.250" in text
    tie = [r for r in recs if r["cell"] != more] + [_rec(more, "pomp-pd", s, s < 3) for s in range(4)]
    assert f"Best cell for pomp-pd: {base} —" in mod.table(tie, "pomp", axes)  # a tie goes to the plainer


def test_a_tiny_factorial_runs_and_resumes(tmp_path, capsys):
    mod = script()
    argv = ["--detector", "gt", "--scenes", "easy", "--episodes", "1", "-j", "1", "--out", str(tmp_path),
            "--methods", "pomp-pd", "--axis", "classes=", "--axis", "repeats=independent", "--axis", "scores=false",
            "--axis", "exit=posterior"]
    assert mod.main(argv) == 0
    lines = (tmp_path / "records.jsonl").read_text().splitlines()
    assert len(lines) == 1 + 2 + 2  # the reference, the paper's two cells, the derived deadline 0 and 150
    assert mod.main(argv) == 0  # resumed: nothing to run again
    assert len((tmp_path / "records.jsonl").read_text().splitlines()) == len(lines)
    assert "Best cell for pomp-pd" in (tmp_path / "table.md").read_text()
