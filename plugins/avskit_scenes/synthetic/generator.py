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
   inside one map cell. Rooms, doors and walls: :mod:`.rooms`; furniture:
   :mod:`.furniture`; objects: :mod:`.objects`.
2. **Poses** (:func:`~.pose_lattice.agent_poses`, :mod:`.pose_lattice`): positions on a 0.3 m lattice (world-aligned) with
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

import math
import time
from dataclasses import dataclass, field

import numpy as np

from avskit.scene.floor_map import FloorMapParams, candidate_locations, floor_map_from_depth
from avskit.scene.projection import box_corners, box_difficulty, project_box
from avskit.scene import AVD_CAMERA, Camera, Scene, Target
from avskit.scene.visibility import VisibilityParams, compute_visibility

from avskit_scenes.synthetic.layout import Layout
from avskit_scenes.synthetic.furniture import furnish
from avskit_scenes.synthetic.objects import AVD_INSTANCES, place_objects
from avskit_scenes.synthetic.rooms import apartment_bounds, door_centres, place_doors, room_grid, wall_boxes
from avskit_scenes.synthetic.params import GenParams
from avskit_scenes.synthetic.pose_lattice import N_HEADINGS, agent_poses

#: bump when the output of the generator changes (invalidates on-disk caches)
GENERATOR_VERSION = 2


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
    if kw.get("world", "v1") != "v1":  # the camera world's frames are AVD's size unless given
        from avskit_scenes.synthetic.camera_world import CAMERA_FRAME_SIZE, check_world

        check_world(kw["world"])
        kw.setdefault("frame_size", CAMERA_FRAME_SIZE)
    return GenParams(difficulty=difficulty, **kw)


# --------------------------------------------------------------------------- layout
def generate_layout(p: GenParams, rng: np.random.Generator, seed: int = 0) -> Layout:
    """A random apartment (walls, doors, furniture, objects) for ``p``, drawn from ``rng`` (module
    docstring, step 1): :mod:`.rooms`, :mod:`.furniture`, :mod:`.objects`."""
    xs, ys, rooms = room_grid(p, rng)
    doors = place_doors(p, rng, xs, ys)
    boxes = wall_boxes(p, rng, xs, ys, doors)
    furniture = furnish(p, rng, rooms, door_centres(doors, xs, ys))
    boxes += furniture
    if p.world == "camera":
        from avskit_scenes.synthetic.lookalikes import place_catalogue_objects

        boxes += place_catalogue_objects(p, rng, furniture)
    else:
        boxes += place_objects(p, rng, furniture)
    return Layout(p.difficulty, int(seed), apartment_bounds(xs, ys), p.wall_height, boxes,
                  [tuple(map(float, r)) for r in rooms], int(rng.integers(1 << 30)), p.world)


# --------------------------------------------------------------------------- GT boxes
def gt_boxes(layout: Layout, poses: np.ndarray, camera: Camera = AVD_CAMERA,
             frame_size: tuple[int, int] = (320, 180), min_pixels: int = 3) -> list[np.ndarray]:
    """Per pose an (m, 6) int64 array of visible objects' boxes (module doc, step 5)."""
    from avskit_scenes.synthetic.render import visible_pixels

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
    from avskit_scenes.synthetic.render import render_depth_strided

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
    from avskit_scenes.synthetic.camera_world import frames_for

    frames = frames_for(p.world, layout, camera, poses, p.frame_size)
    return Scene(name=name, poses=poses, next_pose=next_pose, grid=grid, locations=locations, L=L, camera=camera,
                 targets=targets, gt_boxes=boxes, image_names=image_names(len(poses), scene_number), frames=frames,
                 difficulty=difficulty, source="synthetic",
                 meta={"layout": layout, "seed": int(seed), "generator_version": GENERATOR_VERSION,
                       "frame_size": tuple(p.frame_size), "dest_difficulty": levels,
                       "floor_map": p.floor_map, "visibility": p.visibility, "world": p.world})


__all__ = ["GENERATOR_VERSION", "AVD_INSTANCES", "N_HEADINGS", "GenParams", "params_for", "generate_layout",
           "agent_poses", "gt_boxes", "make_targets", "image_names", "generate_scene"]
