"""PD's derived likelihood (issue 29): the units of ρ, recall in log-odds, the per-class
choice, wrong detections with the target in view, and the posterior mass at the exit."""
import json

import numpy as np
import pytest

import fakes
from avskit.detection.model import DetectionModel, class_model
from avskit.errors import OptionError
from avskit.formats.calibration import load_calibration
from avskit.interfaces import Detection, Observation
from avskit.registry import get_registry


def make_pd(scene, **opts):
    pd = get_registry().create("termination", "prob", {k: str(v) for k, v in opts.items()})
    pd.reset(scene, scene.targets[1], get_registry().create("detector", "gt"))
    return pd


def no_det(scene, pose):
    return Observation(pose, (), scene.L[pose])


def det_at(scene, pose, loc):
    return Observation(pose, (Detection((0, 0, 5, 5), 0.95, 1, tuple(scene.locations[loc]), loc),), scene.L[pose])


def calib(tmp_path, *, cls=None, name="c.json", **pooled):
    search = {"recall": 0.6, "fp_rate": 0.1, "sigma": 0.2, "precision": 0.5, "frames_in_view": 100,
              "frames_out_of_view": 100, **pooled}
    classes = {"1": {"f1": 0.5, **({"search": cls} if cls is not None else {})}}
    f = tmp_path / name
    f.write_text(json.dumps({"classes": classes, "mean": {"f1": 0.5}, "search": search}))
    return f


def dense_scene():
    """Locations 0.2 m apart: a 0.5 m neighbourhood holds up to 5 of them."""
    return fakes.make_grid_scene(width=8, spacing=0.2, fov_deg=120, max_range=2.0)


# --------------------------------------------------------------------------- 1. units of ρ
def test_a_repeat_spreads_rho_over_the_places_near_the_landing_place_in_view(tmp_path):
    scene = dense_scene()
    pose = int(np.argmax(scene.L.sum(axis=1)))
    fov = scene.L[pose]
    F = np.flatnonzero(fov)
    cal = calib(tmp_path, recall=0.5, fp_rate=0.05, fp_repeat={"radius": 0.5, "pairs": 10, "repeat": 0.4})
    pd = make_pd(scene, calibration=cal, confidence=1.0, in_view="product", repeats="sticky")
    m = int(F[np.argmax((pd.repeat_near[F] & fov).sum(axis=1))])  # the fullest neighbourhood in view
    pd.update(det_at(scene, pose, m))
    n_near = int((pd.repeat_near[m] & fov).sum())
    assert n_near == 5
    raw = pd._derived_likelihood(det_at(scene, pose, m))
    assert raw[~fov][0] == pytest.approx(0.4 / n_near)  # per landing location, not per neighbourhood
    # never below the independent f/|F|: with a tiny ρ the repeat is an ordinary false positive
    low = make_pd(scene, calibration=calib(tmp_path, recall=0.5, fp_rate=0.5, name="low.json",
                                           fp_repeat={"radius": 0.5, "pairs": 10, "repeat": 0.01}),
                  confidence=1.0, in_view="product", repeats="sticky")
    low.update(det_at(scene, pose, m))
    assert low._derived_likelihood(det_at(scene, pose, m))[~fov][0] == pytest.approx(0.5 / len(F))


# --------------------------------------------------------------------------- 2. no hard zeros
def test_recall_combines_class_and_distance_profile_in_log_odds():
    dm = DetectionModel(recall=0.95, fp_rate=0.0, sigma=0.1, source="t", pooled_recall=0.8,
                        recall_by_distance=((0.0, 1.0, 0.9), (1.0, float("inf"), 0.5)))
    r = dm.recall_at(np.array([0.5, 2.0]))
    logit = lambda p: np.log(p / (1 - p))  # noqa: E731
    assert r[0] < 1.0 and logit(r[0]) == pytest.approx(logit(0.95) + logit(0.9) - logit(0.8))
    assert logit(r[1]) == pytest.approx(logit(0.95) + logit(0.5) - logit(0.8))
    perfect = DetectionModel(recall=1.0, fp_rate=0.0, sigma=0.1, source="t")
    assert perfect.recall_at(np.zeros(3)).max() == pytest.approx(1 - 1e-4)


def test_a_miss_never_zeroes_a_place_of_a_high_recall_class(tiny_scene, tmp_path):
    bins = [{"min": 0.0, "max": None, "frames": 100, "recall": 0.9}]  # above the pooled mean 0.8
    cal = calib(tmp_path, recall=0.8, recall_by_distance=bins, cls={"recall": 0.95, "frames_in_view": 100,
                                                                      "fp_rate": 0.1, "frames_out_of_view": 100})
    pd = make_pd(tiny_scene, calibration=cal, deadline=0)
    for _ in range(3):
        pd.update(no_det(tiny_scene, 0))
    assert (pd.R > 0).all()
    assert pd.recall_in_view(no_det(tiny_scene, 0)).max() < 1.0


# --------------------------------------------------------------------------- 3. classes
def test_classes_pooled_class_and_shrunk(tiny_scene, tmp_path):
    cls = {"recall": 0.3, "frames_in_view": 30, "fp_rate": 0.02, "frames_out_of_view": 200,
           "fp_rate_in_view": 0.2}
    cal = calib(tmp_path, cls=cls, fp_rate_in_view=0.05)
    c = load_calibration(cal)
    pooled, own = class_model(c, 1, classes="pooled"), class_model(c, 1)  # "class" is the default
    assert (pooled.recall, pooled.fp_rate, pooled.fp_rate_in_view) == (0.6, 0.1, 0.05)
    assert (own.recall, own.fp_rate, own.fp_rate_in_view) == (0.3, 0.02, 0.2)
    shrunk = class_model(c, 1, classes="shrunk", shrink_frames=50)
    assert shrunk.recall == pytest.approx((30 * 0.3 + 50 * 0.6) / 80)
    assert shrunk.fp_rate == pytest.approx((200 * 0.02 + 50 * 0.1) / 250)
    assert shrunk.fp_rate_in_view == pytest.approx((30 * 0.2 + 50 * 0.05) / 80)
    for choice, want in (("pooled", 0.6), ("class", 0.3), ("shrunk", shrunk.recall)):
        assert make_pd(tiny_scene, calibration=cal, classes=choice).dm.recall == pytest.approx(want)
    with pytest.raises(OptionError, match="classes must be one of pooled, class, shrunk"):
        make_pd(tiny_scene, classes="mean")


# --------------------------------------------------------------------------- 4. in view
def test_measured_wrong_detections_in_view(tiny_scene, tmp_path):
    r, f, w = 0.6, 0.1, 0.05
    cal = calib(tmp_path, recall=r, fp_rate=f, fp_rate_in_view=w)
    pose = 0
    fov = tiny_scene.L[pose]
    F = np.flatnonzero(fov)
    pd = make_pd(tiny_scene, calibration=cal, confidence=1.0)  # in_view=measured, the default
    miss = pd._derived_likelihood(no_det(tiny_scene, pose))
    assert np.allclose(miss[fov], (1 - r - w) / (1 - f)) and np.all(miss[~fov] == 1.0)
    m = int(F[0])
    hit = pd._derived_likelihood(det_at(tiny_scene, pose, m))
    K = pd._kernel(m, fov)
    assert np.allclose(hit[fov], r * K[fov] + w / len(F)) and np.allclose(hit[~fov], f / len(F))
    product = make_pd(tiny_scene, calibration=cal, confidence=1.0, in_view="product")
    assert product.w is None
    assert np.allclose(product._derived_likelihood(no_det(tiny_scene, pose))[fov], 1 - r)
    assert make_pd(tiny_scene, calibration=calib(tmp_path, name="old.json")).w is None  # no w measured
    with pytest.raises(OptionError, match="in_view must be one of measured, product"):
        make_pd(tiny_scene, in_view="both")


def test_measured_keeps_gt_exact_and_the_lookalike_path_runs(tiny_scene, tmp_path):
    cal = calib(tmp_path, recall=0.97, fp_rate=0.0, sigma=0.0, fp_rate_in_view=0.0)
    pd = make_pd(tiny_scene, calibration=cal)
    m = int(np.flatnonzero(tiny_scene.L[0])[0])
    ex = pd.update(det_at(tiny_scene, 0, m))
    assert pd.R[m] == pytest.approx(1.0) and ex is not None and ex.location == m
    la = make_pd(tiny_scene, calibration=calib(tmp_path, name="la.json", fp_rate_in_view=0.05,
                                               fp_repeat={"radius": 0.5, "pairs": 10, "repeat": 0.3}),
                 repeats="lookalike", confidence=1.0)
    for obs in (det_at(tiny_scene, 0, m), no_det(tiny_scene, 3), det_at(tiny_scene, 0, m)):
        la.update(obs)
    assert np.isclose(la.R.sum(), 1.0) and la.R[m] == la.R.max()


# --------------------------------------------------------------------------- exit confidence
def test_every_exit_carries_its_posterior_mass(tiny_scene, tmp_path):
    cal = calib(tmp_path, recall=0.97, fp_rate=0.0, sigma=0.0)
    m = int(np.flatnonzero(tiny_scene.L[0])[0])
    pd = make_pd(tiny_scene, calibration=cal, confidence=0.99)
    ex = pd.update(det_at(tiny_scene, 0, m))
    assert ex.reason == "probability" and ex.confidence == pytest.approx((pd.near @ pd.R)[m]) and ex.confidence >= 0.99
    tau = make_pd(tiny_scene, calibration=calib(tmp_path, name="t.json", sigma=0.01), exit="tau", c=2)
    ex = tau.update(det_at(tiny_scene, 0, m))
    assert ex.confidence == pytest.approx(tau.R[ex.location])
    late = make_pd(tiny_scene, calibration=calib(tmp_path, name="d.json", recall=0.3), deadline=1)
    late.update(no_det(tiny_scene, 0))
    ex = late.update(no_det(tiny_scene, 0))
    assert ex.reason == "deadline" and ex.confidence == pytest.approx(late.near[ex.location] @ late.R)
    paper = make_pd(tiny_scene, model="paper", f1=0.8, c=2)
    ex = paper.update(det_at(tiny_scene, 0, m))
    assert ex is not None and ex.confidence == pytest.approx(paper.R[ex.location])
