"""The Ray executor gives the same episodes as the in-process one (local Ray instance)."""
from __future__ import annotations

import pytest

ray = pytest.importorskip("ray", reason="ray is not installed (optional extra avskit[ray])")

try:
    import test_evaluation as fx
except ImportError:  # tests as a package
    from tests import test_evaluation as fx

_plugin_registered = fx._plugin_registered  # the fakes, registered for each test


def test_ray_local_matches_inprocess(tmp_path):
    from avskit.evaluation import run_eval

    cfg = fx.config(max_episodes=3)
    ref = run_eval(cfg, tmp_path / "ref", workers=1, progress=False)
    res = run_eval(cfg, tmp_path / "ray", workers=2, ray_address="local", progress=False)
    assert res.done == ref.done == ref.total
    assert fx.sorted_lines(tmp_path / "ray" / "episodes.jsonl") == fx.sorted_lines(tmp_path / "ref" / "episodes.jsonl")
    import json

    run = json.loads((tmp_path / "ray" / "run.json").read_text())["runs"][-1]
    assert run["backend"] == "ray" and run["status"] == "finished"
    assert not ray.is_initialized()  # the instance we started is shut down
