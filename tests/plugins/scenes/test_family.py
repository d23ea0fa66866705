"""A benchmark scene's family ``<benchmark scene>-<seed>``: the benchmark scene's settings with
another generator seed (tuning scenes whose statistics are the benchmark's)."""
from __future__ import annotations


import pytest
from typer.testing import CliRunner

from avskit.cli import app
from avskit.errors import SceneError
from avskit_scenes.synthetic import source as synthetic
from avskit_scenes.synthetic.layout import layout_to_dict
from synthetic_cache import tiny_benchmark
from avskit_scenes.synthetic.source import BENCHMARK, BENCHMARK_IMAGE_SIZE, SyntheticSource, scene_key, scene_spec

TINY_BASE = "syn_tiny_1"


def test_a_family_name_is_its_benchmark_scene_with_another_seed():
    d, seed, params, number = scene_spec("syn_medium_1-7")
    assert (d, seed, number) == ("medium", 7, synthetic.FAMILY_NUMBER)
    assert params == dict(BENCHMARK["syn_medium_1"]["params"], frame_size=BENCHMARK_IMAGE_SIZE)
    assert number not in {b["number"] for b in BENCHMARK.values()}
    hard = scene_spec("syn_hard_3-11")
    assert hard[:2] == ("hard", 11) and hard[2]["room_cols"] == (2, 2)
    assert SyntheticSource().has_scene("syn_medium_1-7") and synthetic.is_avd_cached("syn_medium_1-7")


def test_a_family_scene_has_a_cache_key_of_its_own():
    keys = {scene_key(n) for n in ("syn_medium_1", "syn_medium_1-7", "syn_medium_1-8", "medium-7", "syn_medium_2-7")}
    assert len(keys) == 5


def test_the_benchmark_scenes_own_seed_is_refused():
    own = BENCHMARK["syn_medium_1"]["seed"]
    with pytest.raises(SceneError, match="own seed .*benchmark scene syn_medium_1 itself"):
        scene_spec(f"syn_medium_1-{own}")


def test_an_unknown_base_name_is_refused_with_a_close_match():
    with pytest.raises(SceneError, match="unknown benchmark scene 'syn_meduim_1'.*did you mean syn_medium_1-5"):
        scene_spec("syn_meduim_1-5")


def test_the_cli_refuses_a_bad_family_name_in_one_line():
    res = CliRunner().invoke(app, ["search", "--scene", "syn_easy_9-4", "--episodes", "1"])
    assert res.exit_code == 2, res.output
    assert "unknown benchmark scene 'syn_easy_9'" in res.output and "Traceback" not in res.output


@pytest.fixture(scope="module")
def tiny_family(tmp_path_factory):
    """A family scene of a tiny benchmark-style scene, generated into a private cache."""
    with tiny_benchmark(TINY_BASE, tmp_path_factory.mktemp("avskit-cache")):
        yield SyntheticSource().load(f"{TINY_BASE}-6")


def test_a_family_scene_is_generated_and_cached_in_avd_format(tiny_family):
    scene = tiny_family
    assert scene.name == f"{TINY_BASE}-6" and scene.n > 0 and len(scene.targets) > 0
    assert all(len(t.starts) for t in scene.targets.values())  # the protocol's target/start pairs
    assert scene.image_names[0].startswith(f"0{synthetic.FAMILY_NUMBER:03d}")
    sd = SyntheticSource().scene_dir(scene.name)
    assert (sd / "annotations.json").exists() and (sd.parent / f"{scene.name}.layout.json").exists()
    assert SyntheticSource()._cached(scene.name)
    base = synthetic.generate(TINY_BASE)
    assert layout_to_dict(scene.meta["layout"]) != layout_to_dict(base.meta["layout"])  # another seed, another apartment


def test_prune_cache_keeps_the_families_current_entries(tiny_family):
    root = SyntheticSource().scene_dir(tiny_family.name).parent.parent
    stale = root / f"avd-{synthetic.code_key()}-00000000" / tiny_family.name  # the settings changed since
    stale.mkdir(parents=True)
    gone = synthetic.prune_cache()
    assert stale.parent in gone and not stale.exists()
    assert SyntheticSource().scene_dir(tiny_family.name).parent not in gone
    assert (SyntheticSource().scene_dir(tiny_family.name) / "annotations.json").exists()


@pytest.mark.heavy
def test_a_benchmark_size_family_scene_is_like_its_benchmark_scene(tmp_path, monkeypatch):
    monkeypatch.setenv("AVSKIT_CACHE", str(tmp_path))
    SyntheticSource._memo.clear()
    try:
        scene = SyntheticSource().load("syn_easy_1-3")
    finally:
        SyntheticSource._memo.clear()
    n, k, _ = BENCHMARK["syn_easy_1"]["expect"]
    assert scene.image_names[0].startswith("0900") and "layout" in scene.meta
    assert 0.5 * k < scene.k < 2 * k and 0.3 * n < scene.n < 3 * n


def test_the_eval_help_names_the_families():
    from avskit.cli.eval import SCENES_HELP

    assert "syn_easy_1-7" in SCENES_HELP


def test_an_unknown_scene_names_the_families():
    import avskit

    with pytest.raises(avskit.errors.AvskitError, match="syn_easy_1-N"):
        avskit.load_scene("no_such_scene")
