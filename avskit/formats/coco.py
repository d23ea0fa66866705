"""Detector output and ground truth in COCO terms, and COCO AP / AP50 (``pycocotools``,
the optional extra ``coco``), as TDID-style work reports them.

``avskit detectors calibrate --coco DIR`` wraps the detector in a :class:`DetectionRecorder`
while the calibration runs (so the detector runs once), then writes:

* ``DIR/ground_truth.json`` — a COCO ground-truth file. One COCO *image* per query (scene,
  frame, target), since a target-driven detector is asked for one target at a time and a
  calibration draws frames per target: an image holds that target's GT boxes only, with
  category = the target's instance id. ``file_name`` is the frame's AVD image name; extra
  keys ``scene``, ``target`` and ``avd_image_id`` (``int(name[:-4])``, the id TDID's test
  script writes) say where it comes from. Every GT box counts (``iscrowd`` 0), as in the
  P/R/F1 table.
* ``DIR/detections.json`` — every box the detector returned (any score), in TDID's output
  format ``{"image_id", "category_id", "bbox": [x, y, w, h], "score"}``.
* ``DIR/coco_eval.json`` — AP (IoU 0.50:0.95) and AP50, overall and per class.

Boxes are in the pixels of the scene's stored images (AVD's rule; the Scene's inclusive
full-resolution boxes scaled by ``frames.box_scale``), ``w = (xmax − xmin + 1)·sx``: the
scaling is uniform, so AP is the same as at full resolution.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
from pathlib import Path

from avskit.errors import AvskitError, MissingExtraError, install_command

GT_FILE = "ground_truth.json"
DETECTIONS_FILE = "detections.json"
EVAL_FILE = "coco_eval.json"


def require_pycocotools():
    """The ``pycocotools`` package, or MissingExtraError saying how to install it."""
    try:
        import pycocotools.coco  # noqa: F401
        import pycocotools.cocoeval  # noqa: F401
    except ImportError:
        raise MissingExtraError(f"COCO AP needs pycocotools: {install_command('coco')}") from None
    import pycocotools

    return pycocotools


class DetectionRecorder:
    """Wraps a detector and records every query (scene, pose, target, detections); any other
    attribute is the wrapped detector's, so it can stand in for it."""

    def __init__(self, detector) -> None:
        self._detector = detector
        self.queries: list[tuple] = []

    def __getattr__(self, name):
        return getattr(self._detector, name)

    def detect(self, scene, pose, target, *args, **kwargs):
        dets = self._detector.detect(scene, pose, target, *args, **kwargs)
        self.queries.append((scene, int(pose), target, list(dets)))
        return dets


def _pixels(scene) -> tuple[float, float, int, int]:
    """(sx, sy, width, height) of the stored images (the Scene camera when there are no frames)."""
    frames = getattr(scene, "frames", None)
    if frames is not None and getattr(frames, "box_scale", None) is not None:
        sx, sy = frames.box_scale
        W = int(round(scene.camera.width * sx))
        H = int(round(scene.camera.height * sy))
        return float(sx), float(sy), W, H
    return 1.0, 1.0, int(scene.camera.width), int(scene.camera.height)


def _xywh(box, sx: float, sy: float) -> list[float]:
    x0, y0, x1, y1 = (float(v) for v in box[:4])
    return [round(x0 * sx, 3), round(y0 * sy, 3), round((x1 - x0 + 1) * sx, 3), round((y1 - y0 + 1) * sy, 3)]


def coco_files(queries) -> tuple[dict, list[dict]]:
    """(COCO ground truth, COCO detections) of recorded queries (module docstring)."""
    images, anns, dets, cats = [], [], [], {}
    for k, (scene, pose, target, found) in enumerate(queries, start=1):
        tid = int(target.instance_id)
        cats.setdefault(tid, target.name)
        sx, sy, W, H = _pixels(scene)
        names = getattr(scene, "image_names", None)
        name = names[pose] if names else f"{pose:06d}.jpg"
        img = {"id": k, "file_name": name, "width": W, "height": H, "scene": scene.name, "target": tid}
        if name[:-4].isdigit():
            img["avd_image_id"] = int(name[:-4])
        images.append(img)
        for b in scene.boxes_of(pose, tid):
            xywh = _xywh(b, sx, sy)
            anns.append({"id": len(anns) + 1, "image_id": k, "category_id": tid, "bbox": xywh,
                         "area": round(xywh[2] * xywh[3], 3), "iscrowd": 0, "segmentation": []})
        for d in found:
            dets.append({"image_id": k, "category_id": tid, "bbox": _xywh(d.box, sx, sy), "score": float(d.score)})
    gt = {"info": {"description": "avskit detector calibration (one image per scene, frame, target query)"},
          "images": images, "annotations": anns,
          "categories": [{"id": c, "name": n} for c, n in sorted(cats.items())]}
    return gt, dets


def evaluate(gt: dict, dets: list[dict]) -> dict:
    """COCO bbox AP (IoU 0.50:0.95, area all, 100 detections) and AP50, overall and per class."""
    require_pycocotools()
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    per_class = {str(c["id"]): {"name": c["name"], "gt": 0, "detections": 0, "ap": 0.0, "ap50": 0.0}
                 for c in gt["categories"]}
    for a in gt["annotations"]:
        per_class[str(a["category_id"])]["gt"] += 1
    for d in dets:
        per_class[str(d["category_id"])]["detections"] += 1
    out = {"AP": 0.0, "AP50": 0.0, "images": len(gt["images"]), "ground_truth": len(gt["annotations"]),
           "detections": len(dets), "per_class": per_class}
    if not gt["annotations"]:
        raise AvskitError("COCO evaluation: the calibrated frames have no ground-truth box of any target")
    if not dets:
        return out  # nothing detected: AP 0
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
        coco = COCO()
        coco.dataset = json.loads(json.dumps(gt))
        coco.createIndex()
        res = coco.loadRes(json.loads(json.dumps(dets)))
        ev = COCOeval(coco, res, "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    out["AP"], out["AP50"] = _clean(ev.stats[0]), _clean(ev.stats[1])
    prec = ev.eval["precision"]  # [iou, recall, class, area, max dets]
    for k, cid in enumerate(ev.params.catIds):
        all_iou = prec[:, :, k, 0, -1]
        at50 = prec[0, :, k, 0, -1]
        row = per_class[str(cid)]
        row["ap"] = _clean(all_iou[all_iou > -1].mean()) if (all_iou > -1).any() else None
        row["ap50"] = _clean(at50[at50 > -1].mean()) if (at50 > -1).any() else None
    return out


def _clean(v) -> float | None:
    v = float(v)
    return None if math.isnan(v) or v < 0 else round(v, 4)


def write_coco(out_dir: str | Path, queries) -> dict:
    """Write the three files of the module docstring into ``out_dir``; returns the evaluation."""
    from avskit.runtime.fileio import atomic_write

    gt, dets = coco_files(queries)
    result = evaluate(gt, dets)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, obj in ((GT_FILE, gt), (DETECTIONS_FILE, dets), (EVAL_FILE, result)):
        with atomic_write(out_dir / name) as tmp:
            tmp.write_text(json.dumps(obj) + "\n", encoding="utf-8")
    return result


__all__ = ["DetectionRecorder", "coco_files", "evaluate", "write_coco", "require_pycocotools",
           "GT_FILE", "DETECTIONS_FILE", "EVAL_FILE"]
