"""The synthetic scene cache heals itself: damaged entries are regenerated, temporaries of
killed generations removed. Uses a tiny benchmark-style scene (written in AVD format, as
the real benchmark scenes are) in a private cache folder.
"""
from __future__ import annotations

import json
import os
import time

import pytest

from avskit_scenes.synthetic.layout import layout_to_dict
from avskit_scenes.synthetic.source import SyntheticSource
from synthetic_cache import tiny_benchmark

NAME = "syn_tiny_1"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny scene generated once into a private cache: (its folder, its layout as a dict)."""
    with tiny_benchmark(NAME, tmp_path_factory.mktemp("avskit-cache")):
        scene = SyntheticSource().load(NAME)
        yield SyntheticSource().scene_dir(NAME), layout_to_dict(scene.meta["layout"])


def _reload():
    SyntheticSource._memo.clear()
    return SyntheticSource().load(NAME)


def test_garbled_layout_file_is_regenerated(tiny, capfd):
    sd, layout = tiny
    lay = sd.parent / f"{NAME}.layout.json"
    lay.write_bytes(b'{"rooms": [[0.0, 0.0, 3.\x00\xff')  # truncated + binary
    scene = _reload()
    assert "cached layout" in capfd.readouterr().err
    assert layout_to_dict(scene.meta["layout"]) == layout
    assert json.loads(lay.read_text()) == layout  # the file is whole again


def test_temporaries_of_killed_generations_are_removed(tiny):
    sd, _ = tiny
    stale = sd.parent / f".{NAME}.tmp-killed"
    (stale / "jpg_rgb").mkdir(parents=True)
    (stale / "jpg_rgb" / "000001.jpg").write_bytes(b"x" * 1000)
    hour_ago = time.time() - 3600
    for p in (stale / "jpg_rgb", stale):
        os.utime(p, (hour_ago, hour_ago))
    live = sd.parent / f".{NAME}.tmp-writing"  # still being written (by an older avskit?)
    (live / "jpg_rgb").mkdir(parents=True)
    _reload()
    assert not stale.exists()
    assert live.exists()


def test_damaged_cached_scene_is_regenerated(tiny, capfd):
    sd, _ = tiny
    ann = sd / "annotations.json"
    good = ann.read_text()
    ann.write_text(good[: len(good) // 3])  # a truncated cache file
    scene = _reload()
    assert "cached scene" in capfd.readouterr().err
    assert scene.name == NAME and len(scene.targets) > 0
    assert json.loads(ann.read_text()) == json.loads(good)
    assert not list(sd.parent.glob(f".{NAME}.damaged-*"))
