"""benchmarks/pd_reliability.py (issue 29): PD's exits binned by exit_confidence, on
synthetic records whose fractions right are known, and the diagram written."""
from __future__ import annotations

import importlib.util
import json
import math

import pytest

import fakes
from fakes import REPO


def script():
    spec = importlib.util.spec_from_file_location("pd_reliability", REPO / "benchmarks" / "pd_reliability.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def pd_rec(method, conf, right, start, exit_reason="termination"):
    r = fakes.rec("s1", method, right, 5, 4, error="localisation", start=start)
    r.update(exit_reason=exit_reason, exit_confidence=conf)
    return r


@pytest.fixture
def folder(tmp_path):
    recs = []
    # pomp-pd: 40 exits at 0.95 (36 right: 0.90), 10 at 0.3 (5 right), one past the step limit
    recs += [pd_rec("pomp-pd", 0.95, i < 36, i) for i in range(40)]
    recs += [pd_rec("pomp-pd", 0.3, i < 5, 100 + i) for i in range(10)]
    recs.append(pd_rec("pomp-pd", 0.99, False, 200, exit_reason="step_limit"))
    # a docking error after the right place is a right exit
    docking = pd_rec("pomp-pd", 1.0, False, 300)
    docking["error_type"] = "docking"
    recs.append(docking)
    # pomp carries no exit_confidence: not PD, skipped
    recs += [fakes.rec("s1", "pomp", True, 5, 4, start=i) | {"exit_reason": "termination"} for i in range(5)]
    (tmp_path / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    return tmp_path


def test_the_bins_hold_the_exits_and_their_fractions_right(folder, capsys):
    mod = script()
    assert mod.main([str(folder), "--json"]) == 0
    rel = json.loads(capsys.readouterr().out)
    assert list(rel) == ["pomp-pd"]  # pomp has no exit_confidence
    d = rel["pomp-pd"]
    assert d["exits"] == 51  # the step-limit episode is not an exit
    by = {(b["lo"], b["hi"]): b for b in d["bins"]}
    low, mid, top = by[(0.0, 0.5)], by[(0.9, 0.99)], by[(0.999, 1.0)]
    assert (low["exits"], low["right"]) == (10, 0.5) and math.isclose(low["confidence"], 0.3)
    assert math.isclose(low["right_se"], math.sqrt(0.25 / 9))
    assert mid["exits"] == 40 and math.isclose(mid["right"], 0.9) and math.isclose(mid["gap"], 0.05)
    assert (top["exits"], top["right"]) == (1, 1.0)  # 1.0 falls in the last, closed bin; docking is right
    assert by[(0.5, 0.9)]["exits"] == 0 and by[(0.5, 0.9)]["right"] is None
    assert d["calibrated"] is True  # the only bin with ≥ 30 exits is within 0.05


def test_the_table_says_when_a_big_bin_is_off_the_diagonal(folder, capsys):
    mod = script()
    assert mod.main([str(folder), "--bins", "0,0.5,0.97,1"]) == 0
    out = capsys.readouterr().out
    assert "| pomp-pd | [0.5, 0.97) | 40 | 0.900 ± 0.048 | 0.9500 | 0.050 |" in out
    rel = mod.reliability(mod.exits(mod.load([str(folder)])), [0, 0.5, 0.97, 1])
    assert rel["pomp-pd"]["calibrated"] is True
    rel = mod.reliability([("m", 0.99, i < 27) for i in range(30)], [0, 0.5, 1])  # 0.90 right at 0.99
    assert rel["m"]["calibrated"] is False


def test_bad_bins_and_folders_are_one_error(folder, tmp_path, capsys):
    mod = script()
    with pytest.raises(SystemExit):
        mod.main([str(folder), "--bins", "0,0.9,0.5"])
    with pytest.raises(SystemExit, match="not an 'avskit eval' results folder"):
        mod.main([str(tmp_path / "nothing")])


def test_the_diagram_is_written(folder, tmp_path):
    pytest.importorskip("matplotlib")
    png = tmp_path / "rel.png"
    assert script().main([str(folder), "--png", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000


def test_a_labelled_folder_names_its_methods_apart(folder):
    mod = script()
    rel = mod.reliability(mod.exits(mod.load([f"tdid={folder}", str(folder)])), [0, 0.5, 1])
    assert any(m.endswith(" (tdid)") for m in rel) and any("(" not in m for m in rel)
