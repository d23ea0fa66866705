"""The 3D layout of a synthetic apartment: axis-aligned boxes in the avskit world frame.

World frame as in :mod:`avskit.scene`: floor = x–y plane (metres), z up, floor at z = 0.
The generator (:mod:`avskit_scenes.synthetic`) makes a Layout; the renderer
(:mod:`avskit_scenes.render`) ray-casts it into RGB-D frames; the AVD writer stores the
frames. A Scene made from a layout keeps it in ``scene.meta["layout"]``.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: box kinds
WALL, FURNITURE, OBJECT = "wall", "furniture", "object"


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

    def objects(self) -> list[Box3D]:
        return [b for b in self.boxes if b.kind == OBJECT]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(m, 3) lower and upper corners of every box, for vectorised ray casting."""
        lo = np.array([b.lo for b in self.boxes], dtype=np.float64).reshape(-1, 3)
        hi = np.array([b.hi for b in self.boxes], dtype=np.float64).reshape(-1, 3)
        return lo, hi
