"""Camera geometry in the avskit world frame (floor x–y, z up).

A pose (x, y, θ) puts the camera's optical centre at (x, y, ``camera.mount_height``),
looking horizontally along the heading θ (counter-clockwise from +x). The camera frame is
OpenCV's: x right, y down, z forward; so, in world coordinates,

* forward (camera z) = (cos θ, sin θ, 0)
* right   (camera x) = (sin θ, −cos θ, 0)
* down    (camera y) = (0, 0, −1)

Pixel (u, v) = (column, row); integer coordinates are pixel *centres* (OpenCV's pinhole
convention), so pixel c covers [c − ½, c + ½). Depth is the z-distance along the optical
axis (what a depth camera stores), not the ray length.

Everything is vectorised over leading dimensions.
"""
from __future__ import annotations

import numpy as np

from avskit.scene.model import Camera

#: points nearer than this along the optical axis are "behind" the camera
NEAR = 1e-3


def camera_axes(pose) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World-frame unit vectors (right, down, forward) of the camera at ``pose`` (…, 3)."""
    pose = np.asarray(pose, dtype=float)
    th = pose[..., 2]
    c, s = np.cos(th), np.sin(th)
    zero = np.zeros_like(th)
    right = np.stack([s, -c, zero], axis=-1)
    down = np.stack([zero, zero, -np.ones_like(th)], axis=-1)
    fwd = np.stack([c, s, zero], axis=-1)
    return right, down, fwd


def camera_centre(pose, camera: Camera) -> np.ndarray:
    """World xyz (…, 3) of the optical centre at ``pose``."""
    pose = np.asarray(pose, dtype=float)
    return np.stack([pose[..., 0], pose[..., 1], np.full(pose.shape[:-1], camera.mount_height)], axis=-1)


def world_to_camera(points_xyz, camera: Camera, pose) -> np.ndarray:
    """World points (…, 3) → camera-frame points (…, 3) for one pose (3,)."""
    p = np.asarray(points_xyz, dtype=float)
    right, down, fwd = camera_axes(np.asarray(pose, dtype=float))
    d = p - camera_centre(np.asarray(pose, dtype=float), camera)
    return np.stack([d @ right, d @ down, d @ fwd], axis=-1)


def project(points_xyz, camera: Camera, pose) -> tuple[np.ndarray, np.ndarray]:
    """World points (…, 3) → pixels (…, 2) as (u, v) floats, and depth (…,) in metres.

    Points behind the camera (depth ≤ :data:`NEAR`) get NaN pixels; their depth is returned
    as computed (≤ NEAR), so callers can test ``depth > NEAR``.
    """
    pc = world_to_camera(points_xyz, camera, pose)
    z = pc[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.where(z > NEAR, camera.fx * pc[..., 0] / z + camera.cx, np.nan)
        v = np.where(z > NEAR, camera.fy * pc[..., 1] / z + camera.cy, np.nan)
    return np.stack([u, v], axis=-1), z


def backproject(u, v, depth_m, camera: Camera, pose) -> np.ndarray:
    """Pixel (u, v) at z-depth ``depth_m`` (metres) seen from ``pose`` → world xyz (…, 3).

    The inverse of :func:`project`; ``u``, ``v``, ``depth_m`` broadcast together. Used to put a
    detection's box on the map (paper §3.3.2) and to build the floor map from depth images.
    """
    u = np.asarray(u, dtype=float)
    v = np.asarray(v, dtype=float)
    z = np.asarray(depth_m, dtype=float)
    u, v, z = np.broadcast_arrays(u, v, z)
    xc = (u - camera.cx) / camera.fx * z
    yc = (v - camera.cy) / camera.fy * z
    right, down, fwd = camera_axes(np.asarray(pose, dtype=float))
    c = camera_centre(np.asarray(pose, dtype=float), camera)
    return c + xc[..., None] * right + yc[..., None] * down + z[..., None] * fwd


def backproject_depth_image(depth_mm: np.ndarray, camera: Camera, pose, stride: int = 1,
                            max_depth_m: float = np.inf) -> np.ndarray:
    """World xyz (m, 3) of the valid pixels of a uint16 mm depth image (every ``stride``-th row/column).

    ``camera`` must be at the image's resolution (use :meth:`Camera.scaled`). Pixels with 0
    (missing) or depth > ``max_depth_m`` are dropped. Pixel order: row-major over the
    sub-sampled grid, starting at pixel (0, 0).
    """
    d = np.asarray(depth_mm)[::stride, ::stride]
    rows, cols = np.nonzero((d > 0) & (d <= max_depth_m * 1000.0))
    z = d[rows, cols].astype(np.float64) / 1000.0
    return backproject(cols * stride, rows * stride, z, camera, pose)


def _clip_box_near(corners_cam: np.ndarray, near: float) -> np.ndarray:
    """Vertices of the convex hull of a camera-frame box's corners clipped to z ≥ near."""
    front = corners_cam[corners_cam[:, 2] >= near]
    # the 12 edges of a box whose corners are indexed by bits (x, y, z) of 0..7
    pts = [front]
    for a in range(8):
        for bit in (1, 2, 4):
            b = a | bit
            if b == a:
                continue
            za, zb = corners_cam[a, 2], corners_cam[b, 2]
            if (za - near) * (zb - near) < 0:
                t = (near - za) / (zb - za)
                pts.append((corners_cam[a] + t * (corners_cam[b] - corners_cam[a]))[None])
    return np.concatenate(pts, axis=0)


def box_corners(lo, hi) -> np.ndarray:
    """(8, 3) corners of the axis-aligned box [lo, hi]; corner i takes hi on axis b where bit b of i is 1."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    idx = np.arange(8)
    sel = np.stack([(idx >> b) & 1 for b in range(3)], axis=-1).astype(bool)
    return np.where(sel, hi, lo)


def project_box(lo, hi, camera: Camera, pose, near: float = 0.05) -> np.ndarray | None:
    """Image box of a world axis-aligned 3D box: int (4,) ``xmin, ymin, xmax, ymax``, or None.

    AVD convention: inclusive integer pixels, clipped to the image. The part of the box in
    front of the plane z = ``near`` is projected (so a box the camera is inside of still gets
    a box). None when nothing of it is in front of the camera or inside the image.
    """
    corners = box_corners(lo, hi)
    pc = world_to_camera(corners, camera, pose)
    if not (pc[:, 2] >= near).any():
        return None
    pts = _clip_box_near(pc, near)
    u = camera.fx * pts[:, 0] / pts[:, 2] + camera.cx
    v = camera.fy * pts[:, 1] / pts[:, 2] + camera.cy
    return _pixel_box(u.min(), v.min(), u.max(), v.max(), camera.width, camera.height)


def _pixel_box(umin: float, vmin: float, umax: float, vmax: float, width: int, height: int) -> np.ndarray | None:
    """Continuous extent → inclusive integer pixel box clipped to the image (pixel c covers [c−½, c+½))."""
    x0 = max(int(np.floor(umin + 0.5)), 0)
    y0 = max(int(np.floor(vmin + 0.5)), 0)
    x1 = min(int(np.ceil(umax - 0.5)), width - 1)
    y1 = min(int(np.ceil(vmax - 0.5)), height - 1)
    if x1 < x0 or y1 < y0:
        return None
    return np.array([x0, y0, x1, y1], dtype=np.int64)


def box_difficulty(box) -> np.ndarray | int:
    """AVD difficulty (1 easiest … 5) of inclusive boxes ``xmin, ymin, xmax, ymax`` (…, ≥4).

    From the larger side M and smaller side m (side = xmax − xmin + 1): 1 if M ≥ 300 and
    m ≥ 100; 2 if M ≥ 200 and m ≥ 75; 3 if M ≥ 100 and m ≥ 50; 4 if M ≥ 50 and m ≥ 30; else 5.
    Thresholds are in full-resolution (1920×1080) pixels, as in AVD's annotations.
    """
    b = np.asarray(box)
    w = b[..., 2] - b[..., 0] + 1
    h = b[..., 3] - b[..., 1] + 1
    big = np.maximum(w, h)
    small = np.minimum(w, h)
    d = np.full(np.shape(big), 5, dtype=np.int64)
    for level, (mb, ms) in zip((4, 3, 2, 1), ((50, 30), (100, 50), (200, 75), (300, 100))):
        d = np.where((big >= mb) & (small >= ms), level, d)
    return int(d) if d.ndim == 0 else d
