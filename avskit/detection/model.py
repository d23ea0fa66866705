"""PD's model of a detector (docs/method.md): the per-class detection model read from a
calibration file, the look-alike model, and what a planner that plans for the detector
reads at a decision. The calibration file itself is :mod:`avskit.formats.calibration`."""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

from avskit.errors import DatasetError
from avskit.formats.calibration import (DEFAULT_LOOKALIKE_RATE, MIN_CLASS_FRAMES, REPEAT_RADIUS, Calibration,
                                        load_calibration, score_ratios)

__all__ = ["DetectionModel", "GENERIC_MODEL", "DEFAULT_LOOKALIKE_RATE", "REPEAT_RADIUS", "class_model",
           "detection_model", "detector_calibration_path", "LookalikeModel", "DetectorBelief", "location_sq_dists"]


@dataclass(frozen=True)
class DetectionModel:
    """What PD needs to know of a detector for one class (docs/method.md §1; plugins' ``prob``).

    ``recall`` r = P(o = 1, true box | target in view); ``fp_rate`` f = P(o = 1 | target
    not in view) per frame; ``sigma`` the per-axis spread (m) of a true positive's map
    point; ``recall_by_distance`` pooled (min, max, recall) bins, a profile combined with
    the class's recall in log-odds (:meth:`recall_at`); ``repeat`` ρ = P(a false positive
    lands again anywhere within :data:`REPEAT_RADIUS` of a place that fired before | that
    place in view) — a per-neighbourhood probability, not one location's — None if never
    measured; ``fp_rate_in_view`` w = P(o = 1 with a wrong box | target in view) per frame,
    None if the calibration does not have it.
    """

    recall: float
    fp_rate: float
    sigma: float
    source: str
    recall_by_distance: tuple[tuple[float, float, float], ...] = ()
    repeat: float | None = None
    pooled_recall: float | None = None
    #: (min, max, P(score bin | true positive) / P(score bin | false positive)) per bin
    score_ratios: tuple[tuple[float, float, float], ...] = ()
    fp_rate_in_view: float | None = None

    def score_ratio(self, score: float) -> float:
        """P(score | true) / P(score | false) of a detection's score (1 if not calibrated)."""
        for lo, hi, ratio in self.score_ratios:
            if lo <= score < hi or (hi >= 1.0 and score >= lo):
                return ratio
        return 1.0

    def recall_at(self, distance):
        """Recall at each distance (m): the class recall and the pooled distance profile
        combined in log-odds, logit r = logit r_class + logit r_bin − logit r_pooled, so
        that it never reaches 0 or 1 (a miss never rules a place out); clipped to
        [:data:`MIN_RECALL`, 1 − :data:`MIN_RECALL`]."""
        import numpy as np

        base, bins = self._recalls
        d = np.asarray(distance, dtype=float)
        out = np.full(d.shape, base)
        for lo, hi, r in bins:
            out[(d >= lo) & (d < hi)] = r
        return out

    @cached_property
    def _recalls(self) -> tuple[float, tuple[tuple[float, float, float], ...]]:
        """(the class recall, (min, max, recall) per distance bin), each already combined and
        clipped (computed once: :meth:`recall_at` runs at every step)."""
        base = _logit(self.recall)
        if not self.recall_by_distance or not self.pooled_recall:
            return _expit(base), ()
        shift = base - _logit(self.pooled_recall)
        return _expit(base), tuple((lo, hi, _expit(_logit(r) + shift)) for lo, hi, r in self.recall_by_distance)


#: recall is kept in [MIN_RECALL, 1 − MIN_RECALL]: no observation is certain
MIN_RECALL = 1e-4
#: ``class_model``'s choices of per-class values (``prob``'s ``classes`` option)
CLASS_CHOICES = ("pooled", "class", "shrunk")


def _logit(p: float) -> float:
    p = min(max(float(p), MIN_RECALL), 1.0 - MIN_RECALL)
    return math.log(p / (1.0 - p))


def _expit(x: float) -> float:
    return min(max(1.0 / (1.0 + math.exp(-x)), MIN_RECALL), 1.0 - MIN_RECALL)


def class_model(calibration: Calibration, instance_id: int, *, classes: str = "class",
                shrink_frames: float = 50.0) -> DetectionModel:
    """The class's detection model. ``classes``: ``pooled`` (every class gets the pooled r,
    f and w), ``class`` (the class's own value where it has ≥ ``MIN_CLASS_FRAMES`` frames
    of that kind, else the pooled one) or ``shrunk`` ((n x_class + n0 x_pooled) / (n + n0),
    n the class's frames in view for r and w, out of view for f; n0 = ``shrink_frames``)."""
    if classes not in CLASS_CHOICES:
        raise ValueError(f"classes must be one of {', '.join(CLASS_CHOICES)}, got {classes!r}")
    if calibration.pooled is None:
        raise DatasetError(f"calibration file {calibration.path} has no search statistics (it was written by an "
                           "older avskit): re-run `avskit detectors calibrate`, or use "
                           "--termination-opt model=paper")
    pooled, c = calibration.pooled, calibration.classes.get(int(instance_id)) or {}

    def pick(key: str, frames: str):
        x, xp, n = c.get(key), pooled.get(key), c.get(frames) or 0
        if classes == "pooled" or x is None:
            return xp
        if xp is None or (classes == "class" and n >= MIN_CLASS_FRAMES):
            return x
        if classes == "class" or n + shrink_frames <= 0:
            return xp
        return (n * x + shrink_frames * xp) / (n + shrink_frames)

    bins = tuple((b["min"], float("inf") if b["max"] is None else b["max"], b["recall"])
                 for b in pooled.get("recall_by_distance", ()) if b.get("recall") is not None
                 and b.get("frames", 0) >= MIN_CLASS_FRAMES)
    rep = (pooled.get("fp_repeat") or {}).get("repeat")
    return DetectionModel(recall=pick("recall", "frames_in_view"), fp_rate=pick("fp_rate", "frames_out_of_view"),
                          sigma=pooled.get("sigma") or 0.0, source=calibration.path, recall_by_distance=bins,
                          repeat=rep, pooled_recall=pooled["recall"], score_ratios=score_ratios(pooled.get("score_bins")),
                          fp_rate_in_view=pick("fp_rate_in_view", "frames_in_view"))


#: used when the detector has no calibration and none is given (a weak, honest default)
GENERIC_MODEL = DetectionModel(recall=0.5, fp_rate=0.05, sigma=0.3, source="avskit generic default")


def detector_calibration_path(detector) -> str | None:
    """The calibration file the detector ships for its current options, if any."""
    fn = getattr(detector, "default_calibration", None)
    if fn is None:
        return None
    path = fn()
    return str(path) if path else None


def detection_model(target, detector, calibration: str | None = None, **choices) -> DetectionModel:
    """The target class's model: from ``calibration``, else the detector's own file, else
    :data:`GENERIC_MODEL`; ``choices``: :func:`class_model`'s ``classes`` and ``shrink_frames``."""
    path = calibration or detector_calibration_path(detector)
    if not path:
        return GENERIC_MODEL
    return class_model(load_calibration(path), target.instance_id, **choices)


@dataclass(frozen=True)
class LookalikeModel:
    """The look-alike model of docs/method.md §2: a place is a look-alike with prior ``pi``
    and then fires (a detection lands within :data:`REPEAT_RADIUS`) with ``q`` whenever in
    view, else it fires with the background rate ``b``."""

    q: float
    b: float
    pi: float

    @classmethod
    def for_scene(cls, dm: DetectionModel, L, near_counts, background: float) -> "LookalikeModel":
        """q = the calibration's repeat rate ρ; π q + (1 − π) b = u, the per-place fire
        rate away from the target (u = f · n̄ / |F̄|: f per frame, n̄ the mean number of
        places within the radius, |F̄| the mean number in view); b = ``background`` × u.
        ``L`` (n, k) visibility, ``near_counts`` (k,) places within the radius of each."""
        import numpy as np

        views = np.asarray(L).sum(axis=1)
        mean_view = float(views[views > 0].mean()) if (views > 0).any() else 1.0
        mean_near = float(np.mean(near_counts))
        u = min(0.5, dm.fp_rate * mean_near / max(mean_view, 1.0))
        q = float(np.clip(dm.repeat if dm.repeat is not None else DEFAULT_LOOKALIKE_RATE, 1e-6, 1 - 1e-6))
        b = max(background * u, 1e-9)
        pi = float(np.clip((u - b) / max(q - b, 1e-9), 1e-6, 0.5))
        return cls(q=q, b=b, pi=pi)


@dataclass(frozen=True)
class DetectorBelief:
    """What a planner that plans for the detector reads at a decision (docs/method.md §2):
    the detection model, the look-alike model, the posterior over the k locations (None:
    the search ends at the first detection), the per-place log evidence under the two
    types (Σ log q or log(1 − q), Σ log b or log(1 − b) over the views so far), the places
    where detections landed, the exit threshold on posterior mass (None: first
    detection), the moves left before a deadline exit at the most probable place (None:
    no deadline), and whether a view from a pose already observed counts as evidence
    (``skip_revisits``: PD's ``revisits=skip``, it does not)."""

    model: DetectionModel
    lookalike: LookalikeModel
    posterior: object  # (k,) float array or None
    log_la: object  # (k,) float array
    log_bg: object  # (k,) float array
    fired: object  # (m,) int array of location indices
    confidence: float | None
    deadline_steps: int | None = None
    skip_revisits: bool = False


_D2_MEMO: dict = {}


def location_sq_dists(xy):
    """(k, k) squared distances between locations, memoised per locations array (PD reads
    them at every step of an episode)."""
    key = id(xy)
    hit = _D2_MEMO.get(key)
    if hit is not None and hit[0] is xy:
        return hit[1]
    import numpy as np

    diff = xy[:, None, :] - xy[None, :, :]
    d2 = np.einsum("ijk,ijk->ij", diff, diff)
    if len(_D2_MEMO) > 16:
        _D2_MEMO.clear()
    _D2_MEMO[key] = (xy, d2)
    return d2
