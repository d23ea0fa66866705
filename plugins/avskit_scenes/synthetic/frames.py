"""Lazy rendered frames of a synthetic scene (:class:`avskit.scene.FrameSource`)."""
from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import replace

import numpy as np

from avskit.scene import Camera

from avskit_scenes.synthetic.layout import Layout


class BoxScaling:
    """Maps boxes between the Scene camera's full-resolution pixels and the stored frames'.

    Subclasses set ``box_scale = (W / camera.width, H / camera.height)``.
    """

    box_scale: tuple[float, float]

    def _scaled(self, boxes: np.ndarray, fx: float, fy: float) -> np.ndarray:
        b = np.array(boxes, dtype=float, copy=True).reshape(-1, np.shape(boxes)[-1] if np.ndim(boxes) else 4)
        b[:, [0, 2]] *= fx
        b[:, [1, 3]] *= fy
        return b

    def to_image_boxes(self, boxes: np.ndarray) -> np.ndarray:
        """Full-resolution boxes (m, ≥4) → float boxes in stored-frame pixels."""
        return self._scaled(boxes, self.box_scale[0], self.box_scale[1])

    def to_full_boxes(self, boxes: np.ndarray) -> np.ndarray:
        """Stored-frame boxes → full-resolution (Scene camera) pixels."""
        return self._scaled(boxes, 1.0 / self.box_scale[0], 1.0 / self.box_scale[1])


def full_to_image_boxes(boxes, full_size: tuple[int, int], image_size: tuple[int, int]) -> np.ndarray:
    """Integer boxes at ``full_size`` pixels → the integer boxes that cover them at ``image_size``.

    Inclusive pixel boxes (AVD's ``[xmin, ymin, xmax, ymax, ...]``; columns after the fourth are
    kept). A full-resolution pixel ``x`` spans ``[x, x + 1)``; the image box is the smallest one
    whose pixels cover that span, clipped to the image, so it always lies inside the image.
    Exact integer arithmetic: the identity when the sizes are equal.
    """
    b = np.array(boxes, dtype=np.int64, copy=True).reshape(-1, np.shape(boxes)[-1] if np.size(boxes) else 6)
    (FW, FH), (W, H) = (int(v) for v in full_size), (int(v) for v in image_size)
    if (FW, FH) == (W, H) or not len(b):
        return b
    b[:, 0] = (b[:, 0] * W) // FW
    b[:, 1] = (b[:, 1] * H) // FH
    b[:, 2] = -((-(b[:, 2] + 1) * W) // FW) - 1
    b[:, 3] = -((-(b[:, 3] + 1) * H) // FH) - 1
    b[:, [0, 2]] = np.clip(b[:, [0, 2]], 0, W - 1)
    b[:, [1, 3]] = np.clip(b[:, [1, 3]], 0, H - 1)
    return b


def image_to_full_boxes(boxes, image_size: tuple[int, int], full_size: tuple[int, int]) -> np.ndarray:
    """Integer boxes in ``image_size`` pixels → integer boxes spanning the same area at ``full_size``.

    The inverse of :func:`full_to_image_boxes` up to the resolution lost in the image: the
    pixel edges are scaled and rounded (``xmin`` from the left edge, ``xmax`` from the right).
    """
    b = np.array(boxes, dtype=np.int64, copy=True).reshape(-1, np.shape(boxes)[-1] if np.size(boxes) else 6)
    (W, H), (FW, FH) = (int(v) for v in image_size), (int(v) for v in full_size)
    if (FW, FH) == (W, H) or not len(b):
        return b
    f = b[:, :4].astype(float)
    b[:, 0] = np.round(f[:, 0] * FW / W)
    b[:, 1] = np.round(f[:, 1] * FH / H)
    b[:, 2] = np.round((f[:, 2] + 1) * FW / W) - 1
    b[:, 3] = np.round((f[:, 3] + 1) * FH / H) - 1
    return b


class SyntheticFrames(BoxScaling):
    """BGR + depth per pose rendered on demand from the layout (small LRU cache).

    Frames are ``image_size`` (default 320×180), smaller than the scene's camera
    (``full_camera``: AVD's 1920×1080, in which GT boxes are given): ``camera`` is the
    camera scaled to the frames, ``box_scale`` = (sx, sy) maps full-resolution boxes to
    frame pixels, ``scale`` = 1 / sx — the same attributes as
    :class:`avskit_scenes.avd.frames.AVDFrames`. Same renderer as the AVD writer uses.
    """

    def __init__(self, layout: Layout, camera: Camera, poses: np.ndarray,
                 image_size: tuple[int, int] = (320, 180), cache_size: int = 64) -> None:
        self.layout = layout
        self.full_camera = camera
        self.poses = np.asarray(poses, dtype=np.float64)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.camera = camera.scaled(*self.image_size)
        #: (sx, sy): full-resolution box → frame pixels (as :class:`avskit_scenes.avd.frames.AVDFrames`)
        self.box_scale = (self.image_size[0] / camera.width, self.image_size[1] / camera.height)
        #: full-resolution pixels per frame pixel
        self.scale = camera.width / self.image_size[0]
        self._cache: OrderedDict[int, tuple] = OrderedDict()
        self._cache_size = cache_size
        self._views: dict[int, list[np.ndarray]] = {}

    def _render(self, pose: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(bgr, depth mm, instance ids) of one pose as these frames store it (here: the render)."""
        from avskit_scenes.synthetic.render import render

        return render(self.layout, self.full_camera, self.poses[pose], self.image_size)

    def frame(self, pose: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(bgr, depth mm, instance ids) of one pose (the last few kept)."""
        pose = int(pose)
        hit = self._cache.get(pose)
        if hit is None:
            hit = self._cache[pose] = self._render(pose)
            if len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(pose)
        return hit

    def bgr(self, pose: int) -> np.ndarray:
        return self.frame(pose)[0]

    def depth(self, pose: int) -> np.ndarray:
        return self.frame(pose)[1]

    def instance_ids(self, pose: int) -> np.ndarray:
        return self.frame(pose)[2]

    @property
    def max_crop_scale(self) -> float:
        """The largest ``scale`` of :meth:`crop`: the camera's resolution over the frames'."""
        return min(self.full_camera.width / self.image_size[0], self.full_camera.height / self.image_size[1])

    def crop(self, pose: int, box, scale: float) -> np.ndarray:
        """BGR (h, w, 3) of ``box`` (stored-frame pixels, inclusive) in the frame at ``scale`` × its size.

        Ray-cast at the camera scaled to that size, only over the window
        (:func:`avskit_scenes.synthetic.crops.crop_window`): exactly that window of
        ``render(layout, camera, pose, scaled size)``. Memoised (read-only arrays)."""
        from avskit_scenes.synthetic.crops import CropCache, crop_window, render_crop, scaled_size

        pose = _pose_index(pose, len(self.poses))
        size = scaled_size(self.image_size, scale, self.max_crop_scale)
        window = crop_window(box, self.image_size, size)
        cache = self.__dict__.setdefault("_crops", CropCache())
        return cache.get((pose, size, window),
                         lambda: render_crop(self.layout, self.full_camera, self.poses[pose], size, window))

    def target_views(self, instance_id: int) -> list[np.ndarray]:
        """Close-up BGR crops of the object (:func:`target_views`: the turntable's in the camera world)."""
        iid = int(instance_id)
        if iid not in self._views:
            self._views[iid] = target_views(self.layout, self.full_camera, iid)
        return [v.copy() for v in self._views[iid]]


def _pose_index(pose, n: int) -> int:
    from avskit.errors import SceneError

    try:
        i = int(pose)
    except (TypeError, ValueError):
        raise SceneError(f"a pose must be an integer index, got {pose!r}") from None
    if not 0 <= i < n:
        raise SceneError(f"pose {i} is outside 0..{n - 1}")
    return i


def target_views(layout: Layout, camera: Camera, instance_id: int, n_views: int = 2,
                 image_size: tuple[int, int] = (320, 180), pad: int = 4) -> list[np.ndarray]:
    """Close-up crops of one object, the views a target-driven detector is given.

    In the ``camera`` world: the product's turntable views (:func:`.turntable.turntable_views`),
    the same in every scene (``camera``, ``n_views`` and ``image_size`` are the turntable's own).
    In ``v1``: the camera is put at the object's height, at a distance where the object fills ~60 % of
    the image height, on 8 azimuths around it; the ``n_views`` views showing most of the
    object (at least 90° apart where possible) are cropped to the object's pixels + ``pad``.
    """
    from avskit_scenes.synthetic.render import render

    if layout.world == "camera":
        from avskit_scenes.synthetic.turntable import turntable_views

        present = any(o.instance_id == instance_id for o in layout.objects())
        return turntable_views(instance_id) if present else []
    obj = next((o for o in layout.objects() if o.instance_id == instance_id), None)
    if obj is None:
        return []
    c = np.asarray(obj.center, float)
    size = np.asarray(obj.size, float)
    d = max(0.3, float(size.max()) / 0.6)
    cam = replace(camera, mount_height=float(c[2] + 0.02))
    scored = []
    for k in range(8):
        a = k * math.pi / 4 + math.pi / 8
        pose = (c[0] - d * math.cos(a), c[1] - d * math.sin(a), a)
        bgr, _, ids = render(layout, cam, pose, image_size)
        m = ids == instance_id
        scored.append((int(m.sum()), a, bgr, m))
    scored.sort(key=lambda s: -s[0])
    chosen = []
    for s in scored:
        if s[0] == 0:
            break
        if all(abs((s[1] - t[1] + math.pi) % (2 * math.pi) - math.pi) >= math.pi / 2 - 1e-6 for t in chosen):
            chosen.append(s)
        if len(chosen) == n_views:
            break
    for s in scored:  # fewer than n well-separated views: take the next best
        if len(chosen) >= n_views or s[0] == 0:
            break
        if all(s is not t for t in chosen):
            chosen.append(s)
    out = []
    for _, _, bgr, m in chosen:
        rr, cc = np.nonzero(m)
        r0, r1 = max(rr.min() - pad, 0), min(rr.max() + pad + 1, bgr.shape[0])
        c0, c1 = max(cc.min() - pad, 0), min(cc.max() + pad + 1, bgr.shape[1])
        out.append(np.ascontiguousarray(bgr[r0:r1, c0:c1]))
    return out
