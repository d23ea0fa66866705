"""High-resolution crops of a frame around a box (the optional ``crop`` of :class:`avskit.scene.FrameSource`).

A crop at scale ``s`` is a window of the frame as it would be stored at ``s`` × its size:
the stored frame is W × H pixels, the scaled one ``round(s·W) × round(s·H)`` (the Scene's
camera scaled to that size, :meth:`avskit.scene.Camera.scaled`), and the window is the
smallest one of the scaled frame's pixels that covers the box's stored pixels
(:func:`crop_window`). The synthetic frames ray-cast only that window at the scaled camera
(:func:`avskit_scenes.render.render` with ``rect``): every pixel is computed on its own, so
the crop is exactly the window of a full render at that size. AVD frames cut it from the
full-size image on disk (:class:`avskit_scenes.avd_frames.AVDFrames`).

Results are memoised per frame source in a small LRU (:class:`CropCache`), as frames are.
"""
from __future__ import annotations

import math
from collections import OrderedDict

import numpy as np

from avskit.errors import SceneError

#: crops kept per frame source (a crop of a 1920×1080 frame around a 60 px box is ~50 kB)
CROP_CACHE_SIZE = 256


def scaled_size(image_size: tuple[int, int], scale: float, max_scale: float) -> tuple[int, int]:
    """(W', H') = round(scale × (W, H)); :class:`SceneError` for a scale outside (0, max_scale]."""
    try:
        s = float(scale)
    except (TypeError, ValueError):
        raise SceneError(f"crop scale must be a number, got {scale!r}") from None
    if not (math.isfinite(s) and s > 0):
        raise SceneError(f"crop scale must be a positive number, got {scale!r}")
    if s > max_scale * (1 + 1e-9):
        raise SceneError(f"crop scale {s:g} is above what these frames can give ({max_scale:g} × the stored "
                         f"{image_size[0]}×{image_size[1]} frames: the camera's resolution)")
    W, H = int(image_size[0]), int(image_size[1])
    return max(1, int(round(W * s))), max(1, int(round(H * s)))


def crop_window(box, image_size: tuple[int, int], size: tuple[int, int]) -> tuple[int, int, int, int]:
    """(r0, r1, c0, c1), half-open, in pixels of the frame at ``size``, covering ``box``.

    ``box`` = (x0, y0, x1, y1) in stored-frame pixels, inclusive (AVD's convention; floats
    allowed): it spans ``[x0, x1 + 1) × [y0, y1 + 1)``, which at ``size`` is
    ``[x0·fx, (x1 + 1)·fx)`` with fx = W' / W, rounded outwards and clipped to the frame.
    An integer box and an integer scale give exactly ``[x0·s, (x1 + 1)·s)``.
    :class:`SceneError` for a box that is not four finite numbers with x0 ≤ x1, y0 ≤ y1, or
    that lies outside the frame.
    """
    try:
        x0, y0, x1, y1 = (float(v) for v in np.asarray(box, dtype=float).reshape(-1)[:4])
        if np.asarray(box).size < 4:
            raise ValueError
    except (TypeError, ValueError):
        raise SceneError(f"a crop box must be four numbers (x0, y0, x1, y1), got {box!r}") from None
    if not all(map(math.isfinite, (x0, y0, x1, y1))) or x1 < x0 or y1 < y0:
        raise SceneError(f"a crop box must be finite with x0 ≤ x1 and y0 ≤ y1, got {(x0, y0, x1, y1)}")
    (W, H), (SW, SH) = image_size, size
    fx, fy = SW / W, SH / H
    c0, c1 = max(int(math.floor(x0 * fx + 1e-9)), 0), min(int(math.ceil((x1 + 1) * fx - 1e-9)), SW)
    r0, r1 = max(int(math.floor(y0 * fy + 1e-9)), 0), min(int(math.ceil((y1 + 1) * fy - 1e-9)), SH)
    if c1 <= c0 or r1 <= r0:
        raise SceneError(f"crop box {(x0, y0, x1, y1)} lies outside the {W}×{H} frame")
    return r0, r1, c0, c1


class CropCache:
    """An LRU of crops by key; returned arrays are read-only (a caller must copy to write)."""

    def __init__(self, size: int = CROP_CACHE_SIZE) -> None:
        self.size = int(size)
        self._lru: OrderedDict = OrderedDict()

    def get(self, key, make):
        hit = self._lru.get(key)
        if hit is not None:
            self._lru.move_to_end(key)
            return hit
        value = np.ascontiguousarray(make())
        value.setflags(write=False)
        if self.size > 0:
            self._lru[key] = value
            while len(self._lru) > self.size:
                self._lru.popitem(last=False)
        return value


def render_crop(layout, camera, pose, size: tuple[int, int], window: tuple[int, int, int, int]) -> np.ndarray:
    """BGR of ``window`` (r0, r1, c0, c1) of the frame rendered at ``size`` (only that window is ray-cast)."""
    from .render import render

    r0, r1, c0, c1 = window
    bgr, _, _ = render(layout, camera, pose, size, rect=window)
    return bgr[r0:r1, c0:c1]


class LayoutCrops:
    """Crops rendered from a scene's 3D layout: what a written synthetic scene (read back by
    the AVD loader) uses, as its JPEG frames have no full-size copy on disk."""

    def __init__(self, layout, camera, poses) -> None:
        self.layout, self.camera = layout, camera
        self.poses = np.asarray(poses, dtype=np.float64)

    def __call__(self, pose: int, size: tuple[int, int], window: tuple[int, int, int, int]) -> np.ndarray:
        return render_crop(self.layout, self.camera, self.poses[int(pose)], size, window)
