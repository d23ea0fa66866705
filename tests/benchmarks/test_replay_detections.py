"""benchmarks/replay_detections.py (issue 29): the transforms of an exported detections
file keep what they say they keep (per-stratum detection counts, true detections, the
false-positive rate) and remove what they say they remove; the script runs end to end."""
from __future__ import annotations

import importlib.util
import json
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

import fakes
from fakes import REPO

SCENE = "easy"  # a quick synthetic scene with frames (912 poses, 14 targets)
BENCH = str(REPO / "benchmarks")


def module(name):
    if BENCH not in sys.path:
        sys.path.insert(0, BENCH)
    spec = importlib.util.spec_from_file_location(name, REPO / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim_export")
    r = CliRunner().invoke(fakes.cli_app(), ["detectors", "export", "-d", "sim", "-s", SCENE, "--out", str(out),
                                             "--no-progress"])
    assert r.exit_code == 0, r.output
    return out


@pytest.fixture(scope="module")
def scene():
    from avskit.api import load_scene

    return load_scene(SCENE)


@pytest.fixture(scope="module")
def data(exported):
    return json.loads((exported / f"{SCENE}.json").read_text())


def per_stratum(rt, data, scene, what):
    """(target, stratum) → frames whose target rows satisfy ``what(sr, row, pose, tid)``."""
    sr = rt.SceneRows(data, scene)
    out = {}
    for tid, t in scene.targets.items():
        for key, poses in sr.strata(t).items():
            out[(tid, key)] = sum(any(what(sr, r, p, tid) for r in sr.of(p, tid)) for p in poses)
    return out


def confident(sr, r, p, tid):
    return r[4] >= 0.9


def true_seen(sr, r, p, tid):
    return sr.counts(r, p) and sr.is_true(r, p, tid)


def test_shuffled_keeps_the_counts_per_stratum_and_changes_the_order(data, scene):
    rt = module("replay_transforms")
    new = rt.shuffle_scene(data, scene, seed=3)
    assert data["detections"] != new["detections"]
    assert per_stratum(rt, new, scene, confident) == per_stratum(rt, data, scene, confident)
    assert per_stratum(rt, new, scene, true_seen) == per_stratum(rt, data, scene, true_seen)
    seen = lambda sr, r, p, tid: sr.counts(r, p)  # noqa: E731  (an observation o = 1 for PD)
    assert per_stratum(rt, new, scene, seen) == per_stratum(rt, data, scene, seen)
    sr0, sr1 = rt.SceneRows(data, scene), rt.SceneRows(new, scene)
    scores = lambda sr, tid: sorted(r[4] for p in range(scene.n) for r in sr.of(p, tid))  # noqa: E731
    moved = 0
    for tid in scene.targets:
        assert scores(sr0, tid) == scores(sr1, tid)  # every row's score, somewhere
        moved += sum([r[4] for r in sr0.of(p, tid)] != [r[4] for r in sr1.of(p, tid)] for p in range(scene.n))
    assert moved > 100  # the order changed
    assert rt.shuffle_scene(data, scene, seed=3) == new  # seeded
    p0, p1 = rt.summarise(rt.scene_properties(data, scene)), rt.summarise(rt.scene_properties(new, scene))
    assert p1["recall_by_distance"] == p0["recall_by_distance"]
    assert (p1["fp_rate"], p1["fp_rate_in_view"]) == (p0["fp_rate"], p0["fp_rate_in_view"])
    # views independent given the stratum: each conditional at its independent value
    assert abs(p1["p_o_after_o"] - p1["p_o_after_o_indep"]) < 0.02
    assert abs(p1["p_o_after_miss"] - p1["p_o_after_miss_indep"]) < 0.005


def test_shuffled_true_rows_take_the_destination_frames_box(data, scene):
    rt = module("replay_transforms")
    new = rt.shuffle_scene(data, scene, seed=1)
    sr0, sr1 = rt.SceneRows(data, scene), rt.SceneRows(new, scene)
    for tid in scene.targets:
        before = sum(sr0.is_true(r, p, tid) for p in range(scene.n) for r in sr0.of(p, tid))
        after = sum(sr1.is_true(r, p, tid) for p in range(scene.n) for r in sr1.of(p, tid))
        assert after >= before  # a moved true box is still a true box where it lands


def test_sim_fp_keeps_the_true_detections_and_the_false_positive_rate(data, scene):
    rt = module("replay_transforms")
    new = rt.sim_fp_scene(data, scene, seed=0)
    sr0, sr1 = rt.SceneRows(data, scene), rt.SceneRows(new, scene)
    for tid in scene.targets:
        for p in range(scene.n):
            true0 = [r for r in sr0.of(p, tid) if sr0.is_true(r, p, tid)]
            assert [r for r in sr1.of(p, tid) if sr1.is_true(r, p, tid)][:len(true0)] == true0
    c0, c1 = rt.scene_properties(data, scene), rt.scene_properties(new, scene)
    for k in ("detected_out", "false_in"):  # frames with a false observation: binomial noise
        assert abs(c1[k] - c0[k]) < 3 * np.sqrt(c0[k]) + 3, k
    assert c1["true"] == c0["true"]
    rate0, pool0 = rt.false_rates(sr0, scene.targets[min(scene.targets)])
    _, pool1 = rt.false_rates(sr1, scene.targets[min(scene.targets)])
    assert set(pool1) <= set(pool0)  # the scores are the recorded false positives'
    assert rt.sim_fp_scene(data, scene, seed=0) == new


def test_the_script_evaluates_every_variant(exported, tmp_path, capsys):
    mod = module("replay_detections")
    out = tmp_path / "replay"
    assert mod.main(["--detections", str(exported), "--variants", "recorded,shuffled,sim-fp",
                     "--methods", "pomp,pomp-pd", "--max-episodes", "1", "--sims", "16", "-j", "1",
                     "--out", str(out), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert list(res["properties"]) == ["recorded", "shuffled", "sim-fp"]
    rows = {(r["variant"], r["method"]): r for r in res["results"]}
    assert set(rows) == {(v, m) for v in ("recorded", "shuffled", "sim-fp") for m in ("pomp", "pomp-pd")}
    assert all(r["n"] >= 1 for r in rows.values())
    assert "vs_reference" in rows[("shuffled", "pomp-pd")] and "vs_recorded" in rows[("sim-fp", "pomp")]
    assert (out / "variants" / "recorded" / f"{SCENE}.json").read_bytes() == (exported / f"{SCENE}.json").read_bytes()
    calib = json.loads((exported / f"{SCENE}.json").read_text())["calibration"]
    for v in ("shuffled", "sim-fp"):
        assert json.loads((out / "variants" / v / f"{SCENE}.json").read_text())["transform"]["variant"] == v
        assert (out / "variants" / v / calib).is_file()  # PD reads the same calibration
        assert (out / "eval" / v / "episodes.jsonl").is_file()
