"""The 3D layout of a synthetic apartment: axis-aligned boxes in the avskit world frame.

World frame as in :mod:`avskit.scene`: floor = x–y plane (metres), z up, floor at z = 0.
The generator (:mod:`avskit_scenes.synthetic.source`) makes a Layout; the renderer
(:mod:`avskit_scenes.synthetic.render`) ray-casts it into RGB-D frames; the AVD writer stores the
frames. A Scene made from a layout keeps it in ``scene.meta["layout"]``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: box kinds
WALL, FURNITURE, OBJECT = "wall", "furniture", "object"
#: the worlds a scene can be generated in (``GenParams.world``, ``Layout.world``), the default first
WORLDS = ("v1", "camera")


@dataclass
class Box3D:
    """An axis-aligned box. ``texture`` seeds its procedural texture; ``instance_id`` > 0 for objects."""

    kind: str
    center: np.ndarray  # (3,) x, y, z of the centre (m)
    size: np.ndarray  # (3,) extent along x, y, z (m)
    color: np.ndarray  # (3,) base colour, RGB 0..1
    texture: int = 0
    instance_id: int = 0
    name: str = ""
    yaw: int = 0  # quarter turns of a catalogue product's front from +x (``camera`` world)

    @property
    def lo(self) -> np.ndarray:
        return np.asarray(self.center) - np.asarray(self.size) / 2

    @property
    def hi(self) -> np.ndarray:
        return np.asarray(self.center) + np.asarray(self.size) / 2


@dataclass
class Layout:
    """Walls, furniture and object instances of one apartment, plus room rectangles."""

    difficulty: str
    seed: int
    bounds: tuple[float, float, float, float]  # xmin, ymin, xmax, ymax of the floor
    wall_height: float
    boxes: list[Box3D] = field(default_factory=list)
    rooms: list[tuple[float, float, float, float]] = field(default_factory=list)  # floor rectangles
    light_seed: int = 0
    #: the world it is rendered in: ``v1`` (boxes, per-scene colours, one directional light) or
    #: ``camera`` (the catalogue's products, ceiling lights per room: docs/scenes.md)
    world: str = "v1"

    def objects(self) -> list[Box3D]:
        return [b for b in self.boxes if b.kind == OBJECT]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(m, 3) lower and upper corners of every box, for vectorised ray casting."""
        lo = np.array([b.lo for b in self.boxes], dtype=np.float64).reshape(-1, 3)
        hi = np.array([b.hi for b in self.boxes], dtype=np.float64).reshape(-1, 3)
        return lo, hi


def layout_to_dict(layout: Layout) -> dict:
    """A JSON-able dict of a layout (round-trips with :func:`layout_from_dict`)."""
    d = {
        "difficulty": layout.difficulty, "seed": int(layout.seed), "bounds": [float(v) for v in layout.bounds],
        "wall_height": float(layout.wall_height), "light_seed": int(layout.light_seed),
        "rooms": [[float(v) for v in r] for r in layout.rooms],
        "boxes": [{"kind": b.kind, "center": [float(v) for v in b.center], "size": [float(v) for v in b.size],
                   "color": [float(v) for v in b.color], "texture": int(b.texture),
                   "instance_id": int(b.instance_id), "name": b.name, **({"yaw": int(b.yaw)} if b.yaw else {})}
                  for b in layout.boxes],
    }
    if layout.world != "v1":  # a v1 layout's file is what it was before worlds existed
        d["world"] = layout.world
    return d


def layout_from_dict(d: dict) -> Layout:
    """The inverse of :func:`layout_to_dict`."""
    boxes = [Box3D(b["kind"], np.array(b["center"], float), np.array(b["size"], float), np.array(b["color"], float),
                   int(b.get("texture", 0)), int(b.get("instance_id", 0)), b.get("name", ""), int(b.get("yaw", 0)))
             for b in d["boxes"]]
    return Layout(d["difficulty"], int(d["seed"]), tuple(d["bounds"]), float(d["wall_height"]), boxes,
                  [tuple(r) for r in d.get("rooms", [])], int(d.get("light_seed", 0)), str(d.get("world", "v1")))
