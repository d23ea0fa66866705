"""Detector calibration files: per-class TP/FP/FN, precision, recall, F1 (docs/design.md §4, PD).

``avskit detectors calibrate`` writes one; the ``prob`` termination reads F1 from it.
Schema (JSON)::

    {"detector": "sim", "detector_options": {...}, "scenes": [...],
     "iou_threshold": 0.5, "score_threshold": 0.9,
     "classes": {"5": {"name": "...", "tp": 10, "fp": 2, "fn": 3,
                       "precision": 0.83, "recall": 0.77, "f1": 0.8}, ...},
     "mean": {"precision": ..., "recall": ..., "f1": ...},
     "pooled": {"tp": ..., "fp": ..., "fn": ..., "precision": ..., "recall": ..., "f1": ...}}

"mean" is the unweighted mean over the classes that have any TP/FP/FN; "pooled" sums the
counts over classes. Each class also records "frames" (how many frames were run).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from avskit.errors import DatasetError

#: F1 used by PD when neither a calibration file nor the detector gives one: the order of
#: magnitude TDID reaches on AVD at score ≥ 0.9 (its paper reports mAP@0.5 ≈ 0.34).
DEFAULT_F1 = 0.5

#: calibration file format marker and version (version 2 adds the "search" statistics)
FORMAT = "avskit-calibration"
VERSION = 2


@dataclass(frozen=True)
class F1Table:
    """Per-class F1 with a fallback; ``source`` is recorded in results."""

    per_class: dict[int, float]
    mean: float | None
    source: str

    def f1(self, instance_id: int, default: float = DEFAULT_F1) -> float:
        if instance_id in self.per_class:
            return self.per_class[instance_id]
        return self.mean if self.mean is not None else default


def prf(tp: int, fp: int, fn: int) -> tuple[float, float, float]:
    """Precision, recall, F1 (paper §3.3.2); 0 where undefined."""
    p = tp / (tp + fp) if tp + fp else 0.0
    r = tp / (tp + fn) if tp + fn else 0.0
    f = 2 * p * r / (p + r) if p + r else 0.0
    return p, r, f


def load_f1_table(path: str | Path) -> F1Table:
    """Per-class F1 of a calibration file (:func:`load_calibration` validates it)."""
    return load_calibration(path).f1_table


#: a class with fewer in-view frames than this uses the pooled recall (too few to estimate)
MIN_CLASS_FRAMES = 20


def _finite_unit(value, path, field: str, *, upper: float | None = 1.0) -> float:
    """A float in [0, upper] (finite), else a one-line :class:`DatasetError`."""
    import math

    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DatasetError(f"calibration file {path}: {field} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (upper is not None and v > upper):
        bound = f"[0, {upper:g}]" if upper is not None else "≥ 0"
        raise DatasetError(f"calibration file {path}: {field} must be finite and in {bound}, got {value!r}")
    return v


@dataclass(frozen=True)
class DetectionModel:
    """What PD needs to know of a detector for one class (docs/design.md §4; plugins' ``prob``).

    ``recall`` r = P(o = 1, true box | target in view); ``fp_rate`` f = P(o = 1 | target
    not in view) per frame; ``sigma`` the per-axis spread (m) of a true positive's map
    point; ``recall_by_distance`` pooled (min, max, recall) bins, used as a profile
    scaled to the class's recall; ``repeat`` ρ = P(a false positive again near the same
    place | it fired there before and the place is in view), None if never measured.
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

    def score_ratio(self, score: float) -> float:
        """P(score | true) / P(score | false) of a detection's score (1 if not calibrated)."""
        for lo, hi, ratio in self.score_ratios:
            if lo <= score < hi or (hi >= 1.0 and score >= lo):
                return ratio
        return 1.0

    def recall_at(self, distance):
        """Recall at each distance (m): the class recall times the pooled distance profile."""
        import numpy as np

        d = np.asarray(distance, dtype=float)
        if not self.recall_by_distance or not self.pooled_recall:
            return np.full(d.shape, self.recall)
        out = np.full(d.shape, self.recall)
        for lo, hi, r in self.recall_by_distance:
            sel = (d >= lo) & (d < hi)
            out[sel] = self.recall * r / self.pooled_recall
        return np.clip(out, 0.0, 1.0)


@dataclass(frozen=True)
class Calibration:
    """A validated calibration file: F1 per class (paper rule) and PD's detection model."""

    path: str
    f1_table: F1Table
    classes: dict[int, dict]  # per-class "search" statistics (may be empty: version-1 files)
    pooled: dict | None  # pooled "search" statistics
    detector: str | None = None  # the detector it was measured for

    def model(self, instance_id: int) -> DetectionModel:
        """The class's detection model (pooled values where the class has too few frames)."""
        if self.pooled is None:
            raise DatasetError(f"calibration file {self.path} has no search statistics (it was written by an "
                               "older avskit): re-run `avskit detectors calibrate`, or use "
                               "--termination-opt model=paper")
        pooled, c = self.pooled, self.classes.get(int(instance_id))
        recall = pooled["recall"]
        fp_rate = pooled["fp_rate"]
        if c is not None:
            if (c.get("frames_in_view") or 0) >= MIN_CLASS_FRAMES and c.get("recall") is not None:
                recall = c["recall"]
            if (c.get("frames_out_of_view") or 0) >= MIN_CLASS_FRAMES and c.get("fp_rate") is not None:
                fp_rate = c["fp_rate"]
        bins = tuple((b["min"], float("inf") if b["max"] is None else b["max"], b["recall"])
                     for b in pooled.get("recall_by_distance", ()) if b.get("recall") is not None
                     and b.get("frames", 0) >= MIN_CLASS_FRAMES)
        rep = (pooled.get("fp_repeat") or {}).get("repeat")
        return DetectionModel(recall=recall, fp_rate=fp_rate, sigma=pooled.get("sigma") or 0.0,
                              source=self.path, recall_by_distance=bins, repeat=rep,
                              pooled_recall=pooled["recall"], score_ratios=score_ratios(pooled.get("score_bins")))


def score_ratios(score_bins) -> tuple[tuple[float, float, float], ...]:
    """Likelihood ratios P(bin | TP) / P(bin | FP) from a score histogram, with add-one
    smoothing (a bin without false positives is strong evidence, not infinite); () when
    there are no false positives at all (nothing to tell apart, e.g. ``gt``)."""
    if not score_bins:
        return ()
    tp = sum(b["tp"] for b in score_bins)
    fp = sum(b["fp"] for b in score_bins)
    if tp == 0 or fp == 0:
        return ()
    nb = len(score_bins)
    return tuple((float(b["min"]), float(b["max"]),
                  ((b["tp"] + 1) / (tp + nb)) / ((b["fp"] + 1) / (fp + nb))) for b in score_bins)


def _check_search(stats: dict, path, where: str) -> dict:
    """Validate one "search" block (values in [0, 1], σ ≥ 0)."""
    if not isinstance(stats, dict):
        raise DatasetError(f"calibration file {path}: {where} must be an object")
    out = dict(stats)
    for key in ("recall", "fp_rate", "fp_rate_in_view", "precision"):
        if out.get(key) is not None:
            out[key] = _finite_unit(out[key], path, f"{where}.{key}")
    if out.get("sigma") is not None:
        out["sigma"] = _finite_unit(out["sigma"], path, f"{where}.sigma", upper=None)
    for i, b in enumerate(out.get("recall_by_distance") or []):
        if b.get("recall") is not None:
            _finite_unit(b["recall"], path, f"{where}.recall_by_distance[{i}].recall")
    rep = (out.get("fp_repeat") or {}).get("repeat")
    if rep is not None:
        _finite_unit(rep, path, f"{where}.fp_repeat.repeat")
    for i, b in enumerate(out.get("score_bins") or []):
        for key in ("tp", "fp"):
            v = b.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or v < 0:
                raise DatasetError(f"calibration file {path}: {where}.score_bins[{i}].{key} must be a count, got {v!r}")
    return out


def load_calibration(path: str | Path) -> Calibration:
    """Read and validate a calibration file; one-line :class:`DatasetError` naming the file
    and the field when it is missing, not JSON, or holds a value that is not a finite
    number in its range."""
    from avskit.runtime.fileio import read_json

    path = Path(path)
    data = read_json(path, "calibration file")
    if not isinstance(data, dict) or not isinstance(data.get("classes"), dict):
        raise DatasetError(f"calibration file {path}: expected an object with 'classes' (from `avskit detectors calibrate`)")
    if data.get("format", FORMAT) != FORMAT:
        raise DatasetError(f"calibration file {path}: format {data.get('format')!r} is not {FORMAT!r}")
    version = data.get("version", 1)
    if not isinstance(version, int) or isinstance(version, bool) or not 1 <= version <= VERSION:
        raise DatasetError(f"calibration file {path}: version {version!r} is not one this avskit reads "
                           f"(1..{VERSION}); it was written by a newer avskit, or is not a calibration")
    per_f1: dict[int, float] = {}
    search: dict[int, dict] = {}
    for key, v in data["classes"].items():
        try:
            cid = int(key)
        except ValueError:
            raise DatasetError(f"calibration file {path}: class key {key!r} is not an instance id") from None
        if not isinstance(v, dict) or "f1" not in v:
            raise DatasetError(f"calibration file {path}: classes.{key} needs 'f1'")
        per_f1[cid] = _finite_unit(v["f1"], path, f"classes.{key}.f1")
        for m in ("precision", "recall"):
            if m in v:
                _finite_unit(v[m], path, f"classes.{key}.{m}")
        if "search" in v:
            search[cid] = _check_search(v["search"], path, f"classes.{key}.search")
    mean = data.get("mean", {})
    mean_f1 = mean.get("f1") if isinstance(mean, dict) else None
    if mean_f1 is not None:
        mean_f1 = _finite_unit(mean_f1, path, "mean.f1")
    pooled = None
    if "search" in data:
        pooled = _check_search(data["search"], path, "search")
        for key in ("recall", "fp_rate"):
            if pooled.get(key) is None:
                raise DatasetError(f"calibration file {path}: search.{key} is missing (no frames of that kind)")
    detector = data.get("detector")
    return Calibration(str(path), F1Table(per_f1, mean_f1, str(path)), search, pooled,
                       detector if isinstance(detector, str) else None)

#: radius (m) within which a later false positive counts as the same look-alike (the file's
#: "repeats" statistics are measured with it; PD uses the same radius)
REPEAT_RADIUS = 0.5


def write_calibration(data: dict, path: str | Path) -> Path:
    """Write a calibration file atomically (temp file in the same folder + rename)."""
    from avskit.runtime.fileio import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")
    return path


#: used when the detector has no calibration and none is given (a weak, honest default)
GENERIC_MODEL = DetectionModel(recall=0.5, fp_rate=0.05, sigma=0.3, source="avskit generic default")
#: the look-alike fire rate q when the calibration has no repeat statistics
DEFAULT_LOOKALIKE_RATE = 0.3


def detector_calibration_path(detector) -> str | None:
    """The calibration file the detector ships for its current options, if any."""
    fn = getattr(detector, "default_calibration", None)
    if fn is None:
        return None
    path = fn()
    return str(path) if path else None


def detection_model(target, detector, calibration: str | None = None) -> DetectionModel:
    """The target class's model: from ``calibration``, else the detector's own file, else
    :data:`GENERIC_MODEL`."""
    path = calibration or detector_calibration_path(detector)
    if not path:
        return GENERIC_MODEL
    return load_calibration(path).model(target.instance_id)


@dataclass(frozen=True)
class LookalikeModel:
    """The look-alike model of docs/design.md §7: a place is a look-alike with prior ``pi``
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
    """What a planner that plans for the detector reads at a decision (docs/design.md §7):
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
