import json

import numpy as np
import pytest

from avskit.errors import DatasetError
from avskit.interfaces import Detection, Observation
from avskit.registry import get_registry


def make_pd(scene, **opts):
    pd = get_registry().create("termination", "prob", {k: str(v) for k, v in opts.items()})
    det = get_registry().create("detector", "gt")
    pd.reset(scene, scene.targets[1], det)
    return pd


def no_det(scene, pose):
    return Observation(pose, (), scene.L[pose])


def det_at(scene, pose, loc):
    p = tuple(scene.locations[loc])
    return Observation(pose, (Detection((0, 0, 5, 5), 0.95, 1, p, loc),), scene.L[pose])


def test_R_stays_a_distribution_and_moves_the_right_way(tiny_scene):
    pd = make_pd(tiny_scene, f1=0.7)
    fov = tiny_scene.L[0]
    assert fov.any() and (~fov).any()
    R0 = pd.R.copy()
    assert pd.update(no_det(tiny_scene, 0)) is None
    assert np.isclose(pd.R.sum(), 1.0) and (pd.R > 0).all()
    # not detected: probabilities in the FOV fall, outside rise (d_in = 1 − F1 < d_out = 1)
    assert (pd.R[fov] < R0[fov]).all() and (pd.R[~fov] > R0[~fov]).all()
    # exact value of Eq. 1 with D normalised
    d = np.where(fov, 0.3, 1.0)
    expected = R0 * d / (R0 * d).sum()
    assert np.allclose(pd.R, expected)


@pytest.mark.parametrize("f1", [0.1, 0.31, 0.5, 0.9])
def test_a_miss_never_makes_the_view_more_likely(tiny_scene, f1):
    # with the paper's d_out = F1, a detector with F1 < 0.5 pushed belief *into* the view
    # at every step without a detection, until PD exited there with nothing detected
    pd = make_pd(tiny_scene, f1=f1, c=1000)
    fov = tiny_scene.L[0]
    R0 = pd.R.copy()
    for _ in range(5):
        assert pd.update(no_det(tiny_scene, 0)) is None
    assert (pd.R[fov] < R0[fov]).all() and (pd.R[~fov] > R0[~fov]).all()


def test_detection_raises_probability_near_the_detection(tiny_scene):
    pd = make_pd(tiny_scene, f1=0.7, c=100)  # high threshold: no exit, just the update
    pose = 0
    loc = int(np.flatnonzero(tiny_scene.L[pose])[0])
    before = pd.R.copy()
    assert pd.update(det_at(tiny_scene, pose, loc)) is None
    assert np.isclose(pd.R.sum(), 1.0)
    assert pd.R[loc] > before[loc]
    assert pd.R[loc] == pd.R[tiny_scene.L[pose]].max()
    assert (pd.R[~tiny_scene.L[pose]] < before[~tiny_scene.L[pose]]).all()


def test_exit_when_a_location_in_view_reaches_tau(tiny_scene):
    pd = make_pd(tiny_scene, f1=0.7, c=2)
    assert pd.tau == pytest.approx(2 / tiny_scene.k)
    pose = 0
    loc = int(np.flatnonzero(tiny_scene.L[pose])[0])
    ex = None
    for _ in range(5):
        ex = pd.update(det_at(tiny_scene, pose, loc))
        if ex:
            break
    assert ex is not None and ex.location == loc and ex.reason == "probability"
    assert pd.R[loc] >= pd.tau


def test_floor_means_no_permanent_zero(tiny_scene):
    pd = make_pd(tiny_scene, f1=1.0)  # perfect detector: d_in = ε, never 0
    for _ in range(20):
        pd.update(no_det(tiny_scene, 0))
    assert (pd.R > 0).all() and np.isfinite(pd.R).all()


def test_f1_from_calibration_file(tiny_scene, tmp_path):
    f = tmp_path / "calib.json"
    f.write_text(json.dumps({"classes": {"1": {"f1": 0.42}}, "mean": {"f1": 0.6}}))
    pd = make_pd(tiny_scene, calibration=f)
    assert pd.f1 == pytest.approx(0.42)
    assert pd.describe()["f1_source"] == str(f)
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(DatasetError, match="bad.json"):
        make_pd(tiny_scene, calibration=bad)


def test_detection_termination_exits_at_first_detection(tiny_scene):
    t = get_registry().create("termination", "detection")
    t.reset(tiny_scene, tiny_scene.targets[1], None)
    assert t.update(no_det(tiny_scene, 0)) is None
    ex = t.update(det_at(tiny_scene, 0, 2))
    assert ex.location == 2 and ex.reason == "detection"
