"""``template``: a target-driven detector with OpenCV multi-scale template matching.

For each of the target's views (``scene.frames.target_views(id)``, zero padding cropped
away, optionally mirrored) at a range of scales, ``cv2.matchTemplate`` with normalised
cross-correlation (``TM_CCOEFF_NORMED``) on a downsized copy of the frame gives a
response map; its local maxima are boxes. Boxes of all views and scales go through NMS.

Score: the NCC value ``c`` mapped so that ``ncc_at_threshold`` lands on the 0.9 threshold:
``0.9·c/t`` below it, ``0.9 + 0.1·(c − t)/(1 − t)`` above. Works on rendered synthetic
frames and real AVD frames (slow on full-resolution frames: it works at ``work_width``).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from avskit.interfaces import Detection, Detector

from .views import ViewCache


def nms_boxes(boxes: np.ndarray, scores: np.ndarray, iou: float) -> list[int]:
    """Greedy NMS over continuous boxes (n, 4); indices kept, best first."""
    order = list(np.argsort(-scores, kind="stable"))
    keep: list[int] = []
    while order:
        i = order.pop(0)
        keep.append(int(i))
        if not order:
            break
        rest = np.array(order)
        x0 = np.maximum(boxes[i, 0], boxes[rest, 0])
        y0 = np.maximum(boxes[i, 1], boxes[rest, 1])
        x1 = np.minimum(boxes[i, 2], boxes[rest, 2])
        y1 = np.minimum(boxes[i, 3], boxes[rest, 3])
        inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
        area = lambda b: (b[..., 2] - b[..., 0]) * (b[..., 3] - b[..., 1])  # noqa: E731
        u = area(boxes[i]) + area(boxes[rest]) - inter
        order = [int(j) for j, o in zip(rest, inter / np.maximum(u, 1e-9)) if o <= iou]
    return keep


class TemplateDetector(Detector):
    """Multi-scale NCC template matching of the target's views; boxes localised with depth by the runner."""

    name = "template"
    summary = "OpenCV multi-scale template matching of the target's views (no training)"
    default_f1 = None

    @dataclass(frozen=True)
    class Options:
        """Options of ``template``."""

        work_width: int = field(default=320, metadata={"min": 16, "max": 8192, "help": "the frame is resized to this width before matching (pixels)"})
        min_scale: float = field(default=0.06, metadata={"min": 0, "max": 1, "help": "smallest template height as a fraction of the working frame's height"})
        max_scale: float = field(default=0.6, metadata={"min": 0, "max": 1, "help": "largest template height as a fraction of the working frame's height"})
        n_scales: int = field(default=10, metadata={"min": 1, "max": 100, "help": "number of scales (geometric steps between min and max)"})
        ncc_at_threshold: float = field(default=0.7, metadata={"min": -1, "max": 1, "help": "NCC value mapped to the 0.9 score threshold"})
        min_ncc: float = field(default=0.4, metadata={"min": -1, "max": 1, "help": "NCC below this is not reported"})
        mirror: bool = field(default=False, metadata={"help": "also match the mirrored views"})
        nms_iou: float = field(default=0.3, metadata={"min": 0, "max": 1, "help": "NMS IoU"})
        max_detections: int = field(default=10, metadata={"min": 1, "max": 10000, "help": "at most this many boxes per frame"})
        min_template_px: int = field(default=6, metadata={"min": 1, "help": "templates smaller than this (pixels, smaller side) are skipped"})

    def __init__(self, options=None) -> None:
        super().__init__(options)
        self._views = ViewCache(self.name, self._with_mirrored)

    def reset(self, scene, target, rng) -> None:
        self._views.get(scene, target)

    def _with_mirrored(self, views: list[np.ndarray]) -> list[np.ndarray]:
        if self.options.mirror:
            views = views + [np.ascontiguousarray(v[:, ::-1]) for v in views]
        return views

    def _score(self, ncc: np.ndarray) -> np.ndarray:
        t = self.options.ncc_at_threshold
        return np.where(ncc >= t, 0.9 + 0.1 * (ncc - t) / max(1 - t, 1e-9), 0.9 * np.clip(ncc, 0, None) / t)

    def detect(self, scene, pose, target):
        import cv2

        o = self.options
        views = self._views.get(scene, target)
        frame = np.asarray(scene.frames.bgr(int(pose)))
        fh, fw = frame.shape[:2]
        s = min(1.0, o.work_width / fw)
        img = cv2.resize(frame, (int(round(fw * s)), int(round(fh * s))), interpolation=cv2.INTER_AREA) if s < 1 else frame
        H, W = img.shape[:2]
        boxes, nccs = [], []
        heights = np.geomspace(o.min_scale * H, o.max_scale * H, max(o.n_scales, 1))
        for v in views:
            vh, vw = v.shape[:2]
            for th in heights:
                k = th / vh
                tw, tht = int(round(vw * k)), int(round(th))
                if min(tw, tht) < o.min_template_px or tw >= W or tht >= H:
                    continue
                tpl = cv2.resize(v, (tw, tht), interpolation=cv2.INTER_AREA if k < 1 else cv2.INTER_LINEAR)
                if float(tpl.std()) < 1.0:
                    continue  # flat template: NCC undefined
                res = cv2.matchTemplate(img, tpl, cv2.TM_CCOEFF_NORMED)
                res = np.nan_to_num(res, nan=-1.0, posinf=-1.0, neginf=-1.0)
                # local maxima above min_ncc
                dil = cv2.dilate(res, np.ones((3, 3), np.uint8))
                ys, xs = np.nonzero((res >= dil) & (res >= o.min_ncc))
                if len(ys) > 50:
                    top = np.argsort(-res[ys, xs])[:50]
                    ys, xs = ys[top], xs[top]
                for y, x in zip(ys, xs):
                    boxes.append((x, y, x + tw, y + tht))
                    nccs.append(float(res[y, x]))
        if not boxes:
            return []
        b = np.array(boxes, dtype=float)
        c = np.array(nccs)
        keep = nms_boxes(b, c, o.nms_iou)[: o.max_detections]
        sx, sy = scene.camera.width / W, scene.camera.height / H
        scores = self._score(c[keep])
        out = []
        for i, sc in zip(keep, scores):
            x0, y0, x1, y1 = b[i]
            out.append(Detection((x0 * sx, y0 * sy, (x1 - 1) * sx, (y1 - 1) * sy), float(min(sc, 1.0)),
                                 target.instance_id))
        return out
