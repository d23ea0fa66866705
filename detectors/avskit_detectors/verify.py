"""Verification of a detector's proposals on high-resolution crops (issue 23; ``tdid -o verify=...``).

A detector that runs on small stored frames (tdid: 320×180, targets 10–15 px wide) cannot
tell a target from a similarly coloured object. The verifier looks again at each proposal
scoring at least ``min_score``: it asks the frame source for the box as it looks at up to
the camera's resolution (:func:`avskit.scene.model.frame_crop`), compares that crop with
the target's views and re-scores the proposal:

    score' = σ(a · logit(score) + b · m + c)

where m ∈ [0, 1] is the match of the crop with the views and (a, b, c) a logistic
regression fitted on tdid's proposals on non-benchmark scenes (:data:`COEFFICIENTS`;
``bias`` shifts c, i.e. the operating point at the runner's 0.9 threshold). Matchers:

* ``hist``: the hue–saturation histogram (18 × 8 bins, non-black pixels) of the box's
  crop against each view's, m = 1 − the smallest Bhattacharyya distance. The synthetic
  objects are two-colour stripe/check labels; what tells them apart is which colours, in
  what proportion.
* ``orb``: ORB keypoints of the crop (the box plus 25 % on each side) matched to each
  view's (Lowe's ratio 0.8), a RANSAC similarity transform (4 px), m = min(inliers, 30) / 30.
  Measured as the classical baseline; the synthetic labels give few repeatable corners, so
  it barely separates targets from look-alikes (weights/README.md, "Verification").

Everything here is deterministic; crops are memoised by the frame source.
"""
from __future__ import annotations

import math

import numpy as np

from avskit.errors import OptionError

#: matcher → (a, b, c) of score' = σ(a·logit(score) + b·m + c), fitted by maximum likelihood
#: (L2 1e-3) on the shipped tdid's proposals scoring ≥ 0.3 on easy-11, medium-21, hard-31
#: (150 frames per scene, each target; 2,090 proposals, TP = IoU ≥ 0.5 with the target)
COEFFICIENTS: dict[str, tuple[float, float, float]] = {
    "hist": (0.802, 10.905, -6.36),
    "orb": (0.987, -0.127, -2.205),
}
VERIFIERS = ("none",) + tuple(COEFFICIENTS)
#: refinement (hist only): context around the proposal, and a colour's share of a view to count
REFINE_PAD, REFINE_MIN_MASS = 0.5, 0.03
_HIST_BINS, _HIST_RANGES = [18, 8], [0, 180, 0, 256]
_ORB_PAD = 0.25


def check_kind(kind: str, option: str = "verify") -> str:
    if kind not in VERIFIERS:
        raise OptionError(f"{option} must be one of {', '.join(VERIFIERS)}, got {kind!r}")
    return kind


def _hist(bgr: np.ndarray) -> np.ndarray:
    import cv2

    img = np.ascontiguousarray(bgr[..., :3])
    hsv = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)
    mask = (img.max(axis=2) > 0).astype(np.uint8)
    h = cv2.calcHist([hsv], [0, 1], mask, _HIST_BINS, _HIST_RANGES)
    cv2.normalize(h, h, 1, 0, cv2.NORM_L1)
    return h


class _ORB:
    """ORB keypoints and matching with Lowe's ratio test and a RANSAC similarity transform."""

    def __init__(self) -> None:
        import cv2

        self.cv2 = cv2
        self.orb = cv2.ORB_create(500, fastThreshold=5, edgeThreshold=8, patchSize=15)

    def describe(self, bgr: np.ndarray):
        g = self.cv2.cvtColor(np.ascontiguousarray(bgr[..., :3]), self.cv2.COLOR_BGR2GRAY)
        return self.orb.detectAndCompute(g, None)

    def inliers(self, a, b) -> int:
        cv2 = self.cv2
        if a[1] is None or b[1] is None or len(a[0]) < 2 or len(b[0]) < 2:
            return 0
        pairs = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(a[1], b[1], k=2)
        good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.8 * p[1].distance]
        if len(good) < 4:
            return 0
        src = np.float32([a[0][g.queryIdx].pt for g in good])
        dst = np.float32([b[0][g.trainIdx].pt for g in good])
        _, inl = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC, ransacReprojThreshold=4.0)
        return int(inl.sum()) if inl is not None else 0


class Verifier:
    """A matcher prepared on one target's views (BGR crops, as ``FrameSource.target_views``)."""

    def __init__(self, kind: str, views: list[np.ndarray]) -> None:
        self.kind = check_kind(kind)
        self.coef = COEFFICIENTS.get(kind)
        if kind == "hist":
            self._refs = [_hist(v) for v in views]
        elif kind == "orb":
            self._orb = _ORB()
            self._refs = [self._orb.describe(v) for v in views]

    def match(self, crop: np.ndarray) -> float:
        """m ∈ [0, 1]: how well ``crop`` (BGR) matches the target's views."""
        import cv2

        if self.kind == "hist":
            h = _hist(crop)
            return float(max(1.0 - cv2.compareHist(h, r, cv2.HISTCMP_BHATTACHARYYA) for r in self._refs))
        d = self._orb.describe(crop)
        return min(max(self._orb.inliers(d, r) for r in self._refs), 30) / 30.0

    def padding(self, refine: bool = False) -> float:
        """Context added around a box (fraction of its size on each side) before cropping."""
        return _ORB_PAD if self.kind == "orb" else (REFINE_PAD if refine else 0.0)

    def refine(self, crop: np.ndarray, inner: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
        """The box of the target-coloured blob of ``crop`` that covers most of ``inner``.

        ``inner`` = (c0, r0, c1, r1), inclusive crop pixels: the proposal. Target-coloured
        = the hue–saturation bins holding ≥ 3 % of a view's pixels and at least as frequent
        in the views as in the crop (Swain and Ballard's ratio histogram: the background's
        colours, frequent in the crop, drop out); opened with a 3 × 3 square. Returns
        ``inner`` when no blob touches it."""
        import cv2

        hsv = cv2.cvtColor(np.ascontiguousarray(crop[..., :3]), cv2.COLOR_BGR2HSV)
        here = cv2.calcHist([hsv], [0, 1], None, _HIST_BINS, _HIST_RANGES)
        cv2.normalize(here, here, 1, 0, cv2.NORM_L1)
        ref = np.maximum.reduce(self._refs)
        keep = ((ref >= REFINE_MIN_MASS) & (ref >= here)).astype(np.float32) * 255
        mask = (cv2.calcBackProject([hsv], [0, 1], keep, _HIST_RANGES, 1) > 0).astype(np.uint8)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
        n, lab, st, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        c0, r0, c1, r1 = inner
        counts = np.bincount(lab[max(r0, 0):r1 + 1, max(c0, 0):c1 + 1].ravel(), minlength=n)
        counts[0] = 0
        k = int(np.argmax(counts))
        if counts[k] == 0:
            return inner
        x, y, w, h = (int(v) for v in st[k, :4])
        return x, y, x + w - 1, y + h - 1

    def rescore(self, score: float, m: float, bias: float = 0.0) -> float:
        a, b, c = self.coef
        s = min(max(float(score), 1e-6), 1 - 1e-6)
        z = a * math.log(s / (1 - s)) + b * m + c + bias
        return 1.0 / (1.0 + math.exp(-z)) if z > -700 else 0.0


def crop_scale(box, crop_px: int, max_scale: float) -> float:
    """The scale that makes the box's longer side about ``crop_px`` pixels, within [1, max_scale]."""
    side = max(box[2] - box[0] + 1, box[3] - box[1] + 1, 1.0)
    return float(min(max_scale, max(1.0, crop_px / side)))


def verify(frames, pose: int, boxes: np.ndarray, scores: np.ndarray, verifier: Verifier, *,
           min_score: float, crop_px: int, max_scale: float, bias: float = 0.0, refine: bool = False,
           image_size: tuple[int, int] | None = None, timings: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(boxes, scores) of ``boxes`` ((n, 4), stored-frame pixels, inclusive) after verification.

    Proposals below ``min_score`` are left as they are; the others are cropped at
    :func:`crop_scale` (at most ``max_scale``, the frame source's ``max_crop_scale`` or less),
    matched and re-scored (:meth:`Verifier.rescore`). With ``refine`` (needs ``image_size``,
    the stored frames' (W, H)), the crop takes half the box's size around it, the box becomes
    the target-coloured blob found in it (:meth:`Verifier.refine`) and that is matched.
    ``timings`` (optional) accumulates ``crop_s``, ``match_s`` and ``crops``."""
    import time

    from avskit.scene.model import crop_window, frame_crop, scaled_size

    out_b = np.array(boxes, dtype=float, copy=True).reshape(-1, 4)
    out_s = np.array(scores, dtype=float, copy=True).reshape(-1)
    pad = verifier.padding(refine)
    for i, (b, s) in enumerate(zip(out_b.copy(), out_s)):
        if s < min_score:
            continue
        w, h = b[2] - b[0] + 1, b[3] - b[1] + 1
        box = (b[0] - pad * w, b[1] - pad * h, b[2] + pad * w, b[3] + pad * h)
        scale = crop_scale(b, crop_px, max_scale)
        t0 = time.perf_counter()
        crop = frame_crop(frames, pose, box, scale)
        t1 = time.perf_counter()
        if refine:
            size = scaled_size(image_size, scale, max_scale)
            r0, _, c0, _ = crop_window(box, image_size, size)
            fx, fy = size[0] / image_size[0], size[1] / image_size[1]
            inner = (int(b[0] * fx) - c0, int(b[1] * fy) - r0, int((b[2] + 1) * fx) - 1 - c0,
                     int((b[3] + 1) * fy) - 1 - r0)
            x0, y0, x1, y1 = verifier.refine(crop, inner)
            if x1 - x0 + 1 < fx or y1 - y0 + 1 < fy:  # a blob below a stored pixel: keep the box
                x0, y0, x1, y1 = (max(v, 0) for v in inner)
            crop = crop[y0:y1 + 1, x0:x1 + 1]
            nx0, ny0 = (x0 + c0) / fx, (y0 + r0) / fy
            out_b[i] = (nx0, ny0, max((x1 + 1 + c0) / fx - 1, nx0), max((y1 + 1 + r0) / fy - 1, ny0))
        out_s[i] = verifier.rescore(s, verifier.match(crop), bias)
        if timings is not None:
            timings["crop_s"] = timings.get("crop_s", 0.0) + t1 - t0
            timings["match_s"] = timings.get("match_s", 0.0) + time.perf_counter() - t1
            timings["crops"] = timings.get("crops", 0) + 1
    return out_b, out_s


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float) -> np.ndarray:
    """Indices kept by greedy non-maximum suppression (inclusive pixel boxes), best first."""
    b = np.asarray(boxes, dtype=float).reshape(-1, 4)
    order = list(np.argsort(-np.asarray(scores, dtype=float), kind="stable"))
    area = (b[:, 2] - b[:, 0] + 1) * (b[:, 3] - b[:, 1] + 1)
    keep = []
    while order:
        i = order.pop(0)
        keep.append(i)
        if not order:
            break
        rest = np.array(order)
        iw = np.clip(np.minimum(b[i, 2], b[rest, 2]) - np.maximum(b[i, 0], b[rest, 0]) + 1, 0, None)
        ih = np.clip(np.minimum(b[i, 3], b[rest, 3]) - np.maximum(b[i, 1], b[rest, 1]) + 1, 0, None)
        inter = iw * ih
        order = [int(j) for j, o in zip(rest, inter / (area[i] + area[rest] - inter)) if o <= iou]
    return np.array(keep, dtype=np.int64)
