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

    def padding(self) -> float:
        """Context added around a box (fraction of its size on each side) before cropping."""
        return _ORB_PAD if self.kind == "orb" else 0.0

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
           min_score: float, crop_px: int, max_scale: float, bias: float = 0.0,
           timings: dict | None = None) -> np.ndarray:
    """New scores of ``boxes`` ((n, 4), stored-frame pixels, inclusive) in the frame of ``pose``.

    Proposals below ``min_score`` keep their score; the others are cropped at
    :func:`crop_scale` (at most ``max_scale``, the frame source's ``max_crop_scale`` or less),
    matched and re-scored (:meth:`Verifier.rescore`). ``timings`` (optional) accumulates
    ``crop_s``, ``match_s`` and ``crops``."""
    import time

    from avskit.scene.model import frame_crop

    out = np.array(scores, dtype=float, copy=True)
    for i, (b, s) in enumerate(zip(np.asarray(boxes, dtype=float).reshape(-1, 4), out)):
        if s < min_score:
            continue
        pad = verifier.padding()
        w, h = b[2] - b[0] + 1, b[3] - b[1] + 1
        box = (b[0] - pad * w, b[1] - pad * h, b[2] + pad * w, b[3] + pad * h)
        t0 = time.perf_counter()
        crop = frame_crop(frames, pose, box, crop_scale(b, crop_px, max_scale))
        t1 = time.perf_counter()
        out[i] = verifier.rescore(s, verifier.match(crop), bias)
        if timings is not None:
            timings["crop_s"] = timings.get("crop_s", 0.0) + t1 - t0
            timings["match_s"] = timings.get("match_s", 0.0) + time.perf_counter() - t1
            timings["crops"] = timings.get("crops", 0) + 1
    return out
