"""Detector calibration files: per-class TP/FP/FN, precision, recall, F1 (DESIGN §4, PD).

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
import math
from dataclasses import dataclass
from pathlib import Path

from .errors import DatasetError

#: F1 used by PD when neither a calibration file nor the detector gives one: the order of
#: magnitude TDID reaches on AVD at score ≥ 0.9 (its paper reports mAP@0.5 ≈ 0.34).
DEFAULT_F1 = 0.5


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
    """Read a calibration file; :class:`DatasetError` naming the file (and the field) when
    it is bad: missing, not text, not JSON, or a rate (F1, precision, recall) that is not a
    finite number in [0, 1]."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"calibration file not found: {path}") from None
    except IsADirectoryError:
        raise DatasetError(f"calibration file {path} is a folder") from None
    except UnicodeDecodeError:
        raise DatasetError(f"calibration file {path} is not a JSON text file (binary content)") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"calibration file {path}: malformed JSON at line {exc.lineno} column {exc.colno}") from None
    try:
        per = {int(k): float(v["f1"]) for k, v in data["classes"].items()}
        mean = data.get("mean", {}).get("f1")
        rates = {f"classes.{k}.{f}": v[f] for k, v in data["classes"].items()
                 for f in ("f1", "precision", "recall") if f in v}
        rates.update({f"mean.{f}": data["mean"][f] for f in ("f1", "precision", "recall")
                      if f in data.get("mean", {})})
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise DatasetError(f"calibration file {path}: expected 'classes' with per-class 'f1' ({exc})") from None
    for name, v in rates.items():  # NaN or −3 would silently change PD's stopping rule
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and 0.0 <= v <= 1.0
        if not ok:
            raise DatasetError(f"calibration file {path}: {name} = {v!r} is not a number in [0, 1]; "
                               "recalibrate with avskit detectors calibrate")
    return F1Table(per, None if mean is None else float(mean), str(path))


# --------------------------------------------------------------------------- measuring
#: IoU a detection needs with a GT box to be a true positive (PASCAL/AVD convention)
IOU_THRESHOLD = 0.5


@dataclass
class ClassCounts:
    """TP/FP/FN of one target class."""

    name: str = ""
    tp: int = 0
    fp: int = 0
    fn: int = 0
    frames: int = 0

    def as_dict(self) -> dict:
        p, r, f = prf(self.tp, self.fp, self.fn)
        return {"name": self.name, "tp": self.tp, "fp": self.fp, "fn": self.fn, "frames": self.frames,
                "precision": round(p, 4), "recall": round(r, 4), "f1": round(f, 4)}


def iou_matrix(a, b):
    """IoU of inclusive pixel boxes: (m, ≥4) × (g, ≥4) → (m, g)."""
    import numpy as np

    a = np.asarray(a, dtype=float).reshape(-1, np.shape(a)[-1] if np.size(a) else 4)[:, :4]
    b = np.asarray(b, dtype=float).reshape(-1, np.shape(b)[-1] if np.size(b) else 4)[:, :4]
    ix = np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]) + 1
    iy = np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]) + 1
    inter = np.clip(ix, 0, None) * np.clip(iy, 0, None)
    area_a = (a[:, 2] - a[:, 0] + 1) * (a[:, 3] - a[:, 1] + 1)
    area_b = (b[:, 2] - b[:, 0] + 1) * (b[:, 3] - b[:, 1] + 1)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def match_frame(boxes, scores, gt, *, iou_threshold: float = IOU_THRESHOLD,
                score_threshold: float | None = None) -> tuple[int, int, int]:
    """(TP, FP, FN) of one frame and one class: greedy matching by descending score.

    Detections below ``score_threshold`` (default :data:`avskit.interfaces.SCORE_THRESHOLD`)
    are ignored; each GT box matches at most one detection (duplicates are FPs).
    """
    import numpy as np

    from .interfaces import SCORE_THRESHOLD

    thr = SCORE_THRESHOLD if score_threshold is None else score_threshold
    scores = np.asarray(scores, dtype=float).reshape(-1)
    keep = np.flatnonzero(scores >= thr)
    keep = keep[np.argsort(-scores[keep], kind="stable")]
    gt = np.asarray(gt).reshape(-1, np.shape(gt)[-1] if np.size(gt) else 4)
    if len(keep) == 0:
        return 0, 0, len(gt)
    if len(gt) == 0:
        return 0, len(keep), 0
    ious = iou_matrix(np.asarray(boxes, dtype=float).reshape(-1, 4)[keep], gt)
    used = np.zeros(len(gt), bool)
    tp = 0
    for row in ious:
        row = np.where(used, -1.0, row)
        j = int(np.argmax(row))
        if row[j] >= iou_threshold:
            used[j] = True
            tp += 1
    return tp, len(keep) - tp, int(len(gt) - used.sum())


def calibrate(detector, scenes, *, max_frames: int | None = None, seed: int = 0,
              iou_threshold: float = IOU_THRESHOLD, score_threshold: float | None = None,
              on_frame=None) -> dict:
    """Run a target-driven ``detector`` over scenes and count TP/FP/FN per target class.

    For each scene and each of its targets, the detector is reset (rng from
    ``(seed, scene index, instance id)``) and run on every frame — or on ``max_frames``
    frames drawn uniformly (:func:`sample_frames`) — and its boxes are matched to that instance's GT boxes. ``on_frame()`` is called once
    per frame (progress). Returns the calibration file's content (module docstring).
    """
    import numpy as np

    from .interfaces import SCORE_THRESHOLD

    thr = SCORE_THRESHOLD if score_threshold is None else score_threshold
    counts: dict[int, ClassCounts] = {}
    for si, scene in enumerate(scenes):
        for tid, target in sorted(scene.targets.items()):
            rng = np.random.default_rng([seed, si, tid])
            frames = sample_frames(scene, tid, max_frames, rng)
            detector.reset(scene, target, rng)
            c = counts.setdefault(tid, ClassCounts(target.name))
            for pose in frames:
                dets = detector.detect(scene, int(pose), target)
                boxes = [d.box for d in dets]
                scores = [d.score for d in dets]
                tp, fp, fn = match_frame(boxes, scores, scene.boxes_of(int(pose), tid),
                                         iou_threshold=iou_threshold, score_threshold=thr)
                c.tp += tp
                c.fp += fp
                c.fn += fn
                c.frames += 1
                if on_frame is not None:
                    on_frame()
    return calibration_dict(detector, [s.name for s in scenes], counts, iou_threshold, thr)


def sample_frames(scene, instance_id: int, max_frames: int | None, rng) -> "list[int]":
    """Poses to run on: all, or ``max_frames`` drawn uniformly without replacement.

    Uniform, so that precision and recall are both unbiased estimates of what the
    detector does over a whole search (oversampling frames that show the target would
    inflate precision).
    """
    n = scene.n
    if max_frames is None or max_frames >= n:
        return list(range(n))
    return sorted(int(p) for p in rng.choice(n, int(max_frames), replace=False))


def calibration_dict(detector, scene_names, counts: dict[int, ClassCounts], iou_threshold: float,
                     score_threshold: float) -> dict:
    """The JSON content of a calibration file from per-class counts."""
    classes = {str(k): counts[k].as_dict() for k in sorted(counts)}
    rows = [v for v in classes.values() if v["tp"] + v["fp"] + v["fn"] > 0]
    mean = {m: round(sum(v[m] for v in rows) / len(rows), 4) if rows else 0.0
            for m in ("precision", "recall", "f1")}
    tp, fp, fn = (sum(c.__dict__[m] for c in counts.values()) for m in ("tp", "fp", "fn"))
    p, r, f = prf(tp, fp, fn)
    desc = detector.describe() if hasattr(detector, "describe") else {"name": str(detector), "options": {}}
    return {"detector": desc["name"], "detector_options": desc["options"], "scenes": list(scene_names),
            "iou_threshold": iou_threshold, "score_threshold": score_threshold, "classes": classes,
            "mean": mean, "pooled": {"tp": tp, "fp": fp, "fn": fn, "precision": round(p, 4),
                                     "recall": round(r, 4), "f1": round(f, 4)}}


def write_calibration(data: dict, path: str | Path) -> Path:
    """Write a calibration file atomically (temp file in the same folder + rename)."""
    from .fileio import atomic_write

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")
    return path
