"""Localising a detection box with depth: box → map point (x, y) → candidate location.

Shared by every image detector (DESIGN §1, "localise box with depth"). Steps:

1. the box (Scene camera pixels, full resolution) is scaled to the depth frame's size;
2. the depth pixels of the box's central part (``central`` fraction of its width and
   height) are gathered; invalid ones (0 = missing, > ``max_range_m``) are dropped; a
   robust statistic (a low-ish percentile: the object is in front of what surrounds it)
   gives the object's depth;
3. the box centre is back-projected with the intrinsics (depth = distance along the
   optical axis, as AVD's registered depth and the synthetic renderer store it) into the
   camera frame (x right, y down, z forward), then into the world with the pose
   (x, y, θ) and the camera's ``mount_height``;
4. the map point is the world (x, y); the location is the nearest candidate location.

Numpy only; no OpenCV.
"""
from __future__ import annotations

import math

import numpy as np

from .scene import Camera, Scene

#: depth beyond this is an artefact in AVD (AVD-FORMAT.md: "values beyond ~7–9 m")
MAX_RANGE_M = 7.0
#: fraction of the box (each side) whose depth pixels are used
CENTRAL = 0.5
#: percentile of the valid depths taken as the object's depth (50 = median)
PERCENTILE = 40.0
#: fewer valid pixels than this → no localisation
MIN_PIXELS = 3


def camera_to_world(xc: np.ndarray, yc: np.ndarray, zc: np.ndarray, camera: Camera,
                    pose: np.ndarray) -> np.ndarray:
    """Camera-frame points (x right, y down, z forward; metres) → world (…, 3).

    The camera sits at the pose's (x, y), at height ``camera.mount_height``, looking
    along heading θ (counter-clockwise from +x), horizontal. Its right axis is
    (sin θ, −cos θ, 0), its down axis (0, 0, −1).
    """
    px, py, th = float(pose[0]), float(pose[1]), float(pose[2])
    c, s = math.cos(th), math.sin(th)
    xc, yc, zc = (np.asarray(a, dtype=float) for a in (xc, yc, zc))
    wx = px + zc * c + xc * s
    wy = py + zc * s - xc * c
    wz = camera.mount_height - yc
    return np.stack([wx, wy, wz], axis=-1)


def world_to_camera(points: np.ndarray, camera: Camera, pose: np.ndarray) -> np.ndarray:
    """World points (…, 3) → camera frame (…, 3); the inverse of :func:`camera_to_world`."""
    p = np.asarray(points, dtype=float)
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    dx, dy = p[..., 0] - float(pose[0]), p[..., 1] - float(pose[1])
    dz = p[..., 2] - camera.mount_height
    return np.stack([dx * s - dy * c, -dz, dx * c + dy * s], axis=-1)


def project(points: np.ndarray, camera: Camera, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (…, 3) → pixel (…, 2) in ``camera`` pixels and depth z (…,)."""
    pc = world_to_camera(points, camera, pose)
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * pc[..., 0] / z + camera.cx
        v = camera.fy * pc[..., 1] / z + camera.cy
    return np.stack([u, v], axis=-1), z


def backproject(u: float, v: float, depth_m: float, camera: Camera, pose: np.ndarray) -> np.ndarray:
    """Pixel (u, v) of ``camera`` with depth along the optical axis → world (3,)."""
    xc = (u - camera.cx) / camera.fx * depth_m
    yc = (v - camera.cy) / camera.fy * depth_m
    return camera_to_world(np.asarray(xc), np.asarray(yc), np.asarray(depth_m), camera, pose)


def box_depth(depth_mm: np.ndarray, box, *, central: float = CENTRAL, percentile: float = PERCENTILE,
              max_range_m: float = MAX_RANGE_M, min_pixels: int = MIN_PIXELS) -> float | None:
    """Robust depth (m) of the object in ``box`` (pixels of ``depth_mm``); None if too few valid pixels."""
    h, w = depth_mm.shape[:2]
    x0, y0, x1, y1 = (float(b) for b in box[:4])
    cx, cy = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    hw, hh = max((x1 - x0) * central / 2.0, 0.5), max((y1 - y0) * central / 2.0, 0.5)
    c0, c1 = int(math.floor(cx - hw)), int(math.ceil(cx + hw)) + 1
    r0, r1 = int(math.floor(cy - hh)), int(math.ceil(cy + hh)) + 1
    c0, r0 = max(c0, 0), max(r0, 0)
    c1, r1 = min(c1, w), min(r1, h)
    if c1 <= c0 or r1 <= r0:
        return None
    patch = np.asarray(depth_mm[r0:r1, c0:c1], dtype=np.float64) / 1000.0
    valid = patch[(patch > 0) & (patch <= max_range_m)]
    if valid.size < min_pixels:
        return None
    return float(np.percentile(valid, percentile))


def nearest_location(scene: Scene, point) -> int:
    """Index of the candidate location nearest to a map point (x, y)."""
    d = scene.locations - np.asarray(point, dtype=float)[None, :2]
    return int(np.argmin(np.einsum("ij,ij->i", d, d)))


def localise_in_frame(depth_mm: np.ndarray, camera: Camera, pose: np.ndarray, box, **kw) -> np.ndarray | None:
    """World point (3,) of a box given a depth frame (any size) and the full-resolution ``camera``.

    ``box`` is in ``camera`` pixels; it is scaled to the depth frame's size, and so are
    the intrinsics.
    """
    h, w = depth_mm.shape[:2]
    cam = camera if (w, h) == (camera.width, camera.height) else camera.scaled(w, h)
    sx, sy = w / camera.width, h / camera.height
    b = (box[0] * sx, box[1] * sy, box[2] * sx, box[3] * sy)
    z = box_depth(depth_mm, b, **kw)
    if z is None:
        return None
    # inclusive pixel boxes: the centre of pixel i is at i (AVD convention)
    u, v = (b[0] + b[2]) / 2.0, (b[1] + b[3]) / 2.0
    return backproject(u, v, z, cam, pose)


def localise(scene: Scene, pose: int, box, **kw) -> tuple[tuple[float, float] | None, int]:
    """Map point (x, y) and nearest candidate location of ``box`` seen from ``pose``.

    ``(None, -1)`` when the scene has no frames or the box has no valid depth. Keyword
    arguments (``central``, ``percentile``, ``max_range_m``, ``min_pixels``) tune
    :func:`box_depth`.
    """
    if scene.frames is None:
        return None, -1
    depth = scene.frames.depth(int(pose))
    if depth is None:
        return None, -1
    p = localise_in_frame(np.asarray(depth), scene.camera, scene.poses[int(pose)], box, **kw)
    if p is None:
        return None, -1
    point = (float(p[0]), float(p[1]))
    return point, nearest_location(scene, point)


__all__ = ["localise", "localise_in_frame", "box_depth", "backproject", "project", "camera_to_world",
           "world_to_camera", "nearest_location", "MAX_RANGE_M"]
