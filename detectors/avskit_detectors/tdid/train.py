"""Training TDID on scenes with frames and target views (``avskit detectors train tdid``).

Samples: (scene, pose, target). With probability ``positive_fraction`` (0.6, as TDID)
a frame that shows the target (a GT box at least ``min_box_px`` on its smaller side at
the network's input size), else a frame of the same scene that does not. Target views are
augmented (crop, ±30° rotation, illumination, flip); scene frames get illumination
jitter and horizontal flips. Loss: RPN cross-entropy + 10 × smooth-L1 (:func:`rpn_loss`),
plus the cross-entropy of the anchors on the other targets in the frame, as background
(:func:`batch_loss`; this is what teaches the target's identity).
The optimiser defaults to Adam (lr 1e-3), which trains the small backbone on a CPU in
minutes; ``optimizer="sgd"`` with lr 1e-4, momentum 0.9, weight decay 5e-4 is the paper's.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
import torch

from avskit.errors import AvskitError

from .core import normalise, resize_frame, square_view
from .model import TDID, box_iou, make_config, rpn_loss, rpn_targets


@dataclass
class Sample:
    scene: int
    pose: int
    target: int
    boxes: np.ndarray  # (m, 4) float, network-input pixels


@dataclass
class TrainData:
    """Frames resized to the network's input, views and sample lists, held in memory."""

    frames: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    views: dict[tuple[int, int], list[np.ndarray]] = field(default_factory=dict)
    positives: list[Sample] = field(default_factory=list)
    negatives: dict[tuple[int, int], list[int]] = field(default_factory=dict)  # (scene, target) → poses
    #: (scene, pose) → every target's boxes in that frame (network-input pixels)
    frame_boxes: dict[tuple[int, int], dict[int, np.ndarray]] = field(default_factory=dict)

    def others(self, scene: int, pose: int, target: int) -> np.ndarray:
        """(m, 4) boxes of the *other* targets in a frame: the negatives that teach identity."""
        boxes = [b for t, b in self.frame_boxes.get((scene, pose), {}).items() if t != target]
        return np.concatenate(boxes) if boxes else np.zeros((0, 4))


def collect(scenes, cfg: dict, *, min_box_px: float = 5.0, max_frames_per_scene: int | None = None,
            rng: np.random.Generator | None = None, log=None) -> TrainData:
    """Read (and resize) the frames of ``scenes`` and build the sample lists."""
    rng = rng or np.random.default_rng(0)
    data = TrainData()
    width = cfg["image_width"]
    for si, scene in enumerate(scenes):
        if scene.frames is None:
            raise AvskitError(f"training tdid needs images, but scene {scene.name!r} has no frames")
        poses = np.arange(scene.n)
        if max_frames_per_scene and scene.n > max_frames_per_scene:
            # keep every frame that shows a target, fill up with others
            shows = np.array([len(b) > 0 for b in scene.gt_boxes])
            pos, neg = poses[shows], poses[~shows]
            pos = rng.choice(pos, min(len(pos), max_frames_per_scene), replace=False)
            neg = rng.choice(neg, min(len(neg), max(0, max_frames_per_scene - len(pos))), replace=False)
            poses = np.sort(np.concatenate([pos, neg]))
        for tid in scene.targets:
            views = scene.frames.target_views(tid)
            if views:
                data.views[(si, tid)] = [np.ascontiguousarray(v[..., :3]) for v in views]
        t0 = time.time()
        for p in poses:
            img, _ = resize_frame(np.asarray(scene.frames.bgr(int(p))), width)
            data.frames[(si, int(p))] = img
            fs = img.shape[1] / scene.camera.width  # frame may be stored smaller than the camera
            for tid in scene.targets:
                if (si, tid) not in data.views:
                    continue
                b = scene.boxes_of(int(p), tid)
                if len(b):
                    bx = b[:, :4].astype(np.float64) * fs
                    bx[:, 2:] += fs  # inclusive pixel boxes → continuous extent
                    data.frame_boxes.setdefault((si, int(p)), {})[tid] = bx
                    small = np.minimum(bx[:, 2] - bx[:, 0], bx[:, 3] - bx[:, 1])
                    if (small >= min_box_px).any():
                        data.positives.append(Sample(si, int(p), tid, bx[small >= min_box_px]))
                else:
                    data.negatives.setdefault((si, tid), []).append(int(p))
        if log:
            log(f"  {scene.name}: {len(poses)} frames read in {time.time() - t0:.1f}s")
    if not data.positives:
        raise AvskitError("no training sample: no frame shows a target with views at a usable size")
    return data


def augment_view(view: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Random crop (85–100 %), rotation ±30°, illumination, horizontal flip."""
    h, w = view.shape[:2]
    ch, cw = int(h * rng.uniform(0.85, 1.0)), int(w * rng.uniform(0.85, 1.0))
    y0, x0 = rng.integers(0, h - ch + 1), rng.integers(0, w - cw + 1)
    v = view[y0:y0 + ch, x0:x0 + cw]
    ang = rng.uniform(-30, 30)
    m = cv2.getRotationMatrix2D((cw / 2, ch / 2), ang, 1.0)
    cos, sin = abs(m[0, 0]), abs(m[0, 1])
    nw, nh = int(ch * sin + cw * cos), int(ch * cos + cw * sin)
    m[0, 2] += nw / 2 - cw / 2
    m[1, 2] += nh / 2 - ch / 2
    v = cv2.warpAffine(v, m, (nw, nh), borderValue=(0, 0, 0))
    v = _illum(v, rng)
    if rng.random() < 0.5:
        v = v[:, ::-1]
    return np.ascontiguousarray(v)


def _illum(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    gain = rng.uniform(0.7, 1.3) * rng.uniform(0.9, 1.1, 3)
    off = rng.uniform(-20, 20)
    return np.clip(img.astype(np.float32) * gain + off, 0, 255).astype(np.uint8)


def _crop(img: np.ndarray, boxes: np.ndarray, size, rng: np.random.Generator, others=None):
    """A random (w, h) crop; for a positive, one that contains one of its boxes (when it fits).

    Returns the crop and ``boxes`` in it (those keeping half their area); with ``others``,
    also those boxes in the crop.
    """
    h, w = img.shape[:2]
    cw, ch = min(int(size[0]), w), min(int(size[1]), h)
    if len(boxes):
        b = boxes[rng.integers(len(boxes))]
        lo_x, hi_x = max(0, int(np.ceil(b[2])) - cw), min(w - cw, int(b[0]))
        lo_y, hi_y = max(0, int(np.ceil(b[3])) - ch), min(h - ch, int(b[1]))
        x0 = rng.integers(lo_x, hi_x + 1) if hi_x >= lo_x else int(np.clip((b[0] + b[2] - cw) / 2, 0, w - cw))
        y0 = rng.integers(lo_y, hi_y + 1) if hi_y >= lo_y else int(np.clip((b[1] + b[3] - ch) / 2, 0, h - ch))
    else:
        x0, y0 = rng.integers(0, w - cw + 1), rng.integers(0, h - ch + 1)
    out = img[y0:y0 + ch, x0:x0 + cw]
    shifted = _shift(boxes, x0, y0, cw, ch)
    return (out, shifted) if others is None else (out, shifted, _shift(others, x0, y0, cw, ch))


def _shift(boxes: np.ndarray, x0: int, y0: int, cw: int, ch: int) -> np.ndarray:
    """Boxes in a crop at (x0, y0) of size (cw, ch): clipped, dropped if under half inside."""
    if not len(boxes):
        return boxes
    nb = boxes - np.array([x0, y0, x0, y0], dtype=float)
    cl = np.stack([nb[:, 0].clip(0, cw), nb[:, 1].clip(0, ch), nb[:, 2].clip(0, cw), nb[:, 3].clip(0, ch)], 1)
    area = lambda q: (q[:, 2] - q[:, 0]).clip(0) * (q[:, 3] - q[:, 1]).clip(0)  # noqa: E731
    return cl[area(cl) >= 0.5 * area(nb)]


def _flip(boxes: np.ndarray, w: int) -> np.ndarray:
    return np.stack([w - boxes[:, 2], boxes[:, 1], w - boxes[:, 0], boxes[:, 3]], axis=1) if len(boxes) else boxes


def make_batch(data: TrainData, cfg: dict, batch: int, rng: np.random.Generator, *,
               positive_fraction: float = 0.6, augment: bool = True, crop=None,
               other_object_negatives: float = 0.0):
    """(images (B,3,H,W), views (B,T,3,s,s), GT boxes (m,4) per image, other targets' boxes per image).

    ``crop`` = (w, h): train on random crops of that size (a positive's crop contains its
    box): the network is fully convolutional, so it runs on whole frames at test time.
    ``other_object_negatives``: the fraction of negatives that are a frame showing another
    target (crop around it) given this target's views (a frame that does not show it).
    """
    imgs, views, gts, others = [], [], [], []
    keys = [k for k in data.negatives if k in data.views and data.negatives[k]]
    for _ in range(batch):
        anchor_boxes = np.zeros((0, 4))
        if rng.random() < positive_fraction or not keys:
            s = data.positives[rng.integers(len(data.positives))]
            si, pose, tid, boxes = s.scene, s.pose, s.target, s.boxes.copy()
        else:
            si, tid = keys[rng.integers(len(keys))]
            negs = data.negatives[(si, tid)]
            pose, boxes = negs[rng.integers(len(negs))], np.zeros((0, 4))
            if other_object_negatives > 0 and rng.random() < other_object_negatives:
                # a frame showing another object, cropped around it, with this target's views:
                # teaches the target's identity (not only objectness)
                o = data.positives[rng.integers(len(data.positives))]
                cands = [k for k in keys if k[0] == o.scene and k[1] != o.target]
                if cands:
                    k = cands[rng.integers(len(cands))]
                    if o.pose in _neg_set(data, k):
                        si, tid = k
                        pose, anchor_boxes = o.pose, o.boxes
        img = data.frames[(si, pose)]
        other = data.others(si, pose, tid)
        if crop is not None:
            if len(boxes) == 0 and len(anchor_boxes):
                img, _, other = _crop(img, anchor_boxes, crop, rng, other)
            else:
                img, boxes, other = _crop(img, boxes, crop, rng, other)
        if augment:
            img = _illum(img, rng)
            if rng.random() < 0.5:
                img = img[:, ::-1]
                boxes, other = _flip(boxes, img.shape[1]), _flip(other, img.shape[1])
        vs = data.views[(si, tid)]
        pick = rng.choice(len(vs), cfg["n_views"], replace=len(vs) < cfg["n_views"])
        tv = [augment_view(vs[i], rng) if augment else vs[i] for i in pick]
        imgs.append(normalise(np.ascontiguousarray(img)))
        views.append(torch.stack([normalise(square_view(v, cfg["target_size"])) for v in tv]))
        gts.append(torch.as_tensor(boxes, dtype=torch.float32).reshape(-1, 4))
        others.append(torch.as_tensor(other, dtype=torch.float32).reshape(-1, 4))
    return torch.stack(imgs), torch.stack(views), gts, others


def _neg_set(data: TrainData, key) -> set:
    cache = data.__dict__.setdefault("_neg_sets", {})
    if key not in cache:
        cache[key] = set(data.negatives.get(key, ()))
    return cache[key]


def batch_loss(model: TDID, imgs: torch.Tensor, views: torch.Tensor, gts: list[torch.Tensor],
               others: list[torch.Tensor] | None = None, generator: torch.Generator | None = None,
               hard_negatives: int = 0, hard_weight: float = 1.0, other_weight: float = 1.0) -> torch.Tensor:
    """Mean per-image :func:`rpn_loss`, plus two identity terms.

    ``others`` (the other targets' boxes in each image): ``other_weight`` × the mean CE of
    the anchors that would be positives of another object (IoU ≥ 0.5 with its box, < 0.3
    with the target's), labelled background. Random anchor sampling draws them rarely, so
    without this term the network learns "an object is here", not "this object".
    ``hard_negatives`` > 0: ``hard_weight`` × the mean CE of that many highest-scoring
    non-target anchors (IoU < 0.3) per image (online hard-negative mining).
    """
    cls, box = model(imgs, views)
    hf, wf = model.feature_shape
    anchors = model.anchors(hf, wf)
    losses = []
    for i, gt in enumerate(gts):
        labels, reg = rpn_targets(anchors, gt, generator=generator)
        loss = rpn_loss(cls[i], box[i], labels, reg)
        other = others[i] if others is not None else None
        if other_weight > 0 and other is not None and other.numel():
            on_other = box_iou(anchors, other).max(dim=1).values >= 0.5
            if gt.numel():
                on_other &= box_iou(anchors, gt).max(dim=1).values < 0.3
            if on_other.any():
                ce_other = -torch.log_softmax(cls[i][on_other], dim=1)[:, 0]
                loss = loss + other_weight * ce_other.mean()
        if hard_negatives > 0:
            # online hard-negative mining: the CE of the top-scoring anchors that are not
            # the target (other objects score high when identity is not learnt)
            neg = torch.ones(anchors.shape[0], dtype=torch.bool)
            if gt.numel():
                neg = box_iou(anchors, gt).max(dim=1).values < 0.3
            ce_neg = -torch.log_softmax(cls[i][neg], dim=1)[:, 0]
            k = min(int(hard_negatives), ce_neg.numel())
            if k:
                loss = loss + hard_weight * ce_neg.topk(k).values.mean()
        losses.append(loss)
    return torch.stack(losses).mean()


def make_optimizer(model: TDID, optimizer: str = "adam", lr: float | None = None):
    if optimizer == "sgd":
        return torch.optim.SGD(model.parameters(), lr=lr or 1e-4, momentum=0.9, weight_decay=5e-4)
    if optimizer == "adam":
        return torch.optim.Adam(model.parameters(), lr=lr or 1e-3, weight_decay=1e-5)
    raise AvskitError(f"unknown optimizer {optimizer!r}; use adam or sgd")


def initial_model(cfg: dict, init: TDID | None = None) -> TDID:
    """A network with config ``cfg`` and, if given, the weights of ``init``.

    ``cfg`` may change what no weight's shape depends on (input width, view size, target
    grid): the fine-tuned network is saved, and run, with ``cfg``, not with the initial
    checkpoint's config. ValueError if the weights do not fit."""
    model = TDID(cfg)
    if init is not None:
        try:
            model.load_state_dict(init.state_dict())
        except RuntimeError as exc:
            raise ValueError(f"the initial checkpoint does not fit the config: {str(exc).splitlines()[0]}") from None
    return model


def train(scenes, config: str | dict = "small", *, epochs: float = 5.0, batch: int = 5, lr: float | None = None,
          optimizer: str = "adam", seed: int = 0, max_minutes: float | None = None,
          max_frames_per_scene: int | None = None, log=print, init: TDID | None = None,
          crop: tuple[int, int] | None = (192, 128), schedule: bool = True, hard_negatives: int = 0,
          hard_weight: float = 1.0, other_object_negatives: float = 0.0,
          other_weight: float = 1.0) -> tuple[TDID, dict]:
    """Train a TDID on ``scenes``; returns the model (eval mode) and a training record.

    One epoch = ``len(positives) / positive_fraction`` samples. The learning rate warms up
    over 5 % of training, then follows a cosine to 0 (``schedule``); progress is the larger
    of the step fraction and, with ``max_minutes``, the time fraction — so a time budget
    still ends with a decayed learning rate (the record says when it stopped early).
    """
    cfg = make_config(config)
    model = initial_model(cfg, init)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    t0 = time.time()
    log(f"reading frames of {len(scenes)} scenes …")
    data = collect(scenes, cfg, max_frames_per_scene=max_frames_per_scene, rng=rng, log=log)
    n_frames = len(data.frames)
    log(f"{n_frames} frames, {len(data.positives)} positive samples, read in {time.time() - t0:.0f}s")
    model.train()
    opt = make_optimizer(model, optimizer, lr)
    per_epoch = max(1, int(math.ceil(len(data.positives) / 0.6 / batch)))
    total = max(1, int(round(epochs * per_epoch)))
    base_lr = opt.param_groups[0]["lr"]
    budget = None if max_minutes is None else max_minutes * 60.0
    t1 = time.time()
    history, run = [], []
    stopped = False
    step = 0
    log_every = max(1, min(per_epoch // 4, 50))
    while step < total:
        # progress = the larger of steps done and time used: warm-up 5 %, then cosine decay
        frac = step / total if budget is None else max(step / total, (time.time() - t1) / budget)
        if frac >= 1.0:
            stopped = True
            log(f"stopping after {step} steps: --max-minutes {max_minutes} reached")
            break
        if schedule:
            for g in opt.param_groups:
                g["lr"] = base_lr * min(1.0, (frac + 1e-3) / 0.05) * 0.5 * (1.0 + math.cos(math.pi * frac))
        step += 1
        imgs, views, gts, others = make_batch(data, cfg, batch, rng, crop=crop,
                                              other_object_negatives=other_object_negatives)
        loss = batch_loss(model, imgs, views, gts, others, generator=gen, hard_negatives=hard_negatives,
                          hard_weight=hard_weight, other_weight=other_weight)
        opt.zero_grad()
        loss.backward()
        opt.step()
        run.append(float(loss.detach()))
        if step % log_every == 0 or step == total:
            el = time.time() - t1
            history.append({"step": step, "epoch": round(step / per_epoch, 3), "loss": round(float(np.mean(run)), 4),
                            "lr": opt.param_groups[0]["lr"], "seconds": round(el, 1)})
            log(f"step {step}/{total} epoch {step / per_epoch:.2f} loss {np.mean(run):.4f} "
                f"lr {opt.param_groups[0]['lr']:.2e} ({el:.0f}s, {el / step:.2f}s/step)")
            run = []
    model.eval()
    record = {"config": cfg, "epochs": epochs, "steps": step, "steps_planned": total, "batch": batch,
              "optimizer": optimizer, "lr": base_lr, "seed": seed, "crop": list(crop) if crop else None,
              "hard_negatives": hard_negatives, "hard_weight": hard_weight,
              "other_object_negatives": other_object_negatives, "other_weight": other_weight, "stopped_early": stopped, "frames": n_frames, "positives": len(data.positives),
              "train_seconds": round(time.time() - t1, 1), "read_seconds": round(t1 - t0, 1),
              "scenes": [s.name for s in scenes], "history": history}
    return model, record
