"""Detector calibration files: per-class TP/FP/FN, precision, recall, F1 (DESIGN §4, PD).

``avskit detectors calibrate`` writes one; the ``prob`` termination reads F1 from it.
Schema (JSON)::

    {"detector": "sim", "detector_options": {...}, "scenes": [...],
     "iou_threshold": 0.5, "score_threshold": 0.9,
     "classes": {"5": {"name": "...", "tp": 10, "fp": 2, "fn": 3,
                       "precision": 0.83, "recall": 0.77, "f1": 0.8}, ...},
     "mean": {"precision": ..., "recall": ..., "f1": ...}}
"""
from __future__ import annotations

import json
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
    """Read a calibration file; :class:`DatasetError` naming the file when it is bad."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"calibration file not found: {path}") from None
    except json.JSONDecodeError as exc:
        raise DatasetError(f"calibration file {path}: malformed JSON at line {exc.lineno} column {exc.colno}") from None
    try:
        per = {int(k): float(v["f1"]) for k, v in data["classes"].items()}
        mean = data.get("mean", {}).get("f1")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise DatasetError(f"calibration file {path}: expected 'classes' with per-class 'f1' ({exc})") from None
    return F1Table(per, None if mean is None else float(mean), str(path))
