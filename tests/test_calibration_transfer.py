"""benchmarks/calibration_transfer.py: a detector's calibration on two scene sets, compared
statistic by statistic with standard errors (issue 29)."""
from __future__ import annotations

import importlib.util
import json
import math
import sys

import pytest

from fakes import REPO

ROWS = ("r (recall in view)", "f (FP rate per frame, out of view)", "fp_rate_in_view", "rho (FP repeat)", "sigma (m)")


def _script():
    """benchmarks/calibration_transfer.py, imported once."""
    if "calibration_transfer" not in sys.modules:
        spec = importlib.util.spec_from_file_location("calibration_transfer",
                                                      REPO / "benchmarks" / "calibration_transfer.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules["calibration_transfer"] = mod
        spec.loader.exec_module(mod)
    return sys.modules["calibration_transfer"]


@pytest.fixture(scope="module")
def same_set():
    """sim calibrated on one tiny set twice (tune = bench), as --json gives it."""
    mod = _script()
    return mod.run(mod.parse_args(["--detector", "sim", "--tune", "easy", "--bench", "easy", "--max-frames", "8"]))


def test_a_set_against_itself_agrees_on_every_statistic(same_set):
    rows = same_set["rows"]
    assert [r["label"] for r in rows] == list(ROWS)
    assert same_set["tune"]["stats"] == same_set["bench"]["stats"]  # the same frames, the same rng
    assert all(r["diff"] == 0 and r["agree"] for r in rows if r["tune"]["value"] is not None)
    assert rows[0]["tune"]["n"] > 0 and rows[1]["tune"]["n"] > 0
    json.dumps(same_set)  # --json can print it


def test_the_table_has_a_row_per_statistic(same_set):
    md = _script().markdown(same_set["rows"], ["easy"], ["easy"])
    lines = [ln for ln in md.splitlines() if ln.startswith("| ") and not ln.startswith(("| statistic", "| ---"))]
    assert [ln.split(" | ")[0][2:] for ln in lines] == list(ROWS)
    assert all(ln.endswith("| yes |") or ln.endswith("| n/a |") for ln in lines)


def test_standard_errors_are_binomial():
    cal = {"search": {"frames_in_view": 100, "frames_out_of_view": 400, "recall": 0.8, "fp_rate": 0.05,
                      "fp_rate_in_view": 0.1, "true_positives": 50, "sigma": 0.2,
                      "fp_repeat": {"pairs": 25, "repeat": 0.2}}}
    s = _script().set_stats(cal)
    assert s["recall"]["se"] == pytest.approx(0.04) and s["recall"]["n"] == 100
    assert s["fp_rate"]["se"] == pytest.approx(math.sqrt(0.05 * 0.95 / 400))
    assert s["rho"]["se"] == pytest.approx(0.08) and s["rho"]["n"] == 25
    assert s["sigma"]["se"] == pytest.approx(0.02)


def test_a_difference_beyond_two_standard_errors_disagrees():
    mod = _script()
    tune = {k: {"value": 0.82, "se": 0.01, "n": 1000} for _, k, _ in mod.STATS}
    bench = {k: {"value": 0.66, "se": 0.02, "n": 500} for _, k, _ in mod.STATS}
    near = {k: {"value": 0.84, "se": 0.01, "n": 1000} for _, k, _ in mod.STATS}
    assert not any(r["agree"] for r in mod.compare(tune, bench))
    assert all(r["agree"] for r in mod.compare(tune, near))  # 0.02 <= 2 * sqrt(2) * 0.01
    bench["sigma"] = {"value": None, "se": None, "n": 0}
    assert mod.compare(tune, bench)[-1]["agree"] is None


def test_an_unknown_scene_is_one_line(capsys):
    assert _script().main(["--detector", "sim", "--tune", "no_such_scene", "--bench", "easy"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("calibration_transfer: error:") and "no_such_scene" in err and "\n" not in err


def test_tune_pd_tunes_on_one_family_scene_per_benchmark_scene():
    from avskit_scenes.synthetic.source import BENCHMARK, family_base

    spec = importlib.util.spec_from_file_location("tune_pd", REPO / "benchmarks" / "tune_pd.py")
    tune_pd = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tune_pd)
    family = [family_base(n) for n in tune_pd.TUNING_SCENES.split(",")]
    assert sorted(base for base, _ in family) == sorted(BENCHMARK)
    tdid_seeds = {11, 12, 13, 14, 21, 22, 23, 24, 31, 32, 33, 34}  # TDID's training, calibration, old tuning scenes
    assert not {seed for _, seed in family} & tdid_seeds
    by_difficulty = {}
    for base, seed in family:
        by_difficulty.setdefault(BENCHMARK[base]["difficulty"], []).append(seed)
    assert all(len(set(s)) == len(s) for s in by_difficulty.values())  # no two alike apartments
    assert tune_pd.QUICK_TUNING_SCENES == "easy-14,medium-24,hard-34"


def test_clustered_standard_error_counts_scenes_not_frames():
    """Two scenes that disagree (0.2 and 0.6 over 100 frames each) pool to 0.4 with a
    between-scene SE of 0.2 (sqrt(2 · (20 − 40)² + (60 − 40)²) / 200), far above the
    binomial SE over 200 frames (0.035); scenes that agree give 0."""
    def scene(p):
        return {"recall": {"value": p, "se": None, "n": 100}}

    ct = _script()
    out = ct.clustered_stats([scene(0.2), scene(0.6)])["recall"]
    assert out["value"] == pytest.approx(0.4) and out["n"] == 200 and out["scenes"] == 2
    assert out["se"] == pytest.approx(math.sqrt(2 * (20 ** 2 + 20 ** 2)) / 200)
    assert ct.clustered_stats([scene(0.3), scene(0.3)])["recall"]["se"] == pytest.approx(0.0)
