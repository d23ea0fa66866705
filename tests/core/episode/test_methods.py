"""Method presets (the paper's rows) and component mixes (avskit.episode.methods)."""
from __future__ import annotations

import dataclasses

import pytest

from avskit.errors import AvskitError
from avskit.interfaces import PRESET_SLOTS
from avskit.episode.methods import DEFAULT_METHOD, PRESETS, MethodSpec, resolve_method

#: README's preset table: belief, termination, docking, planner
TABLE = {
    "pomp": ("standard", "detection", "visual", "pomcp"),
    "pomp-be": ("explore", "detection", "visual", "pomcp"),
    "pomp-pd": ("standard", "prob", "prob", "pomcp"),
    "pomp-be-pd": ("explore", "prob", "prob", "pomcp"),
    "random": ("standard", "detection", "visual", "random"),
    "pomp-da-pd": ("standard", "prob", "prob", "pomcp"),  # avskit's extension (preset options below)
    "frontier": ("explore", "prob", "prob", "frontier"),  # the --map unknown baseline (docs/method.md §3)
    "pomp-be-pd-literal": ("explore", "prob", "prob", "pomcp"),  # PD's F1 rule as printed (preset options)
    "avskit-pd": ("standard", "prob", "prob", "pomcp"),  # avskit's own PD additions (preset options)
}


def slots(spec: MethodSpec) -> tuple[str, ...]:
    return tuple(getattr(spec, s) for s in PRESET_SLOTS)


def test_presets_are_the_papers_rows():
    assert set(PRESETS) == set(TABLE)
    for name, row in TABLE.items():
        spec = resolve_method(name)
        assert spec.label == name and slots(spec) == row, name
    assert DEFAULT_METHOD == "pomp-be-pd" and resolve_method(DEFAULT_METHOD) is PRESETS["pomp-be-pd"]
    assert set(PRESET_SLOTS) == {f.name for f in dataclasses.fields(MethodSpec)} - {"label", "options"}
    # the paper's rows: the components' defaults only
    assert all(not PRESETS[m].options for m in TABLE if m not in ("pomp-da-pd", "pomp-be-pd-literal", "avskit-pd"))
    assert PRESETS["pomp-be-pd-literal"].preset_options() == {"termination": {"model": "paper", "deadline": "0"}}


def test_the_detector_aware_preset_sets_its_options_and_the_user_wins():
    from avskit.api import build_components

    da = PRESETS["pomp-da-pd"]
    assert da.preset_options() == {"planner": {"observation": "calibrated"}, "belief": {"particles": "posterior"},
                                   "termination": {"repeats": "lookalike", "scores": "true", "classes": "class"}}
    _, comps = build_components("pomp-da-pd")
    assert comps.planner.options.observation == "calibrated" and comps.belief.options.particles == "posterior"
    assert comps.termination.options.repeats == "lookalike"
    _, comps = build_components("pomp-da-pd", options={"termination": {"repeats": "sticky"}})
    assert comps.termination.options.repeats == "sticky" and comps.planner.options.observation == "calibrated"
    # replacing a slot's component drops the preset's options for that slot
    swapped = da.with_overrides(belief="explore")
    assert "belief" not in swapped.preset_options() and swapped.label == "explore+prob+prob"


def test_a_mix_of_three_uses_pomcp_and_of_four_names_the_planner():
    spec = resolve_method("explore+prob+visual")
    assert slots(spec) == ("explore", "prob", "visual", "pomcp") and spec.label == "explore+prob+visual"
    spec = resolve_method("standard+detection+prob+random")
    assert slots(spec) == ("standard", "detection", "prob", "random")
    assert spec.label == "standard+detection+prob+random"
    # a four-part mix with the default planner is labelled like the three-part one
    assert resolve_method("explore+prob+visual+pomcp").label == "explore+prob+visual"


def test_overrides_relabel_only_when_something_changes():
    pomp = resolve_method("pomp")
    assert pomp.with_overrides() is pomp
    assert pomp.with_overrides(belief="standard", planner=None) is pomp  # the same components: still "pomp"
    mixed = pomp.with_overrides(termination="prob")
    assert slots(mixed) == ("standard", "prob", "visual", "pomcp") and mixed.label == "standard+prob+visual"
    walk = resolve_method("pomp-be-pd").with_overrides(planner="random")
    assert walk.label == "explore+prob+prob+random"
    assert PRESETS["pomp"].termination == "detection"  # presets are not changed by overrides


@pytest.mark.parametrize("name", ["pomp-xx", "POMP", "", "explore", "explore+prob", "a++c", "+b+c",
                                  "a+b+c+d+e", "explore+prob+visual+"])
def test_bad_names_are_one_line_errors_naming_the_presets(name):
    with pytest.raises(AvskitError) as e:
        resolve_method(name)
    msg = str(e.value)
    assert msg.startswith(f"unknown method {name!r}") and "\n" not in msg
    assert all(p in msg for p in PRESETS) and "belief+termination+docking[+planner]" in msg


@pytest.mark.parametrize("preset", ["pomp-pd", "pomp-be-pd"])
def test_the_papers_pd_presets_run_the_plain_reading(preset):
    """docs/method.md §1: the derived per-view likelihood, independent views, pooled
    calibration, no score weighting, the posterior-mass exit; the 150-move deadline is the
    one addition the factorial kept (docs/reproduction.md)."""
    from avskit.api import build_components

    _, comps = build_components(preset)
    o = comps.termination.options
    assert (o.model, o.repeats, o.scores, o.classes, o.exit or "posterior", o.deadline, o.revisits) == \
        ("derived", "independent", False, "pooled", "posterior", 150, "count")
    _, own = build_components("avskit-pd")
    assert (own.termination.options.scores, own.termination.options.repeats, own.termination.options.classes) == \
        (True, "sticky", "shrunk")
