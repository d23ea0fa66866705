"""Procedural apartments → :class:`avskit.scene.Scene` (the ``synthetic`` scene source).

Everything is a deterministic function of ``(GenParams, seed)``: one
``numpy.random.Generator`` drives the layout, and the rest (poses, map, L, boxes, targets)
follows from it. Pipeline (:func:`generate_scene`):

1. **Layout** (:func:`generate_layout`): a grid of rectangular rooms (easy 1 room, medium a
   large + a small room, hard 2×2 / 2×3 large rooms), 10 cm walls with 1 m doors (a random
   spanning tree of the room adjacency, plus extra doors), furniture — low (tables 0.75 m,
   desks, sideboards, counters 0.9 m, beds and sofas ~0.5 m) and tall (shelves, wardrobes, fridges ≥ 1.8 m) — and
   object instances (AVD's names and ids) standing on tables, desks, sideboards and counters, each with its
   own colour and texture seed. Low furniture is added until its top area reaches
   ``low_area`` (the knob for k: each m² of observed top gives ~28 candidate cells) and the
   object-holding part reaches ``min_support_area``. Walls and furniture edges lie on the centres of the floor
   map's cells (odd multiples of 0.1 m for the 0.2 m map), so every wall face falls well
   inside one map cell.
2. **Poses** (:func:`agent_poses`): positions on a 0.3 m lattice (world-aligned) with
   ≥ ``clearance`` from walls and furniture; for big scenes only every m-th lattice row and
   column is kept (robot "corridors", like AVD's scan paths; m = the smallest that keeps
   ≤ ``max_positions`` positions, else the m keeping fewest), plus the lattice row/column
   through each door (3 points each side); components are joined by shortest lattice
   paths through free space, and the largest connected set is kept. 12 headings (30°) per position; ``forward`` moves to the
   8-neighbour of the lattice nearest the heading (within 15°: 30° and 60° both go
   diagonally), ``backward`` to the opposite one, −1 when that point is not a position;
   ``rotate_cw`` = θ − 30°, ``rotate_ccw`` = θ + 30°.
3. **Map** (:func:`avskit.scene.floor_map.floor_map_from_depth`): depth of every pose rendered at
   ``frame_size`` (only the map's stride pixels), quantised to uint16 mm, back-projected —
   exactly what the AVD loader does with the written depth PNGs.
4. **H** = candidate cells (row-major), **L** = :func:`avskit.scene.visibility.compute_visibility`.
5. **GT boxes**: per pose, each object whose projected 3D box meets the image is ray-cast
   over that rectangle at ``frame_size``; the box is the bounding box of the pixels where the
   object is the first hit (≥ ``gt_min_pixels``), scaled to 1920×1080 and intersected with
   the full-resolution projection of the 3D box; AVD difficulty from its size.
6. **Targets**: true location = candidate location nearest the object centre. Destinations
   (AVDB goal images, our rule): poses whose GT box of the target has difficulty ≤
   ``dest_max_difficulty`` (2) and its centre in the central part of the image (middle half
   horizontally, middle 80 % vertically); if none, the limit is relaxed to 3 (recorded in
   ``scene.meta["dest_difficulty"]``); objects with no destination are dropped. Starts:
   for each band of shortest-path lengths in ``start_bins``, up to ``starts_per_bin``
   random poses that do not already see the target (no GT box).
"""
from __future__ import annotations

import colorsys
import math
import time
from dataclasses import dataclass, field

import numpy as np

from avskit.scene.floor_map import FloorMapParams, candidate_locations, floor_map_from_depth
from avskit.scene.projection import box_corners, box_difficulty, project_box
from avskit.scene import ACTIONS, AVD_CAMERA, Camera, Scene, Target
from avskit.scene.visibility import VisibilityParams, compute_visibility

from .layout import FURNITURE, OBJECT, WALL, Box3D, Layout

#: bump when the output of the generator changes (invalidates on-disk caches)
GENERATOR_VERSION = 2

#: AVD's 33 instance names; id = index + 1 (AVD-FORMAT.md)
AVD_INSTANCES: tuple[str, ...] = (
    "advil_liqui_gels", "aunt_jemima_original_syrup", "bumblebee_albacore", "cholula_chipotle_hot_sauce",
    "coca_cola_glass_bottle", "crest_complete_minty_fresh", "crystal_hot_sauce", "expo_marker_red",
    "hersheys_bar", "honey_bunches_of_oats_honey_roasted", "honey_bunches_of_oats_with_almonds", "hunts_sauce",
    "listerine_green", "mahatma_rice", "nature_valley_granola_thins_dark_chocolate",
    "nutrigrain_harvest_blueberry_bliss", "pepto_bismol", "pringles_bbq", "progresso_new_england_clam_chowder",
    "quaker_chewy_low_fat_chocolate_chunk", "red_bull", "softsoap_clear", "softsoap_gold", "softsoap_white",
    "spongebob_squarepants_fruit_snaks", "tapatio_hot_sauce",
    "vo5_tea_therapy_healthful_green_tea_smoothing_shampoo", "nature_valley_sweet_and_salty_nut_almond",
    "nature_valley_sweet_and_salty_nut_cashew", "nature_valley_sweet_and_salty_nut_peanut",
    "nature_valley_sweet_and_salty_nut_roasted_mix_nut", "paper_plate", "red_cup",
)

# furniture catalogue: name → (width range, depth range, height range, against wall, tall)
_LOW = {
    "table": ((1.0, 1.6), (0.6, 1.0), (0.72, 0.78), False),
    "desk": ((1.0, 1.4), (0.6, 0.8), (0.72, 0.76), True),
    "sideboard": ((1.0, 1.8), (0.4, 0.6), (0.78, 0.86), True),
    "counter": ((1.6, 3.0), (0.6, 0.6), (0.88, 0.92), True),
    "bed": ((1.4, 1.8), (2.0, 2.0), (0.50, 0.60), True),
    "sofa": ((1.6, 2.2), (0.8, 1.0), (0.42, 0.48), True),
}
#: low furniture that objects are put on (high enough to be seen from a 1 m camera at ~1 m)
_OBJECT_SUPPORT = ("table", "desk", "sideboard", "counter")
_TALL = {
    "shelf": ((0.8, 1.4), (0.3, 0.4), (1.8, 2.0), True),
    "wardrobe": ((1.0, 1.6), (0.6, 0.6), (1.9, 2.1), True),
    "fridge": ((0.6, 0.8), (0.6, 0.8), (1.75, 1.85), True),
}


@dataclass(frozen=True)
class GenParams:
    """Generator parameters (defaults per difficulty from :func:`params_for`).

    Room sizes are wall-centre distances in metres (snapped to 0.2 m); furniture counts
    are per room; ``n_objects`` object instances are placed in the whole apartment.
    """

    difficulty: str = "easy"
    room_cols: tuple[int, int] = (1, 1)  # min, max number of room columns
    room_rows: tuple[int, int] = (1, 1)
    room_w: tuple[float, float] = (4.0, 5.0)
    room_h: tuple[float, float] = (3.6, 4.4)
    small_room: bool = False  # medium: the last room column is narrow (a small room)
    small_w: tuple[float, float] = (2.6, 3.2)
    extra_door_prob: float = 0.3
    low_per_room: tuple[int, int] = (2, 3)
    tall_per_room: tuple[int, int] = (1, 2)
    n_objects: int = 14
    low_area: float = 0.0  # keep adding low furniture until its top area (m²) reaches this (k ≈ 28·area)
    min_support_area: float = 2.0  # ... and until tables/desks/sideboards/counters (object holders) cover this (m²)
    wall_height: float = 2.5
    door_width: float = 1.0
    door_height: float = 2.1
    lattice: float = 0.3
    clearance: float = 0.3
    max_positions: int = 250
    frame_size: tuple[int, int] = (320, 180)
    gt_min_pixels: int = 3
    dest_max_difficulty: int = 2
    #: bands of shortest-path length for AVDB-style starts; capped at 40 moves, since a
    #: start 100 moves away cannot be searched within the 200-move protocol
    start_bins: tuple[int, ...] = (3, 6, 10, 15, 22, 40)
    starts_per_bin: int = 2
    floor_map: FloorMapParams = field(default_factory=FloorMapParams)
    visibility: VisibilityParams = field(default_factory=VisibilityParams)


def params_for(difficulty: str, **overrides) -> GenParams:
    """The default :class:`GenParams` of a difficulty (``easy``, ``medium``, ``hard``), with overrides."""
    base = {
        "easy": dict(low_area=3.2, min_support_area=1.5),
        "medium": dict(room_cols=(2, 2), room_w=(5.4, 6.8), room_h=(4.4, 5.4), small_room=True,
                       low_per_room=(2, 4), tall_per_room=(1, 2), n_objects=16, low_area=8.0),
        "hard": dict(room_cols=(2, 3), room_rows=(2, 2), room_w=(4.2, 5.4), room_h=(3.8, 4.8),
                     low_per_room=(2, 4), tall_per_room=(1, 2), n_objects=24, low_area=16.0, min_support_area=3.0,
                     max_positions=260),
    }
    if difficulty not in base:
        raise ValueError(f"unknown difficulty {difficulty!r}; known: easy, medium, hard")
    kw = dict(base[difficulty])
    kw.update(overrides)
    return GenParams(difficulty=difficulty, **kw)


# --------------------------------------------------------------------------- layout
def _snap_len(v: float) -> float:
    """A length snapped to a multiple of 0.2 m (≥ 0.2)."""
    return max(0.2, round(v / 0.2) * 0.2)


def _snap_edge(v: float) -> float:
    """A coordinate snapped to an odd multiple of 0.1 m (a 0.2 m map cell's centre)."""
    return (math.floor(v / 0.2) + 0.5) * 0.2


def _pale(rng) -> np.ndarray:
    h = rng.uniform(0, 1)
    return np.array(colorsys.hsv_to_rgb(h, rng.uniform(0.05, 0.25), rng.uniform(0.7, 0.92)))


def generate_layout(p: GenParams, rng: np.random.Generator, seed: int = 0) -> Layout:
    """A random apartment (walls, doors, furniture, objects) for ``p``, drawn from ``rng``."""
    ncols = int(rng.integers(p.room_cols[0], p.room_cols[1] + 1))
    nrows = int(rng.integers(p.room_rows[0], p.room_rows[1] + 1))
    widths = [_snap_len(rng.uniform(*p.room_w)) for _ in range(ncols)]
    heights = [_snap_len(rng.uniform(*p.room_h)) for _ in range(nrows)]
    if p.small_room and ncols >= 2:
        widths[-1] = _snap_len(rng.uniform(*p.small_w))
    xs = np.round(0.1 + np.concatenate([[0.0], np.cumsum(widths)]), 6)
    ys = np.round(0.1 + np.concatenate([[0.0], np.cumsum(heights)]), 6)
    rooms = [(xs[i], ys[j], xs[i + 1], ys[j + 1]) for j in range(nrows) for i in range(ncols)]
    # doors: random spanning tree of the room grid + extra doors
    def rid(i, j):
        return j * ncols + i

    edges = []
    for j in range(nrows):
        for i in range(ncols):
            if i + 1 < ncols:
                edges.append((rid(i, j), rid(i + 1, j), "v", i + 1, j))
            if j + 1 < nrows:
                edges.append((rid(i, j), rid(i, j + 1), "h", j + 1, i))
    order = rng.permutation(len(edges))
    parent = list(range(ncols * nrows))

    def find(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    doors: dict[tuple, float] = {}  # (orientation, line index, span index) → door centre
    for e in order:
        a, b, o, li, si = edges[e]
        tree = find(a) != find(b)
        if tree or rng.uniform() < p.extra_door_prob:
            parent[find(a)] = find(b)
            if o == "v":
                lo_, hi_ = ys[si], ys[si + 1]
            else:
                lo_, hi_ = xs[si], xs[si + 1]
            cands = [c for c in np.arange(math.ceil((lo_ + 0.8) / p.lattice), math.floor((hi_ - 0.8) / p.lattice) + 1)
                     * p.lattice]
            if cands:
                doors[(o, li, si)] = float(np.round(cands[int(rng.integers(len(cands)))], 6))

    boxes: list[Box3D] = []
    wall_col = _pale(rng)
    t, H = 0.1, p.wall_height
    half_door = p.door_width / 2

    def wall_segment(o, line, a, b, door):
        """Wall pieces along a line (x = line for 'v', y = line for 'h') from a to b, door at `door`."""
        pieces = [(a - t / 2, b + t / 2, 0.0, H)]
        if door is not None:
            pieces = [(a - t / 2, door - half_door, 0.0, H), (door + half_door, b + t / 2, 0.0, H),
                      (door - half_door, door + half_door, p.door_height, H)]
        for s0, s1, z0, z1 in pieces:
            if s1 - s0 <= 1e-6:
                continue
            if o == "v":
                c = np.array([line, (s0 + s1) / 2, (z0 + z1) / 2]); sz = np.array([t, s1 - s0, z1 - z0])
            else:
                c = np.array([(s0 + s1) / 2, line, (z0 + z1) / 2]); sz = np.array([s1 - s0, t, z1 - z0])
            boxes.append(Box3D(WALL, c, sz, wall_col * rng.uniform(0.9, 1.05), int(rng.integers(1 << 20))))

    for li in range(ncols + 1):
        for si in range(nrows):
            wall_segment("v", xs[li], ys[si], ys[si + 1], doors.get(("v", li, si)))
    for lj in range(nrows + 1):
        for si in range(ncols):
            wall_segment("h", ys[lj], xs[si], xs[si + 1], doors.get(("h", lj, si)))
    door_pts = []
    for (o, li, si), c in doors.items():
        door_pts.append((xs[li], c) if o == "v" else (c, ys[li]))

    # furniture
    furn: list[tuple[float, float, float, float]] = []  # footprints incl. walkway margin
    lows: list[Box3D] = []
    for (rx0, ry0, rx1, ry1) in rooms:
        n_low = int(rng.integers(p.low_per_room[0], p.low_per_room[1] + 1))
        n_tall = int(rng.integers(p.tall_per_room[0], p.tall_per_room[1] + 1))
        kinds = [("tall", k) for k in rng.choice(list(_TALL), n_tall)] + \
                [("low", k) for k in rng.choice(list(_LOW), n_low)]
        for tall, kind in kinds:
            spec = (_TALL if tall == "tall" else _LOW)[kind]
            box = _place_furniture(rng, spec, (rx0, ry0, rx1, ry1), furn, door_pts)
            if box is None:
                continue
            b = _furniture_box(rng, box, spec, kind)
            boxes.append(b)
            if tall == "low":
                lows.append(b)

    # more low furniture (random rooms, by floor area) until the low-top area target is met,
    # and enough of it holds objects (tables, desks, sideboards, counters)
    room_area = np.array([(r[2] - r[0]) * (r[3] - r[1]) for r in rooms])

    def top_area(bs):
        return sum(b.size[0] * b.size[1] for b in bs)

    tries = 0
    while tries < 300:
        short_support = top_area([b for b in lows if b.name in _OBJECT_SUPPORT]) < p.min_support_area
        if not short_support and top_area(lows) >= p.low_area:
            break
        tries += 1
        room = rooms[int(rng.choice(len(rooms), p=room_area / room_area.sum()))]
        kind = str(rng.choice(list(_OBJECT_SUPPORT if short_support else _LOW)))
        box = _place_furniture(rng, _LOW[kind], room, furn, door_pts, tries=5)
        if box is not None:
            b = _furniture_box(rng, box, _LOW[kind], kind)
            boxes.append(b)
            lows.append(b)

    # objects on low furniture tops
    ids = rng.permutation(len(AVD_INSTANCES))[:p.n_objects] + 1
    hues = (rng.uniform() + np.arange(len(ids)) / max(len(ids), 1)) % 1.0
    rng.shuffle(hues)
    placed: list[np.ndarray] = []
    lows = [b for b in lows if b.name in _OBJECT_SUPPORT]
    if lows:
        area = np.array([b.size[0] * b.size[1] for b in lows])
        for k, iid in enumerate(ids):
            for _ in range(80):
                b = lows[int(rng.choice(len(lows), p=area / area.sum()))]
                sx, sy = rng.uniform(0.07, 0.22), rng.uniform(0.06, 0.15)
                if rng.uniform() < 0.5:
                    sx, sy = sy, sx
                sz = rng.uniform(0.12, 0.32)
                lo, hi = b.lo, b.hi
                if hi[0] - lo[0] < sx + 0.1 or hi[1] - lo[1] < sy + 0.1:
                    continue
                cx = rng.uniform(lo[0] + sx / 2 + 0.05, hi[0] - sx / 2 - 0.05)
                cy = rng.uniform(lo[1] + sy / 2 + 0.05, hi[1] - sy / 2 - 0.05)
                if any(math.hypot(cx - q[0], cy - q[1]) < 0.22 for q in placed):
                    continue
                col = np.array(colorsys.hsv_to_rgb(hues[k], rng.uniform(0.55, 1.0), rng.uniform(0.55, 1.0)))
                boxes.append(Box3D(OBJECT, np.array([cx, cy, hi[2] + sz / 2]), np.array([sx, sy, sz]), col,
                                   int(rng.integers(1, 1 << 20)), int(iid), AVD_INSTANCES[int(iid) - 1]))
                placed.append(np.array([cx, cy]))
                break
    bounds = (float(xs[0] - t / 2), float(ys[0] - t / 2), float(xs[-1] + t / 2), float(ys[-1] + t / 2))
    return Layout(p.difficulty, int(seed), bounds, p.wall_height, boxes, [tuple(map(float, r)) for r in rooms],
                  int(rng.integers(1 << 30)))


def _furniture_box(rng, box, spec, kind) -> Box3D:
    lo, hi = box
    hz = round(float(rng.uniform(*spec[2])), 3)
    col = np.array(colorsys.hsv_to_rgb(rng.uniform(0.02, 0.12), rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.8)))
    if rng.uniform() < 0.3:
        col = _pale(rng)
    return Box3D(FURNITURE, np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hz / 2]),
                 np.array([hi[0] - lo[0], hi[1] - lo[1], hz]), col, int(rng.integers(1 << 20)), name=kind)


def _place_furniture(rng, spec, room, others, door_pts, tries: int = 30):
    """A footprint (lo, hi) for one piece of furniture in ``room``, or None."""
    (w0, w1), (d0, d1), _, wall = spec
    rx0, ry0, rx1, ry1 = room
    for _ in range(tries):
        w, d = _snap_len(rng.uniform(w0, w1)), _snap_len(rng.uniform(d0, d1))
        if wall:
            side = int(rng.integers(4))
            if side in (0, 1):  # against the south / north wall: width along x
                if rx1 - rx0 - 0.4 < w:
                    continue
                x0 = _snap_edge(rng.uniform(rx0 + 0.1, rx1 - 0.1 - w)) if rx1 - rx0 - 0.2 > w else rx0 + 0.2
                x0 = max(x0, rx0 + 0.2) if x0 < rx0 else x0
                lo = np.array([x0, ry0 if side == 0 else ry1 - d])
                hi = lo + np.array([w, d])
            else:  # west / east wall: width along y
                if ry1 - ry0 - 0.4 < w:
                    continue
                y0 = _snap_edge(rng.uniform(ry0 + 0.1, ry1 - 0.1 - w))
                lo = np.array([rx0 if side == 2 else rx1 - d, y0])
                hi = lo + np.array([d, w])
            # round to the cell-centre lattice: wall centres are already on it
            lo = np.round(lo, 6)
            hi = np.round(hi, 6)
            if lo[0] < rx0 - 1e-6 or hi[0] > rx1 + 1e-6 or lo[1] < ry0 - 1e-6 or hi[1] > ry1 + 1e-6:
                continue
            margin = 0.7
        else:
            if rng.uniform() < 0.5:
                w, d = d, w
            if rx1 - rx0 < w + 2.0 or ry1 - ry0 < d + 2.0:
                continue
            x0 = _snap_edge(rng.uniform(rx0 + 0.9, rx1 - 0.9 - w))
            y0 = _snap_edge(rng.uniform(ry0 + 0.9, ry1 - 0.9 - d))
            lo = np.round(np.array([x0, y0]), 6)
            hi = np.round(lo + np.array([w, d]), 6)
            margin = 0.7
        ok = True
        for (ox0, oy0, ox1, oy1) in others:
            if lo[0] < ox1 + margin and hi[0] > ox0 - margin and lo[1] < oy1 + margin and hi[1] > oy0 - margin:
                ok = False
                break
        if ok:
            for (dx, dy) in door_pts:
                if lo[0] < dx + 1.0 and hi[0] > dx - 1.0 and lo[1] < dy + 1.0 and hi[1] > dy - 1.0:
                    ok = False
                    break
        if ok:
            others.append((float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])))
            return lo, hi
    return None


# --------------------------------------------------------------------------- poses
#: lattice step (di, dj) of `forward` for heading index h (θ = 30°·h): nearest 8-neighbour direction
_STEPS = np.array([(1, 0), (1, 1), (1, 1), (0, 1), (-1, 1), (-1, 1), (-1, 0), (-1, -1), (-1, -1), (0, -1),
                   (1, -1), (1, -1)], dtype=np.int64)
N_HEADINGS = 12


def _clearance_map(layout: Layout, res: float = 0.05):
    """Distance (m) from each raster cell to the nearest wall/furniture footprint, and the raster origin."""
    from scipy.ndimage import distance_transform_edt

    x0, y0, x1, y1 = layout.bounds
    W, H = int(math.ceil((x1 - x0) / res)) + 1, int(math.ceil((y1 - y0) / res)) + 1
    occ = np.zeros((H, W), dtype=bool)
    for b in layout.boxes:
        if b.kind == OBJECT or b.lo[2] > 0.5:  # lintels and objects do not block the robot
            continue
        c0, c1 = int(math.floor((b.lo[0] - x0) / res)), int(math.ceil((b.hi[0] - x0) / res))
        r0, r1 = int(math.floor((b.lo[1] - y0) / res)), int(math.ceil((b.hi[1] - y0) / res))
        occ[max(r0, 0):min(r1, H), max(c0, 0):min(c1, W)] = True
    occ[0, :] = occ[-1, :] = True
    occ[:, 0] = occ[:, -1] = True
    return distance_transform_edt(~occ) * res, (x0, y0), res


def agent_poses(layout: Layout, p: GenParams, door_lines: list | None = None):
    """Robot positions (P, 2), poses (n, 3) and ``next_pose`` (n, 4) for ``layout`` (module doc, step 2)."""
    dist, (ox, oy), r = _clearance_map(layout)
    x0, y0, x1, y1 = layout.bounds
    step = p.lattice
    i0, i1 = int(math.ceil(x0 / step)), int(math.floor(x1 / step))
    j0, j1 = int(math.ceil(y0 / step)), int(math.floor(y1 / step))
    I, J = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="xy")
    X, Y = I * step, J * step
    rr = np.clip(np.round((Y - oy) / r).astype(int), 0, dist.shape[0] - 1)
    cc = np.clip(np.round((X - ox) / r).astype(int), 0, dist.shape[1] - 1)
    free = dist[rr, cc] >= p.clearance
    # doors: lattice lines through each door, as corridors
    doors = _door_points(layout)
    best = None
    for m in range(1, 11):
        keep = free & ((I % m == 0) | (J % m == 0))
        for (dx, dy, o) in doors:
            if o == "v":  # wall along y at x = dx: corridor along the row through dy
                jd = int(round(dy / step))
                keep |= free & (J == jd) & (np.abs(X - dx) <= 3 * step + 1e-6)
            else:
                id_ = int(round(dx / step))
                keep |= free & (I == id_) & (np.abs(Y - dy) <= 3 * step + 1e-6)
        pts = {(int(a), int(b)) for a, b in zip(I[keep], J[keep])}
        comp = _connect(pts, {(int(a), int(b)) for a, b in zip(I[free], J[free])})
        if best is None or len(comp) < len(best):
            best = comp
        if len(comp) <= p.max_positions:
            best = comp
            break
    cells = sorted(best, key=lambda ij: (ij[1], ij[0]))  # row-major: y, then x
    index = {ij: k for k, ij in enumerate(cells)}
    P = len(cells)
    positions = np.array([(i * step, j * step) for i, j in cells], dtype=np.float64).reshape(-1, 2)
    n = P * N_HEADINGS
    poses = np.zeros((n, 3))
    next_pose = np.full((n, len(ACTIONS)), -1, dtype=np.int32)
    th = np.arange(N_HEADINGS) * (2 * np.pi / N_HEADINGS)
    th = np.where(th > np.pi, th - 2 * np.pi, th)  # θ in (−π, π]
    for k, (i, j) in enumerate(cells):
        base = k * N_HEADINGS
        poses[base:base + N_HEADINGS, 0] = positions[k, 0]
        poses[base:base + N_HEADINGS, 1] = positions[k, 1]
        poses[base:base + N_HEADINGS, 2] = th
        for h in range(N_HEADINGS):
            di, dj = _STEPS[h]
            f = index.get((i + di, j + dj))
            b = index.get((i - di, j - dj))
            row = next_pose[base + h]
            row[0] = -1 if f is None else f * N_HEADINGS + h
            row[1] = -1 if b is None else b * N_HEADINGS + h
            row[2] = base + (h - 1) % N_HEADINGS  # rotate_cw: θ − 30°
            row[3] = base + (h + 1) % N_HEADINGS  # rotate_ccw: θ + 30°
    return positions, poses, next_pose


def _door_points(layout: Layout):
    """(x, y, orientation) of door centres, found from the lintel boxes."""
    out = []
    for b in layout.boxes:
        if b.kind == WALL and b.lo[2] > 0.5:
            o = "v" if b.size[0] < b.size[1] else "h"
            out.append((float(b.center[0]), float(b.center[1]), o))
    return out


_NB8 = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1))


def _connect(kept: set, free: set) -> set:
    """Join the components of ``kept`` by shortest lattice paths through ``free``; the largest result."""
    from collections import deque

    kept = set(kept)
    for _ in range(200):
        comps = _components(kept)
        if len(comps) <= 1:
            break
        main = max(comps, key=len)
        others = kept - main
        # multi-source BFS from the main component through free points to any other kept point
        prev = {q: None for q in main}
        dq = deque(sorted(main))
        hit = None
        while dq and hit is None:
            q = dq.popleft()
            for di, dj in _NB8:
                r = (q[0] + di, q[1] + dj)
                if r in free and r not in prev:
                    prev[r] = q
                    if r in others:
                        hit = r
                        break
                    dq.append(r)
        if hit is None:
            return main  # the rest cannot be reached
        while hit is not None:
            kept.add(hit)
            hit = prev[hit]
    return _largest_component(kept)


def _components(pts: set) -> list[set]:
    seen: set = set()
    out = []
    for s in sorted(pts):
        if s in seen:
            continue
        comp = {s}
        stack = [s]
        seen.add(s)
        while stack:
            i, j = stack.pop()
            for di, dj in _NB8:
                q = (i + di, j + dj)
                if q in pts and q not in seen:
                    seen.add(q)
                    comp.add(q)
                    stack.append(q)
        out.append(comp)
    return out


def _largest_component(pts: set) -> set:
    seen: set = set()
    best: set = set()
    for s in sorted(pts):
        if s in seen:
            continue
        comp = {s}
        stack = [s]
        seen.add(s)
        while stack:
            i, j = stack.pop()
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)):
                q = (i + di, j + dj)
                if q in pts and q not in seen:
                    seen.add(q)
                    comp.add(q)
                    stack.append(q)
        if len(comp) > len(best):
            best = comp
    return best


# --------------------------------------------------------------------------- GT boxes
def gt_boxes(layout: Layout, poses: np.ndarray, camera: Camera = AVD_CAMERA,
             frame_size: tuple[int, int] = (320, 180), min_pixels: int = 3) -> list[np.ndarray]:
    """Per pose an (m, 6) int64 array of visible objects' boxes (module doc, step 5)."""
    from .render import visible_pixels

    objs = layout.objects()
    n = len(poses)
    out = [np.zeros((0, 6), dtype=np.int64) for _ in range(n)]
    if not objs:
        return out
    W, H = frame_size
    fcam = camera.scaled(W, H)
    sx, sy = camera.width / W, camera.height / H
    corners = np.stack([box_corners(o.lo, o.hi) for o in objs])  # (m, 8, 3)
    jobs = []  # (pose, object index, frame box)
    for i in range(n):
        x, y, th = poses[i]
        c, s = math.cos(th), math.sin(th)
        d = corners - np.array([x, y, camera.mount_height])
        zc = d[..., 0] * c + d[..., 1] * s
        xc = d[..., 0] * s - d[..., 1] * c
        yc = -d[..., 2]
        for m in np.flatnonzero((zc.max(axis=1) > 0.05) & (zc.min(axis=1) < 12.0)):
            if zc[m].min() > 0.05:  # wholly in front: cheap rejection of boxes outside the image
                u = fcam.fx * xc[m] / zc[m] + fcam.cx
                v = fcam.fy * yc[m] / zc[m] + fcam.cy
                if u.max() < -0.5 or u.min() > W - 0.5 or v.max() < -0.5 or v.min() > H - 0.5:
                    continue
            fb = project_box(objs[m].lo, objs[m].hi, fcam, poses[i])
            if fb is not None:
                jobs.append((i, m, fb))
    if not jobs:
        return out
    jp = np.array([j[0] for j in jobs])
    jm = np.array([j[1] for j in jobs])
    rects = np.array([(fb[1], fb[3] + 1, fb[0], fb[2] + 1) for _, _, fb in jobs], dtype=np.int64)
    iids = np.array([objs[m].instance_id for m in jm], dtype=np.int32)
    vis = visible_pixels(layout, camera, poses[jp], rects, iids, frame_size)
    rows: dict[int, list] = {}
    for (i, m, _), (cnt, r0, r1, c0, c1) in zip(jobs, vis):
        if cnt < min_pixels:
            continue
        box = np.array([c0 * sx, r0 * sy, (c1 + 1) * sx - 1, (r1 + 1) * sy - 1])
        full = project_box(objs[m].lo, objs[m].hi, camera, poses[i])
        if full is not None:
            box = np.array([max(box[0], full[0]), max(box[1], full[1]), min(box[2], full[2]), min(box[3], full[3])])
        box = np.round(box).astype(np.int64)
        if box[2] < box[0] or box[3] < box[1]:
            continue
        rows.setdefault(i, []).append([*box, objs[m].instance_id, box_difficulty(box)])
    for i, r in rows.items():
        out[i] = np.array(r, dtype=np.int64)
    return out


# --------------------------------------------------------------------------- targets
def make_targets(layout: Layout, poses: np.ndarray, next_pose: np.ndarray, locations: np.ndarray,
                 boxes: list[np.ndarray], camera: Camera, p: GenParams, rng: np.random.Generator):
    """Targets with destinations and starts (module doc, step 6); and the difficulty limit used per target."""
    from avskit.scene.pose_graph import distances_to

    allb = [(i, b) for i, bs in enumerate(boxes) for b in bs]
    per_obj: dict[int, list] = {}
    for i, b in allb:
        per_obj.setdefault(int(b[4]), []).append((i, b))
    W, H = camera.width, camera.height
    targets: dict[int, Target] = {}
    used: dict[int, int] = {}
    for o in layout.objects():
        seen = per_obj.get(o.instance_id, [])
        dest = []
        level = p.dest_max_difficulty
        for lim in (p.dest_max_difficulty, 3):
            dest = [i for i, b in seen if b[5] <= lim and abs((b[0] + b[2]) / 2 - W / 2) <= W / 4
                    and abs((b[1] + b[3]) / 2 - H / 2) <= 0.4 * H]
            level = lim
            if dest:
                break
        if not dest:
            continue
        dest = np.array(sorted(set(dest)), dtype=np.int64)
        dist = distances_to(next_pose, dest)
        seeing = np.zeros(len(poses), dtype=bool)
        seeing[[i for i, _ in seen]] = True
        starts = []
        bins = p.start_bins
        for lo_, hi_ in zip(bins[:-1], bins[1:]):
            cand = np.flatnonzero((dist >= lo_) & (dist < hi_) & ~seeing)
            if cand.size:
                starts.extend(rng.choice(cand, size=min(p.starts_per_bin, cand.size), replace=False).tolist())
        if not starts:
            continue
        loc = int(np.argmin(np.hypot(locations[:, 0] - o.center[0], locations[:, 1] - o.center[1])))
        targets[o.instance_id] = Target(o.instance_id, o.name, loc, np.array(o.center, float), np.array(o.size, float),
                                        dest, np.array(sorted(starts), dtype=np.int64))
        used[o.instance_id] = level
    return dict(sorted(targets.items())), used


def image_names(n: int, scene_number: int, scan: int = 1) -> list[str]:
    """AVD 15-digit RGB names: type 0 (Home), 3-digit scene number, scan digit, 6-digit index, ``0101``."""
    return [f"0{scene_number % 1000:03d}{scan % 10}{i + 1:06d}0101.jpg" for i in range(n)]


# --------------------------------------------------------------------------- scene
def generate_scene(name: str, difficulty: str, seed: int, params: GenParams | None = None,
                   scene_number: int = 900, timings: dict | None = None) -> Scene:
    """Generate one synthetic :class:`Scene` (module doc); ``scene.meta["layout"]`` holds the layout."""
    from .render import render_depth_strided

    p = params if params is not None else params_for(difficulty)
    rng = np.random.default_rng(seed)
    tm = timings if timings is not None else {}
    t0 = time.perf_counter()
    layout = generate_layout(p, rng, seed)
    positions, poses, next_pose = agent_poses(layout, p)
    tm["layout_poses"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    camera = AVD_CAMERA
    W, H = p.frame_size
    st = p.floor_map.stride
    sub = render_depth_strided(layout, camera, poses, p.frame_size, st)

    def full_depths():
        for k in range(len(poses)):
            d = np.zeros((H, W), dtype=np.uint16)
            d[::st, ::st] = sub[k]
            yield d

    grid = floor_map_from_depth(full_depths(), poses, camera, p.floor_map)
    locations = candidate_locations(grid)
    tm["floor_map"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    vp = p.visibility
    L = compute_visibility(grid, poses, locations, hfov=vp.hfov, max_range=vp.max_range, min_range=vp.min_range)
    tm["visibility"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    boxes = gt_boxes(layout, poses, camera, p.frame_size, p.gt_min_pixels)
    tm["gt_boxes"] = time.perf_counter() - t0
    targets, levels = make_targets(layout, poses, next_pose, locations, boxes, camera, p, rng)
    from .frames import SyntheticFrames

    frames = SyntheticFrames(layout, camera, poses, p.frame_size)
    return Scene(name=name, poses=poses, next_pose=next_pose, grid=grid, locations=locations, L=L, camera=camera,
                 targets=targets, gt_boxes=boxes, image_names=image_names(len(poses), scene_number), frames=frames,
                 difficulty=difficulty, source="synthetic",
                 meta={"layout": layout, "seed": int(seed), "generator_version": GENERATOR_VERSION,
                       "frame_size": tuple(p.frame_size), "dest_difficulty": levels,
                       "floor_map": p.floor_map, "visibility": p.visibility})
