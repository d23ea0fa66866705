"""A small numba ray caster for :class:`~avskit_scenes.synthetic.layout.Layout` apartments.

``render(layout, camera, pose, image_size=(W, H)) -> (bgr uint8, depth uint16 mm, instance_id int32)``

Geometry: the floor (z = 0) and the ceiling (z = ``wall_height``) are planes; walls,
furniture and objects are axis-aligned boxes found through a 2D uniform grid (DDA
traversal over the floor, nearest hit wins). Shading: procedural texture per box (objects
get a distinct label-like pattern from their ``texture`` seed), Lambert lighting from a
directional light plus ambient, light direction/intensity/tint varied per scene by
``layout.light_seed``. Depth is the z-distance along the optical axis in millimetres
(rounded; 0 where nothing is hit or beyond 65.535 m), as a depth camera stores it.

Conventions of :mod:`avskit.scene.projection`: pixel (u, v) integer = pixel centre; the camera is
scaled to ``image_size`` with :meth:`Camera.scaled`.

numba is imported when the first frame is rendered (kernels are cached on disk).
"""
from __future__ import annotations

import math

import numpy as np

from avskit.scene import Camera

from avskit_scenes.synthetic.layout import FURNITURE, OBJECT, WALL, Layout

DEFAULT_SIZE = (320, 180)
_KIND_CODE = {WALL: 0, FURNITURE: 1, OBJECT: 2}
_GRID_CELL = 0.5  # m, acceleration grid cell


class PackedLayout:
    """A layout as flat arrays for the kernels (built once per layout and cached)."""

    def __init__(self, layout: Layout) -> None:
        boxes = layout.boxes
        m = len(boxes)
        self.lo = np.ascontiguousarray(np.array([b.lo for b in boxes], dtype=np.float64).reshape(m, 3))
        self.hi = np.ascontiguousarray(np.array([b.hi for b in boxes], dtype=np.float64).reshape(m, 3))
        self.col = np.ascontiguousarray(np.array([b.color for b in boxes], dtype=np.float64).reshape(m, 3))
        self.tex = np.array([int(b.texture) for b in boxes], dtype=np.int64)
        self.kind = np.array([_KIND_CODE.get(b.kind, 1) for b in boxes], dtype=np.int64)
        self.iid = np.array([int(b.instance_id) for b in boxes], dtype=np.int32)
        x0, y0, x1, y1 = layout.bounds
        self.g0 = np.array([x0 - 1.0, y0 - 1.0], dtype=np.float64)
        gw = int(math.ceil((x1 - x0 + 2.0) / _GRID_CELL))
        gh = int(math.ceil((y1 - y0 + 2.0) / _GRID_CELL))
        self.gshape = np.array([gh, gw], dtype=np.int64)
        cells: list[list[int]] = [[] for _ in range(gh * gw)]
        for i in range(m):
            c0 = max(int((self.lo[i, 0] - self.g0[0]) / _GRID_CELL - 1e-9), 0)
            c1 = min(int((self.hi[i, 0] - self.g0[0]) / _GRID_CELL + 1e-9), gw - 1)
            r0 = max(int((self.lo[i, 1] - self.g0[1]) / _GRID_CELL - 1e-9), 0)
            r1 = min(int((self.hi[i, 1] - self.g0[1]) / _GRID_CELL + 1e-9), gh - 1)
            for r in range(r0, r1 + 1):
                for c in range(c0, c1 + 1):
                    cells[r * gw + c].append(i)
        self.cell_start = np.zeros(gh * gw + 1, dtype=np.int64)
        self.cell_start[1:] = np.cumsum([len(c) for c in cells])
        self.cell_items = np.array([i for c in cells for i in c], dtype=np.int64)
        # scene parameters: wall height, lighting (varied per scene by light_seed)
        rng = np.random.default_rng(int(layout.light_seed))
        az = rng.uniform(0, 2 * np.pi)
        el = rng.uniform(0.5, 1.2)
        ld = np.array([math.cos(az) * math.cos(el), math.sin(az) * math.cos(el), -math.sin(el)])
        tint = 1.0 + rng.uniform(-0.08, 0.08, size=3)
        floor_col = np.array([0.55, 0.40, 0.26]) * rng.uniform(0.7, 1.2, size=3)
        self.scene = np.array([
            layout.wall_height, rng.uniform(0.40, 0.55), rng.uniform(0.45, 0.65),  # h, ambient, diffuse
            ld[0], ld[1], ld[2], tint[0], tint[1], tint[2],
            *np.clip(floor_col, 0.05, 1.0), 0.93, 0.93, 0.90,  # floor rgb, ceiling rgb
        ], dtype=np.float64)

    def args(self):
        return (self.lo, self.hi, self.col, self.tex, self.kind, self.iid, self.g0, self.gshape,
                self.cell_start, self.cell_items, self.scene)


class CameraPack(PackedLayout):
    """A ``camera``-world layout for its kernels (:mod:`._raycast_camera`): the boxes and grid of
    :class:`PackedLayout`, plus per box its shape and catalogue label (:func:`.catalogue.label_row`),
    the rooms and their ceiling lights (:func:`.lights.room_lights`)."""

    world = "camera"

    def __init__(self, layout: Layout, lights: np.ndarray | None = None, planes: bool = True,
                 background=(0.0, 0.0, 0.0)) -> None:
        from avskit_scenes.synthetic.catalogue import CATALOGUE, CYLINDER, N_LABEL, label_row
        from avskit_scenes.synthetic.lights import AMBIENT, room_lights

        super().__init__(layout)
        m = len(layout.boxes)
        self.shape = np.zeros(m, dtype=np.int64)
        self.lab = np.zeros((m, N_LABEL), dtype=np.float64)
        for i, b in enumerate(layout.boxes):
            if b.kind == OBJECT and int(b.instance_id) in CATALOGUE:
                self.lab[i] = label_row(b.instance_id, b.yaw)
                self.shape[i] = 1 if CATALOGUE[int(b.instance_id)].shape == CYLINDER else 0
            elif b.kind == FURNITURE:
                self.lab[i, 26:28] = (0.08, 12.0)  # varnished wood: a faint highlight; walls stay matte
        self.rooms = np.array(layout.rooms, dtype=np.float64).reshape(-1, 4)
        self.lights = (room_lights(layout.rooms, layout.wall_height, layout.light_seed) if lights is None
                       else np.ascontiguousarray(lights, dtype=np.float64))
        self.scene = np.array([layout.wall_height, AMBIENT, 1.0 if planes else 0.0, *background,
                               *self.scene[9:15]], dtype=np.float64)

    def args(self):
        return (self.lo, self.hi, self.col, self.tex, self.kind, self.iid, self.g0, self.gshape,
                self.cell_start, self.cell_items, self.scene, self.shape, self.lab, self.rooms, self.lights)


def packed(layout: Layout) -> PackedLayout:
    """The layout's packed arrays, cached on the layout (rebuilt if boxes were added/removed)."""
    cached = layout.__dict__.get("_packed")
    if cached is None or cached[0] != len(layout.boxes):
        cached = (len(layout.boxes), CameraPack(layout) if layout.world == "camera" else PackedLayout(layout))
        layout.__dict__["_packed"] = cached
    return cached[1]


def _run(layout: Layout, name: str, front: tuple, back: tuple) -> None:
    """Kernel ``name`` of the layout's world on (front…, the packed layout, back…)."""
    pk = packed(layout)
    if getattr(pk, "world", "v1") == "camera":
        _kernels()["camera"][name](*front, pk.args(), *back)
    else:
        _kernels()[name](*front, *pk.args(), *back)


# --------------------------------------------------------------------------- kernels
_K = None


def _kernels():
    """Compile (or load from numba's cache) the ray-casting kernels."""
    global _K
    if _K is not None:
        return _K
    from avskit_scenes.synthetic import _raycast as k
    from avskit_scenes.synthetic import _raycast_camera as kc

    names = ("render_rect", "render_rect_serial", "depth_batch", "visible_pixels")
    _K = {n: getattr(k, n) for n in names}
    _K["camera"] = {n: getattr(kc, n) for n in names}
    return _K


def _cam_vec(pose, camera: Camera) -> np.ndarray:
    """right(3), down(3), forward(3), centre(3) of the camera at pose, flat (12,)."""
    x, y, th = (float(v) for v in pose[:3])
    c, s = math.cos(th), math.sin(th)
    return np.array([s, -c, 0.0, 0.0, 0.0, -1.0, c, s, 0.0, x, y, camera.mount_height], dtype=np.float64)


def _intr(cam: Camera) -> np.ndarray:
    return np.array([cam.fx, cam.fy, cam.cx, cam.cy], dtype=np.float64)


def render(layout: Layout, camera: Camera, pose, image_size: tuple[int, int] = DEFAULT_SIZE,
           rect: tuple[int, int, int, int] | None = None, stride: int = 1
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Render one frame: (bgr (H, W, 3) uint8, depth (H, W) uint16 mm, instance_id (H, W) int32).

    ``camera`` is rescaled to ``image_size`` = (W, H). ``rect`` = (r0, r1, c0, c1) renders only
    rows r0..r1−1 and columns c0..c1−1 (the rest stays 0); ``stride`` renders every stride-th
    row/column (from 0). Pixels are computed independently, so a partial render equals the
    full one on the pixels it covers.
    """
    W, H = int(image_size[0]), int(image_size[1])
    cam = camera if (camera.width, camera.height) == (W, H) else camera.scaled(W, H)
    bgr = np.zeros((H, W, 3), dtype=np.uint8)
    depth = np.zeros((H, W), dtype=np.uint16)
    ids = np.zeros((H, W), dtype=np.int32)
    r0, r1, c0, c1 = rect if rect is not None else (0, H, 0, W)
    r0, c0 = max(int(r0), 0), max(int(c0), 0)
    r1, c1 = min(int(r1), H), min(int(c1), W)
    if stride > 1:  # keep the stride lattice anchored at pixel (0, 0)
        r0 = -(-r0 // stride) * stride
        c0 = -(-c0 // stride) * stride
    if r1 > r0 and c1 > c0 and len(layout.boxes):
        # small rectangles: serial (thread start-up costs more than the pixels on a busy machine)
        kern = "render_rect" if (r1 - r0) * (c1 - c0) > 4096 * stride * stride else "render_rect_serial"
        _run(layout, kern, (_intr(cam), _cam_vec(pose, cam), r0, r1, c0, c1, int(stride)), (bgr, depth, ids))
    return bgr, depth, ids


def render_depth_strided(layout: Layout, camera: Camera, poses: np.ndarray,
                         image_size: tuple[int, int] = DEFAULT_SIZE, stride: int = 4) -> np.ndarray:
    """Depth (n, ⌈H/stride⌉, ⌈W/stride⌉) uint16 mm at pixels (i·stride, j·stride) of every pose.

    Equal to ``render(...)[1][::stride, ::stride]`` for each pose (same per-pixel kernel), at a
    fraction of the cost: what the floor map needs.
    """
    W, H = int(image_size[0]), int(image_size[1])
    cam = camera if (camera.width, camera.height) == (W, H) else camera.scaled(W, H)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    cams = np.ascontiguousarray(np.stack([_cam_vec(p, cam) for p in poses]) if len(poses) else
                                np.zeros((0, 12)))
    out = np.zeros((len(poses), -(-H // stride), -(-W // stride)), dtype=np.uint16)
    if len(poses):
        _run(layout, "depth_batch", (_intr(cam), cams, H, W, int(stride)), (out,))
    return out


def visible_pixels(layout: Layout, camera: Camera, poses: np.ndarray, rects: np.ndarray, instance_ids: np.ndarray,
                   image_size: tuple[int, int] = DEFAULT_SIZE) -> np.ndarray:
    """Per job j: where instance ``instance_ids[j]`` is the first hit inside ``rects[j]`` seen from ``poses[j]``.

    ``rects`` (J, 4) = r0, r1, c0, c1 (half-open, pixels at ``image_size``). Returns (J, 5) int64
    ``count, rmin, rmax, cmin, cmax`` (count 0 → not visible). Same pixels as :func:`render`'s
    ``instance_id`` buffer, computed in one parallel call.
    """
    W, H = int(image_size[0]), int(image_size[1])
    cam = camera if (camera.width, camera.height) == (W, H) else camera.scaled(W, H)
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    out = np.zeros((len(poses), 5), dtype=np.int64)
    if len(poses) == 0:
        return out
    cams = np.ascontiguousarray(np.stack([_cam_vec(p, cam) for p in poses]))
    rects = np.ascontiguousarray(np.asarray(rects, dtype=np.int64).reshape(-1, 4))
    rects[:, [0, 2]] = np.maximum(rects[:, [0, 2]], 0)
    rects[:, 1] = np.minimum(rects[:, 1], H)
    rects[:, 3] = np.minimum(rects[:, 3], W)
    want = np.ascontiguousarray(np.asarray(instance_ids, dtype=np.int32).reshape(-1))
    _run(layout, "visible_pixels", (_intr(cam), cams, rects, want), (out,))
    return out
