"""The posterior mass at the exit (``Exit.confidence``) in the episode record
(``exit_confidence``), its JSON, and ``avskit report`` on records with and without it."""
import json

import pytest
from typer.testing import CliRunner

import fakes as fx
from avskit.api import build_components, load_scene
from avskit.episode.checks import check_exit
from avskit.episode.runner import EpisodeRecord, run_episode
from avskit.errors import ComponentError
from avskit.formats import records
from avskit.formats.records import EPISODES_FILE, check_record, record_line
from avskit.interfaces import Exit


@pytest.fixture(scope="module")
def easy():
    return load_scene("easy")


def episode(scene, method):
    _, comps = build_components(method, detector="sim")
    return run_episode(scene, sorted(scene.targets)[0], 0, comps, seed=3, method=method), comps


def test_a_pd_record_carries_the_mass_at_its_exit_and_others_are_unchanged(easy, tmp_path):
    rec, comps = episode(easy, "pomp-be-pd")
    assert rec.exit_reason == "termination" and rec.exit_confidence is not None
    assert 1.0 >= rec.exit_confidence >= comps.termination.options.confidence  # a probability exit
    line = json.loads(record_line(rec))
    assert line == rec.to_json() and line["exit_confidence"] == rec.exit_confidence
    assert check_record(line) is None and EpisodeRecord.from_json(line).exit_confidence == rec.exit_confidence
    old, _ = episode(easy, "pomp")  # the first-detection exit keeps no posterior
    old_line = json.loads(record_line(old))
    assert old.exit_confidence is None and "exit_confidence" not in old_line and old_line == old.to_json()
    assert records._FAST_OK is True  # the fast path leaves the None fields out as to_json() does
    out = tmp_path / "r"
    out.mkdir()
    (out / EPISODES_FILE).write_text(json.dumps(old_line) + "\n" + json.dumps(line) + "\n")
    r = CliRunner().invoke(fx.cli_app(), ["report", str(out)])
    assert r.exit_code == 0, r.output
    assert "pomp-be-pd" in (out / "summary.md").read_text()


def test_an_exit_confidence_outside_0_1_is_the_termination_rules_error(tiny_scene):
    assert check_exit(None, Exit(0, (0.0, 0.0), "x", 0.5), tiny_scene).confidence == 0.5
    with pytest.raises(ComponentError, match="confidence"):
        check_exit(None, Exit(0, (0.0, 0.0), "x", 1.5), tiny_scene)
