"""``sim``: ground truth corrupted the way real detectors fail, calibrated to a precision/recall.

Runs on in-memory scenes without frames (GT boxes, targets' 3D positions, candidate
locations), so it is cheap enough for large benchmarks.

Model, per (scene, target), at the 0.9 score threshold and IoU 0.5 (what
``avskit detectors calibrate`` measures):

* **Misses.** Each GT box of the target is reported with a score ≥ 0.9 with probability
  ``p(box) = min(1, s · w(box))``, where ``w`` falls with the object's distance and the
  box's shrinking size (``w = sigmoid((√area/width − size_mid)/size_width) ·
  exp(−max(0, d − near_m)/distance_scale_m)``) and ``s`` is solved per (scene, target) so
  that the mean of ``p`` over all the scene's boxes of the target equals the configured
  **recall**. A missed box is still reported, below 0.9, with probability
  ``low_score_rate`` (so the threshold matters). Reported boxes are jittered (IoU stays
  above 0.5) and carry the target's true map point plus Gaussian noise ``point_noise_m``.
* **False positives.** Plausible wrong places in view: the boxes of *other* annotated
  instances (weight ``object_weight``; map point = that instance's position when known,
  else left to depth localisation) and candidate locations in the FOV farther than
  ``min_fp_distance_m`` from the target (weight 1; box = the target's size projected
  there, standing on the furniture under it when the scene has a synthetic layout, else
  at the target's height; map point = the location). The expected number of
  confident FPs over the scene is ``recall·N_gt·(1 − precision)/precision`` (so that TP/(TP+FP)
  = precision), shared among all slots by weight. Each FP slot also produces a
  sub-threshold box with the same probability × ``low_fp_ratio``.
* **Look-alikes** (``lookalikes`` > 0; off by default). Per (scene, target), that many
  *other* object instances of the scene, drawn deterministically from (scene, target),
  look like the target: whenever one is in view (its location in the FOV) it is reported
  as the target with a confident score with probability ``lookalike_rate`` (q), in every
  view independently, at its own map point — the repeated false positives of a learned
  detector on a similar object (TDID's error structure), with knobs. They come on top of
  the false positives above, so the measured precision is lower than ``precision``.
* **Scores.** Confident ones: ``0.9 + 0.1·Beta`` (true boxes skewed high, false ones low);
  sub-threshold ones: uniform in [``low_score_min``, 0.9).
* **Determinism.** ``reset`` draws a base seed from the episode's rng; each ``detect``
  uses ``default_rng([base, pose, target])``: the same (episode, pose) gives the same
  detections, in any order of calls.

Precision and recall can be set per class with ``per_class="ID:P:R,ID:P:R"``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from avskit.errors import OptionError
from avskit.interfaces import Detection, Detector

#: defaults in the range the TDID paper reports on AVD at score 0.9
DEFAULT_PRECISION = 0.7
DEFAULT_RECALL = 0.6


def _f1(p: float, r: float) -> float:
    return 2 * p * r / (p + r) if p + r else 0.0


def parse_per_class(text: str) -> dict[int, tuple[float, float]]:
    """``"5:0.8:0.6,7:0.5:0.4"`` → {5: (0.8, 0.6), 7: (0.5, 0.4)}."""
    out: dict[int, tuple[float, float]] = {}
    for item in (t.strip() for t in text.replace(";", ",").split(",")):
        if not item:
            continue
        parts = item.split(":")
        try:
            if len(parts) != 3:
                raise ValueError
            iid, p, r = int(parts[0]), float(parts[1]), float(parts[2])
        except ValueError:
            raise OptionError(f"sim.per_class: {item!r} must be ID:PRECISION:RECALL") from None
        if not (0 < p <= 1 and 0 <= r <= 1):
            raise OptionError(f"sim.per_class: {item!r}: precision must be in (0, 1], recall in [0, 1]")
        out[iid] = (p, r)
    return out


def box_iou(a, b) -> float:
    """IoU of two inclusive pixel boxes (xmin, ymin, xmax, ymax)."""
    ix = min(a[2], b[2]) - max(a[0], b[0]) + 1
    iy = min(a[3], b[3]) - max(a[1], b[1]) + 1
    if ix <= 0 or iy <= 0:
        return 0.0
    inter = ix * iy
    ua = (a[2] - a[0] + 1) * (a[3] - a[1] + 1) + (b[2] - b[0] + 1) * (b[3] - b[1] + 1) - inter
    return float(inter / ua) if ua > 0 else 0.0


#: calibration files of the built-in detectors, measured on non-benchmark scenes
CALIBRATION_DIR = Path(__file__).resolve().parent / "calibration"


class SimDetector(Detector):
    """GT boxes with distance/size-dependent misses and false positives at plausible places."""

    name = "sim"
    summary = "simulated detector: GT + calibrated misses and false positives (no images needed)"
    default_f1 = _f1(DEFAULT_PRECISION, DEFAULT_RECALL)

    @dataclass(frozen=True)
    class Options:
        """Error model of ``sim`` (see the module docstring)."""

        precision: float = field(default=DEFAULT_PRECISION, metadata={"min": 0, "max": 1, "help": "TP/(TP+FP) at score ≥ 0.9, IoU ≥ 0.5, for every class not in ``per_class``"})
        recall: float = field(default=DEFAULT_RECALL, metadata={"min": 0, "max": 1, "help": "TP/(TP+FN) at score ≥ 0.9, IoU ≥ 0.5"})
        per_class: str = field(default="", metadata={"help": "per-class overrides \"ID:PRECISION:RECALL,...\""})
        size_mid: float = field(default=0.05, metadata={"min": 0, "help": "box size (√area / image width) at which the size factor is ½"})
        size_width: float = field(default=0.02, metadata={"min": 0, "help": "softness of the size factor"})
        near_m: float = field(default=1.5, metadata={"min": 0, "help": "no distance penalty closer than this (m)"})
        distance_scale_m: float = field(default=3.0, metadata={"min": 0, "help": "e-folding distance of the distance penalty beyond ``near_m`` (m)"})
        low_score_rate: float = field(default=0.5, metadata={"min": 0, "max": 1, "help": "probability that a missed true box is still reported, with a score below 0.9"})
        low_fp_ratio: float = field(default=1.0, metadata={"min": 0, "help": "sub-threshold false positives per confident one"})
        low_score_min: float = field(default=0.3, metadata={"min": 0, "max": 0.9, "help": "lowest score of a sub-threshold box"})
        object_weight: float = field(default=4.0, metadata={"min": 0, "help": "relative weight of other objects' boxes among false-positive places"})
        min_fp_distance_m: float = field(default=1.0, metadata={"min": 0, "help": "FP places closer than this to the target are not used (m)"})
        max_place_slots: int = field(default=6, metadata={"min": 0, "help": "at most this many FOV locations per frame are FP places"})
        point_noise_m: float = field(default=0.05, metadata={"min": 0, "help": "std of the map point of a true detection (m)"})
        box_jitter: float = field(default=0.04, metadata={"min": 0, "max": 1, "help": "std of the box jitter as a fraction of its size"})
        lookalikes: int = field(default=0, metadata={"min": 0, "max": 32, "help": "other object instances per target that the detector takes for it (0: none)"})
        lookalike_rate: float = field(default=0.33, metadata={"min": 0, "max": 1, "help": "q: probability that a look-alike in view is reported as the target (confident), per view"})
        seed: int = field(default=0, metadata={"help": "base seed used when ``reset`` was not called"})

    def __init__(self, options=None) -> None:
        super().__init__(options)
        o = self.options
        if not (0 < o.precision <= 1 and 0 <= o.recall <= 1):
            raise OptionError(f"sim: precision must be in (0, 1] and recall in [0, 1], got {o.precision}, {o.recall}")
        self._per_class = parse_per_class(o.per_class)
        #: F1 implied by the configured precision/recall (PD's F1 when no calibration file is given)
        self.default_f1 = _f1(o.precision, o.recall)
        self._base = int(o.seed)
        self._cache: dict = {}

    def default_calibration(self):
        """The shipped calibration (non-benchmark scenes) when the error model is the default
        one (any ``seed``); for other settings run ``avskit detectors calibrate``."""
        from dataclasses import replace

        if replace(self.options, seed=0) == type(self.options)():
            return str(CALIBRATION_DIR / "sim.json")
        return None

    def class_params(self, instance_id: int) -> tuple[float, float]:
        """(precision, recall) configured for one class."""
        return self._per_class.get(int(instance_id), (self.options.precision, self.options.recall))

    def reset(self, scene, target, rng) -> None:
        self._base = int(rng.integers(0, 2**62))

    # -- per (scene, target) model -----------------------------------------------------
    def _weights(self, scene, boxes: np.ndarray, pose_xy: np.ndarray, target) -> np.ndarray:
        o = self.options
        w = np.maximum(boxes[:, 2] - boxes[:, 0] + 1, 1).astype(float)
        h = np.maximum(boxes[:, 3] - boxes[:, 1] + 1, 1).astype(float)
        rel = np.sqrt(w * h) / float(scene.camera.width)
        size = 1.0 / (1.0 + np.exp(-(rel - o.size_mid) / max(o.size_width, 1e-9)))
        d = np.hypot(pose_xy[:, 0] - target.position[0], pose_xy[:, 1] - target.position[1])
        dist = np.exp(-np.maximum(0.0, d - o.near_m) / max(o.distance_scale_m, 1e-9))
        return size * dist

    def _places(self, scene, pose: int, target) -> np.ndarray:
        """Candidate locations in the FOV far enough from the target (at most ``max_place_slots``)."""
        fov = np.flatnonzero(scene.L[pose])
        if fov.size == 0:
            return fov
        d = np.hypot(scene.locations[fov, 0] - target.position[0], scene.locations[fov, 1] - target.position[1])
        fov = fov[d >= self.options.min_fp_distance_m]
        if fov.size > self.options.max_place_slots:  # a fixed subset per pose (not per episode)
            pick = np.random.default_rng([pose, 7919]).choice(fov.size, self.options.max_place_slots, replace=False)
            fov = np.sort(fov[pick])
        return fov

    def _model(self, scene, target) -> dict:
        key = (id(scene), target.instance_id)
        m = self._cache.get(key)
        if m is not None and m["scene"] is scene:
            return m
        precision, recall = self.class_params(target.instance_id)
        # recall: solve the scale s so that mean(min(1, s·w)) = recall over the scene's boxes
        ws, n_gt = [], 0
        for i in range(scene.n):
            b = scene.boxes_of(i, target.instance_id)
            if len(b):
                ws.append(self._weights(scene, b, np.repeat(scene.poses[i:i + 1, :2], len(b), 0), target))
                n_gt += len(b)
        w_all = np.concatenate(ws) if ws else np.zeros(0)
        scale = _solve_scale(w_all, recall)
        # false positives: slots weighted, sharing the expected FP count
        slots = [self._slots(scene, i, target) for i in range(scene.n)] if n_gt else [[] for _ in range(scene.n)]
        total_w = sum(w for per_pose in slots for _, w, _ in per_pose)
        expected_fp = recall * n_gt * (1.0 - precision) / precision
        per_weight = expected_fp / total_w if total_w > 0 else 0.0
        m = {"scene": scene, "scale": scale, "per_weight": per_weight, "n_gt": n_gt, "slots": slots,
             "lookalikes": self.lookalikes_of(scene, target)}
        self._cache[key] = m
        return m

    def lookalikes_of(self, scene, target) -> list:
        """The ``lookalikes`` other targets of the scene that this detector takes for ``target``
        (the same ones in every episode: drawn from the scene's name and the target's id)."""
        import zlib

        n = self.options.lookalikes
        others = sorted(t for t in scene.targets if t != target.instance_id)
        if n <= 0 or not others:
            return []
        rng = np.random.default_rng([zlib.crc32(scene.name.encode()), int(target.instance_id), 4099])
        pick = rng.choice(len(others), size=min(n, len(others)), replace=False)
        return [scene.targets[others[i]] for i in sorted(pick)]

    def _slots(self, scene, pose: int, target) -> list[tuple[tuple, float, tuple | None]]:
        """False-positive places in the frame of ``pose``: (box, weight, map point or None)."""
        o = self.options
        tid = target.instance_id
        allb = scene.gt_boxes[pose]
        true_boxes = allb[allb[:, 4] == tid] if len(allb) else ()
        slots: list[tuple[tuple, float, tuple | None]] = []
        for b in (allb[allb[:, 4] != tid] if len(allb) else ()):
            other = scene.targets.get(int(b[4]))
            pt = None if other is None else (float(other.position[0]), float(other.position[1]))
            slots.append((tuple(float(v) for v in b[:4]), o.object_weight, pt))
        heights = self._place_heights(scene, target)
        for j in self._places(scene, pose, target):
            box = _place_box(scene, pose, scene.locations[j], target, heights[j])
            if box is not None:
                slots.append((box, 1.0, (float(scene.locations[j, 0]), float(scene.locations[j, 1]))))
        # a place overlapping the target's own box would count as a hit of the target
        return [sl for sl in slots if not any(box_iou(sl[0], tb) >= 0.3 for tb in true_boxes)]

    def _place_heights(self, scene, target) -> np.ndarray:
        """Height (m) at which an object would stand at each candidate location.

        With a synthetic layout (``scene.meta["layout"]``): on top of the furniture under
        the location; elsewhere (and without a layout) at the target's own height.
        """
        cache = scene.meta.setdefault("_cache", {})
        key = ("sim_place_z", target.instance_id)
        if key in cache:
            return cache[key]
        half = float(target.extent[2]) / 2
        z = np.full(scene.k, float(target.position[2]))
        layout = scene.meta.get("layout")
        furn = [b for b in getattr(layout, "boxes", []) if getattr(b, "kind", "") == "furniture"]
        if furn:
            lo = np.array([b.lo for b in furn])
            hi = np.array([b.hi for b in furn])
            xy = scene.locations
            inside = ((xy[:, None, 0] >= lo[None, :, 0] - 0.1) & (xy[:, None, 0] <= hi[None, :, 0] + 0.1)
                      & (xy[:, None, 1] >= lo[None, :, 1] - 0.1) & (xy[:, None, 1] <= hi[None, :, 1] + 0.1))
            top = np.where(inside, hi[None, :, 2], -np.inf).max(axis=1)
            # tall furniture (shelves) would put objects out of reach: keep the target's height there
            ok = np.isfinite(top) & (top < 1.6)
            z[ok] = top[ok] + half
        cache[key] = z
        return z

    # -- detection ---------------------------------------------------------------------
    def _lookalike_detections(self, scene, pose: int, target, lookalikes: list, rng) -> list[Detection]:
        """Each look-alike in view reported as ``target`` with probability ``lookalike_rate``."""
        o = self.options
        out = []
        for other in lookalikes:
            if not scene.L[pose, other.location]:
                continue
            fired = rng.random() < o.lookalike_rate
            box = _lookalike_box(scene, pose, other) if fired else None
            if box is None:
                continue
            score = 0.9 + 0.1 * rng.beta(2.0, 2.0) * 0.999
            pt = (float(other.position[0]), float(other.position[1]))
            out.append(Detection(_jitter(box, rng, o.box_jitter, scene.camera.width, scene.camera.height),
                                 float(score), target.instance_id, pt, int(other.location)))
        return out

    def detect(self, scene, pose, target):
        o = self.options
        m = self._model(scene, target)
        rng = np.random.default_rng([self._base, int(pose), int(target.instance_id)])
        cam = scene.camera
        W, H = cam.width, cam.height
        out: list[Detection] = []
        tid = target.instance_id
        true_boxes = scene.boxes_of(pose, tid)
        if len(true_boxes):
            pw = self._weights(scene, true_boxes, np.repeat(scene.poses[pose:pose + 1, :2], len(true_boxes), 0), target)
            p_det = np.minimum(1.0, m["scale"] * pw)
            for b, p in zip(true_boxes, p_det):
                u = rng.random()
                if u < p:
                    score = 0.9 + 0.1 * rng.beta(3.0, 1.0) * 0.999
                elif rng.random() < o.low_score_rate:
                    score = rng.uniform(o.low_score_min, 0.9)
                else:
                    continue
                point = target.position[:2] + rng.normal(0.0, o.point_noise_m, 2)
                out.append(Detection(_jitter(b[:4], rng, o.box_jitter, W, H), float(score), tid,
                                     (float(point[0]), float(point[1])), _nearest(scene, point)))
        out += self._lookalike_detections(scene, pose, target, m["lookalikes"], rng)
        q = m["per_weight"]
        if q <= 0:
            return out
        for box, weight, pt in m["slots"][pose]:
            prob = weight * q
            r = rng.random()
            if r < min(prob, 1.0):
                score = 0.9 + 0.1 * rng.beta(1.0, 2.0) * 0.999
            elif r < min(prob * (1.0 + o.low_fp_ratio), 1.0):
                score = rng.uniform(o.low_score_min, 0.9)
            else:
                continue
            loc = _nearest(scene, pt) if pt is not None else -1
            out.append(Detection(_jitter(box, rng, o.box_jitter, W, H), float(score), tid, pt, loc))
        return out


def _lookalike_box(scene, pose: int, other) -> tuple | None:
    """The look-alike's own GT box in the frame, else its size projected at its position."""
    b = scene.boxes_of(pose, other.instance_id)
    if len(b):
        return tuple(float(v) for v in b[0][:4])
    return _place_box(scene, pose, other.position[:2], other, float(other.position[2]))


def _solve_scale(w: np.ndarray, target_mean: float) -> float:
    """s with mean(min(1, s·w)) = target_mean (bisection; w ≥ 0)."""
    w = w[w > 0]
    if w.size == 0 or target_mean <= 0:
        return 0.0
    lo, hi = 0.0, 1.0 / max(float(w.min()), 1e-12)
    if np.mean(np.minimum(1.0, hi * w)) <= target_mean:
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if np.mean(np.minimum(1.0, mid * w)) < target_mean:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def _nearest(scene, point) -> int:
    d = scene.locations - np.asarray(point, dtype=float)[None, :2]
    return int(np.argmin(np.einsum("ij,ij->i", d, d)))


def _jitter(b, rng, frac, W, H) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = (float(v) for v in b[:4])
    w, h = x1 - x0 + 1, y1 - y0 + 1
    d = rng.normal(0.0, frac, 4) * np.array([w, h, w, h])
    d = np.clip(d, -0.12 * np.array([w, h, w, h]), 0.12 * np.array([w, h, w, h]))
    nx0, ny0 = min(max(0.0, x0 + d[0]), W - 1.0), min(max(0.0, y0 + d[1]), H - 1.0)
    nx1, ny1 = min(max(nx0, x1 + d[2]), W - 1.0), min(max(ny0, y1 + d[3]), H - 1.0)
    return (round(nx0, 1), round(ny0, 1), round(nx1, 1), round(ny1, 1))


def _place_box(scene, pose: int, xy, target, z: float) -> tuple | None:
    """The target's size projected at a map point at height ``z``, or None if out of view."""
    cam = scene.camera
    px, py, th = scene.poses[pose]
    c, s = math.cos(th), math.sin(th)
    dx, dy = xy[0] - px, xy[1] - py
    zc = dx * c + dy * s
    if zc < 0.3:
        return None
    xc = dx * s - dy * c
    yc = cam.mount_height - float(z)
    half_w = float(max(target.extent[0], target.extent[1])) / 2
    half_h = float(target.extent[2]) / 2
    u, v = cam.fx * xc / zc + cam.cx, cam.fy * yc / zc + cam.cy
    hw, hh = cam.fx * half_w / zc, cam.fy * half_h / zc
    x0, x1 = max(0.0, u - hw), min(cam.width - 1.0, u + hw)
    y0, y1 = max(0.0, v - hh), min(cam.height - 1.0, v + hh)
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None
    return (x0, y0, x1, y1)
