"""Depth like a time-of-flight camera (a Kinect v2) from the ray caster's exact depth.

:func:`kinect_depth` (the ``camera`` world's depth channel, :mod:`.camera_model`):

* axial noise ``σ(z) = depth_sigma0_mm + depth_sigma2_mm · z²`` (z in m), rounded to mm;
* holes (0) at depth discontinuities: where depth within about one depth-camera pixel
  jumps by more than ``max(edge_jump_mm, edge_jump_rel · z)``;
* holes on dark surfaces (chance growing from 0 at ``dark_luminance`` to 1 at black) and on
  the glossy objects (a ``glossy_share`` of instances by a hash of their id, losing
  ``glossy_drop`` of their pixels), in blobs about two depth pixels across, not as salt;
* no return nearer than ``depth_min_mm`` or farther than ``depth_max_mm``.
"""
from __future__ import annotations

import numpy as np

_NORMAL = None


def gaussian(rng: np.random.Generator, shape) -> np.ndarray:
    """Standard normal float32 noise of ``shape``: 16-bit random indices into a table of the
    normal's 65536 quantiles (tails cut at ±4.3σ; 3× cheaper than ``standard_normal``)."""
    global _NORMAL
    if _NORMAL is None:
        from statistics import NormalDist

        q = NormalDist().inv_cdf
        _NORMAL = np.array([q((k + 0.5) / 65536.0) for k in range(65536)], dtype=np.float32)
    return _NORMAL[rng.integers(0, 65536, size=shape, dtype=np.uint16)]


def edge_holes(depth: np.ndarray, p, radius: int) -> np.ndarray:
    """Where depth jumps by more than the edge threshold within ``radius`` pixels (bool)."""
    import cv2

    d = depth.astype(np.float32)
    valid = depth > 0
    k = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    hi = cv2.dilate(d, k, borderType=cv2.BORDER_REPLICATE)
    lo = cv2.erode(np.where(valid, d, np.float32(1e9)), k, borderType=cv2.BORDER_REPLICATE)
    thr = np.maximum(np.float32(p.edge_jump_mm), np.float32(p.edge_jump_rel) * d)
    missing_nearby = cv2.erode(valid.astype(np.uint8), k, borderType=cv2.BORDER_REPLICATE) == 0
    return valid & (((hi - d) > thr) | ((d - lo) > thr) | missing_nearby)


def blob_field(shape: tuple[int, int], cell: float, rng: np.random.Generator) -> np.ndarray:
    """Uniform 0..1 noise, constant over cells of ``cell`` pixels (smoothly upsampled): blobby holes."""
    import cv2

    H, W = shape
    gh, gw = max(int(np.ceil(H / cell)) + 1, 2), max(int(np.ceil(W / cell)) + 1, 2)
    coarse = rng.random((gh, gw), dtype=np.float32)
    return cv2.resize(coarse, (W, H), interpolation=cv2.INTER_LINEAR)


def glossy_mask(ids: np.ndarray | None, share: float) -> np.ndarray | None:
    """Pixels of the glossy object instances (a fixed hash of the id picks ``share`` of them)."""
    if ids is None or share <= 0:
        return None
    iid = np.asarray(ids, dtype=np.int64)
    h = (iid * 2654435761) % (1 << 32)  # Knuth's multiplicative hash: fixed per instance
    return (iid > 0) & (h < int(share * (1 << 32)))


def kinect_depth(depth_mm: np.ndarray, lum: np.ndarray, ids: np.ndarray | None, p, rng: np.random.Generator,
                 depth_px: float = 1.0) -> np.ndarray:
    """Noisy uint16 mm depth with holes (module docstring) from exact ``depth_mm``.

    ``lum`` is the clean linear luminance at the same size (dark surfaces), ``ids`` the
    instance ids (glossy objects; None: none), ``depth_px`` one depth-camera pixel in pixels
    of this image (the size of edge bands and hole blobs).
    """
    d = np.asarray(depth_mm, dtype=np.uint16)
    z = d.astype(np.float32) * np.float32(1e-3)
    sigma = np.float32(p.depth_sigma0_mm) + np.float32(p.depth_sigma2_mm) * z * z
    noisy = d.astype(np.float32) + sigma * gaussian(rng, d.shape)
    hole = edge_holes(d, p, radius=max(1, int(round(depth_px / 2.0))))
    blobs = blob_field(d.shape, max(2.0 * depth_px, 1.0), rng)
    dark = np.clip(1.0 - np.asarray(lum, np.float32) / np.float32(p.dark_luminance), 0.0, 1.0)
    hole |= blobs < dark
    gl = glossy_mask(ids, p.glossy_share)
    if gl is not None:
        hole |= gl & (blob_field(d.shape, max(2.0 * depth_px, 1.0), rng) < np.float32(p.glossy_drop))
    out = np.clip(np.round(noisy), 1, 65535).astype(np.uint16)
    out[(d == 0) | hole | (out < p.depth_min_mm) | (out > p.depth_max_mm)] = 0
    return out
