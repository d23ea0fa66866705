"""The generator's parameters (defaults per difficulty: :func:`avskit_scenes.synthetic.generator.params_for`)."""
from __future__ import annotations

from dataclasses import dataclass, field

from avskit.scene.floor_map import FloorMapParams
from avskit.scene.visibility import VisibilityParams

from avskit_scenes.synthetic.layout import WORLDS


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
    #: the world rendered: ``v1`` (the default: boxes with per-scene colours, one directional
    #: light) or ``camera`` (the object catalogue, look-alikes placed together, ceiling lights
    #: per room, turntable target views, and every frame through the camera model of
    #: :mod:`avskit_scenes.synthetic.camera_world` at 1920×1080 by default; docs/scenes.md)
    world: str = "v1"

    def __post_init__(self) -> None:
        if self.world not in WORLDS:
            raise ValueError(f"unknown world {self.world!r}; known: {', '.join(WORLDS)}")
