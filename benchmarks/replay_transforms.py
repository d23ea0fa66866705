"""Transforms of an exported detections file (``avskit detectors export``) that remove one
property of the detector's errors and keep the others; used by ``replay_detections.py``.

A scene's file is the JSON object the export writes (``{"scene", "detections": {image name:
rows}, ...}``, :mod:`avskit_detectors.precomputed`); each function here takes that object and
the scene and returns a new object of the same shape (the input is not changed). For each
(scene, target) and frame, the target's **outcome** is the list of the frame's rows of the
target's class. A row is **true** when its box has IoU ≥ 0.5 with the target's ground-truth
box in that frame (camera pixels, as ``avskit detectors calibrate`` counts), else **false**;
it is **confident** when its score is ≥ 0.9 (the runner's cut), and it **counts** (is an
observation o = 1 for PD) when it is confident and its location, where the row carries one
(or the candidate location nearest to its map point), is in the frame's field of view; a row
without a map point is counted as if depth put it in view (its location is not known here).

Frames are put in **strata** per (scene, target): (target location in view, distance bin of
:data:`avskit.detection.calibrate.DISTANCE_BINS` when in view, the frame has a ground-truth
box of the target, the frame has a candidate location in view other than the target's: a
place where a false positive can be an observation). Every stratum has its own recall r
(true rows per frame) and false detection rate (f out of view, the wrong-detection rate in
view).

* :func:`shuffle_scene`: within each stratum the frames' outcomes are permuted among the
  frames (seeded per scene, target and stratum). **Kept**, exactly: the number of frames
  with a confident row and with a confident true row per stratum (so r per bin, f and the
  in-view wrong rate), the score of every row. **Removed**: any dependence between a frame's
  outcome and its neighbours' (adjacent views see the same object at the same distance, a
  learned detector fails on both). A moved true row takes the destination frame's
  ground-truth box of the target (its score and map point kept: the map point of a true
  detection is the target's, wherever it was seen from); a moved false row keeps its box.
  A confident row with a map point keeps its status: one that was an observation where it
  was recorded is one where it lands (its location kept when in view there, else the
  target's location for a true row, a random candidate location in view ≥ 1 m from the
  target, or else any other in view, with that map point, for a false one; the strata make
  sure there is one), one that was not (localised outside the
  view) is not (its location the nearest one outside the view). A row **without** a map
  point (``tdid`` exports) keeps its box, which the runner localises with the destination
  frame's depth: a false box may land elsewhere, or outside the view and not count, so the
  f of such a variant is the file's only up to that.
* :func:`sim_fp_scene`: the target's true rows are kept as recorded; its false rows are
  removed and replaced by independent false positives, one per frame with probability
  equal to the file's per-frame rate of the frame's kind for this (scene, target) (f out of
  view, the wrong-detection rate in view), each with a score drawn from the recorded
  confident false rows' scores, at a random candidate location in view ≥ 1 m from the
  target, its box the target's size projected there (``sim``'s place box), with that map
  point when the file's rows carry map points; seeded per (scene, frame, target).
  **Kept**: true detections and their correlation, f. **Removed**: where false positives
  fall and how they repeat (look-alikes); sub-threshold false rows (never observations).
* :func:`scene_properties`: the counts that :func:`summarise` turns into r, r per bin, f,
  the in-view wrong rate and P(o | o at an adjacent pose), P(o | no o at an adjacent pose)
  over the directed pairs of frames joined by one move (``scene.next_pose``) that are in the
  same stratum, each beside its value if outcomes were independent given the stratum (the
  mean over the same pairs of the second frame's stratum rate): the strata's rates differ,
  so the two conditionals differ even for independent outcomes; a conditional above its
  independent value is correlation between views, and :func:`shuffle_scene` brings it back
  to that value.
"""
from __future__ import annotations

import copy
import math
import zlib

import numpy as np

from avskit.detection.calibrate import DISTANCE_BINS
from avskit.interfaces import SCORE_THRESHOLD

TRUE_IOU = 0.5
#: a false positive put closer than this to the target would be a detection of it (sim's rule)
MIN_FP_DISTANCE_M = 1.0
VARIANTS = ("recorded", "shuffled", "sim-fp")


class SceneRows:
    """A file's rows per pose, and what the transforms ask of the scene about them."""

    def __init__(self, data: dict, scene) -> None:
        from avskit_detectors.precomputed import image_names, stored_scale

        self.scene = scene
        self.sx, self.sy, self.W, self.H = stored_scale(scene)
        self.names = image_names(scene)
        pose_of = {n: i for i, n in enumerate(self.names)}
        self.rows: list[list[list]] = [[] for _ in range(scene.n)]
        for name, rows in data["detections"].items():
            self.rows[pose_of[name]] = [list(r) for r in rows]
        self.has_points = any(len(r) >= 8 for rows in self.rows for r in rows)

    def of(self, pose: int, tid: int) -> list[list]:
        return [r for r in self.rows[pose] if int(r[5]) == tid]

    def gt_box(self, pose: int, tid: int):
        """The target's first ground-truth box in the frame (camera pixels), or None."""
        b = self.scene.boxes_of(pose, tid)
        return tuple(float(v) for v in b[0][:4]) if len(b) else None

    def is_true(self, row, pose: int, tid: int) -> bool:
        from avskit_detectors.sim import box_iou

        gt = self.gt_box(pose, tid)
        if gt is None:
            return False
        box = (row[0] * self.sx, row[1] * self.sy, row[2] * self.sx, row[3] * self.sy)
        return box_iou(box, gt) >= TRUE_IOU

    def counts(self, row, pose: int) -> bool:
        """A confident row localised in the frame's view (see the module docstring)."""
        if row[4] < SCORE_THRESHOLD:
            return False
        if len(row) == 9 and int(row[8]) >= 0:
            return bool(self.scene.L[pose, int(row[8])])
        if len(row) >= 8:
            d = self.scene.locations - np.asarray(row[6:8], float)[None, :]
            return bool(self.scene.L[pose, int(np.argmin(np.einsum("ij,ij->i", d, d)))])
        return True

    def stratum(self, pose: int, target) -> tuple[int, int, int, int]:
        """(in view, distance bin or −1, has a ground-truth box, sees a location other than the target's)."""
        has_box = int(len(self.scene.boxes_of(pose, target.instance_id)) > 0)
        view = self.scene.L[pose]
        has_place = int(view.sum() > int(view[target.location]))
        if not self.scene.L[pose, target.location]:
            return (0, -1, has_box, has_place)
        d = float(np.hypot(*(self.scene.poses[pose, :2] - np.asarray(target.position[:2], float))))
        b = next(i for i, (lo, hi) in enumerate(zip(DISTANCE_BINS[:-1], DISTANCE_BINS[1:])) if lo <= d < hi)
        return (1, b, has_box, has_place)

    def strata(self, target) -> dict[tuple, list[int]]:
        out: dict[tuple, list[int]] = {}
        for p in range(self.scene.n):
            out.setdefault(self.stratum(p, target), []).append(p)
        return out

    def to_data(self, data: dict, variant: str, seed: int) -> dict:
        out = {k: copy.deepcopy(v) for k, v in data.items() if k != "detections"}
        out["detections"] = {name: self.rows[i] for i, name in enumerate(self.names)}
        out["transform"] = {"variant": variant, "seed": int(seed)}
        return out

    def places(self, pose: int, target) -> np.ndarray:
        """The candidate locations in view ≥ MIN_FP_DISTANCE_M from the target."""
        s = self.scene
        fov = np.flatnonzero(s.L[pose])
        if fov.size:
            d = np.hypot(*(s.locations[fov] - np.asarray(target.position[:2], float)[None, :]).T)
            fov = fov[d >= MIN_FP_DISTANCE_M]
        return fov

    def fov_place(self, pose: int, target, rng) -> int:
        """A random one of :meth:`places` (−1: none)."""
        fov = self.places(pose, target)
        return int(fov[rng.integers(fov.size)]) if fov.size else -1


def _rng(*keys: int):
    return np.random.default_rng([int(k) & 0xFFFFFFFF for k in keys])


def _crc(name: str) -> int:
    return zlib.crc32(name.encode())


# --------------------------------------------------------------------------- shuffled
def _moved(sr: SceneRows, rows: list[list], src: int, dst: int, target, rng) -> list[list]:
    """A frame's outcome for ``target``, moved from frame ``src`` to frame ``dst``."""
    tid = target.instance_id
    gt = sr.gt_box(dst, tid)
    out = []
    for r in rows:
        r = list(r)
        true = sr.is_true(r, src, tid)
        if true and gt is not None:  # the destination's own box of the target, the score kept
            r[:4] = [gt[0] / sr.sx, gt[1] / sr.sy, gt[2] / sr.sx, gt[3] / sr.sy]
        if len(r) >= 8 and r[4] >= SCORE_THRESHOLD:
            r = _same_status(sr, r, sr.counts(r, src), dst, target, true, rng)
        out.append(r)
    return out


def _same_status(sr: SceneRows, r: list, counted: bool, dst: int, target, true: bool, rng) -> list:
    """A row with a map point, its location changed (if need be) so that it is an observation
    in ``dst`` exactly when it was one where it was recorded."""
    s = sr.scene
    if sr.counts(r, dst) == counted:
        return r
    if counted:  # to a place in view: the target's location for a true row, else a random one
        loc = target.location if true and s.L[dst, target.location] else sr.fov_place(dst, target, rng)
        if loc < 0:  # no place ≥ 1 m from the target: any other location in view
            near = np.flatnonzero(s.L[dst] & (np.arange(s.k) != target.location))
            loc = int(near[rng.integers(near.size)]) if near.size else -1
    else:  # out of view again: the nearest location outside it
        out = np.flatnonzero(~s.L[dst])
        if not out.size:
            return r
        d = s.locations[out] - np.asarray(r[6:8], float)[None, :]
        loc = int(out[np.argmin(np.einsum("ij,ij->i", d, d))])
    if loc < 0:
        return r
    xy = s.locations[loc] if not true else r[6:8]  # a true row keeps its map point
    return r[:6] + [float(xy[0]), float(xy[1]), int(loc)]


def shuffle_scene(data: dict, scene, seed: int = 0) -> dict:
    """The file with every target's outcomes permuted among the frames of each stratum."""
    sr = SceneRows(data, scene)
    new = [[r for r in rows if int(r[5]) not in scene.targets] for rows in sr.rows]
    for tid in sorted(scene.targets):
        target = scene.targets[tid]
        for key, poses in sorted(sr.strata(target).items()):
            rng = _rng(seed, _crc(scene.name), tid, key[0], key[1] + 1, key[2], key[3])
            perm = rng.permutation(len(poses))
            for dst, i in zip(poses, perm):
                src = poses[int(i)]
                new[dst] += _moved(sr, sr.of(src, tid), src, dst, target, rng)
    sr.rows = new
    return sr.to_data(data, "shuffled", seed)


# --------------------------------------------------------------------------- sim-fp
def false_rates(sr: SceneRows, target) -> tuple[dict[int, float], list[float]]:
    """{in view: per-frame rate of a counted false row} and the confident false rows' scores."""
    tid = target.instance_id
    frames, hits, scores = {0: 0, 1: 0}, {0: 0, 1: 0}, []
    for p in range(sr.scene.n):
        v = int(sr.scene.L[p, target.location])
        false = [r for r in sr.of(p, tid) if not sr.is_true(r, p, tid)]
        frames[v] += 1
        hits[v] += any(sr.counts(r, p) for r in false)
        scores += [float(r[4]) for r in false if r[4] >= SCORE_THRESHOLD]
    return {v: hits[v] / frames[v] if frames[v] else 0.0 for v in (0, 1)}, scores


def _fp_row(sr: SceneRows, pose: int, target, score: float, rng) -> list:
    """One false positive in the frame: at a place in view when there is one (sim's box)."""
    from avskit_detectors.sim import _place_box

    s = sr.scene
    loc = sr.fov_place(pose, target, rng)
    box = None
    if loc >= 0:
        box = _place_box(s, pose, s.locations[loc], target, float(target.position[2]))
    if box is None:  # no place in view: a random box of a tenth of the image
        w, h = s.camera.width / 10, s.camera.height / 10
        x0, y0 = rng.uniform(0, s.camera.width - w - 1), rng.uniform(0, s.camera.height - h - 1)
        box = (x0, y0, x0 + w, y0 + h)
    row = [box[0] / sr.sx, box[1] / sr.sy, box[2] / sr.sx, box[3] / sr.sy, float(score), int(target.instance_id)]
    if sr.has_points and loc >= 0:
        row += [float(s.locations[loc, 0]), float(s.locations[loc, 1]), loc]
    return row


def sim_fp_scene(data: dict, scene, seed: int = 0) -> dict:
    """The file with every target's false rows replaced by independent false positives."""
    sr = SceneRows(data, scene)
    new = [[r for r in rows if int(r[5]) not in scene.targets] for rows in sr.rows]
    pool_all = [s for t in scene.targets.values() for s in false_rates(sr, t)[1]] or [SCORE_THRESHOLD]
    for tid in sorted(scene.targets):
        target = scene.targets[tid]
        rate, pool = false_rates(sr, target)
        pool = pool or pool_all
        for p in range(scene.n):
            new[p] += [r for r in sr.of(p, tid) if sr.is_true(r, p, tid)]
            rng = _rng(seed, _crc(scene.name), p, tid)
            if rng.random() < rate[int(scene.L[p, target.location])]:
                new[p].append(_fp_row(sr, p, target, float(pool[rng.integers(len(pool))]), rng))
    sr.rows = new
    return sr.to_data(data, "sim-fp", seed)


def transform(variant: str, data: dict, scene, seed: int = 0) -> dict:
    if variant == "recorded":
        return data
    if variant == "shuffled":
        return shuffle_scene(data, scene, seed)
    if variant == "sim-fp":
        return sim_fp_scene(data, scene, seed)
    raise ValueError(f"unknown variant {variant!r} (known: {', '.join(VARIANTS)})")


# --------------------------------------------------------------------------- properties
def _outcomes(sr: SceneRows, target) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pose: o (a counted row), a counted true row, a counted false row."""
    tid, n = target.instance_id, sr.scene.n
    det, tru, fal = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    for p in range(n):
        for r in sr.of(p, tid):
            if sr.counts(r, p):
                det[p] = True
                if sr.is_true(r, p, tid):
                    tru[p] = True
                else:
                    fal[p] = True
    return det, tru, fal


def empty_counts() -> dict:
    nb = len(DISTANCE_BINS) - 1
    return {"in_view": 0, "true": 0, "out_of_view": 0, "detected_out": 0, "false_in": 0,
            "bin_frames": [0] * nb, "bin_true": [0] * nb,
            "after_o": 0, "after_o_o": 0, "after_miss": 0, "after_miss_o": 0,
            "after_o_indep": 0.0, "after_miss_indep": 0.0}


def scene_properties(data: dict, scene, counts: dict | None = None) -> dict:
    """Add one scene's counts (module docstring) to ``counts`` (new if None); returns it."""
    c = counts if counts is not None else empty_counts()
    sr = SceneRows(data, scene)
    nxt = scene.next_pose
    for tid in sorted(scene.targets):
        target = scene.targets[tid]
        det, tru, fal = _outcomes(sr, target)
        key = [sr.stratum(p, target) for p in range(scene.n)]
        rate = {k: float(np.mean(det[ps])) for k, ps in sr.strata(target).items()}
        for p in range(scene.n):
            if key[p][0]:
                c["in_view"] += 1
                c["true"] += int(tru[p])
                c["false_in"] += int(fal[p])
                c["bin_frames"][key[p][1]] += 1
                c["bin_true"][key[p][1]] += int(tru[p])
            else:
                c["out_of_view"] += 1
                c["detected_out"] += int(det[p])
            for q in set(int(v) for v in nxt[p] if v >= 0 and v != p):
                if key[q] == key[p]:
                    side = "after_o" if det[p] else "after_miss"
                    c[side] += 1
                    c[side + "_o"] += int(det[q])
                    c[side + "_indep"] += rate[key[q]]
    return c


def _ratio(a: int, b: int) -> float:
    return a / b if b else math.nan


def summarise(c: dict) -> dict:
    """r, r per distance bin, f, the in-view wrong rate and the adjacency conditionals."""
    bins = [{"min": lo, "max": None if math.isinf(hi) else hi, "frames": n, "recall": _ratio(t, n)}
            for lo, hi, n, t in zip(DISTANCE_BINS[:-1], DISTANCE_BINS[1:], c["bin_frames"], c["bin_true"])]
    return {"recall": _ratio(c["true"], c["in_view"]), "fp_rate": _ratio(c["detected_out"], c["out_of_view"]),
            "fp_rate_in_view": _ratio(c["false_in"], c["in_view"]),
            "p_o_after_o": _ratio(c["after_o_o"], c["after_o"]),
            "p_o_after_miss": _ratio(c["after_miss_o"], c["after_miss"]),
            "p_o_after_o_indep": _ratio(c["after_o_indep"], c["after_o"]),
            "p_o_after_miss_indep": _ratio(c["after_miss_indep"], c["after_miss"]),
            "pairs": c["after_o"] + c["after_miss"], "recall_by_distance": bins}
