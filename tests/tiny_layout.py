"""A hand-built one-room layout for the scene-writing and camera-world tests: a 4 m × 3 m
room, a table with two objects (AVD ids 5 and 33), a wardrobe."""
from __future__ import annotations

import numpy as np

from avskit_scenes.synthetic.layout import FURNITURE, OBJECT, WALL, Box3D, Layout


def tiny_layout(wardrobe=(.3, .3, .5)) -> Layout:
    """The layout; ``wardrobe``: the wardrobe's colour (a dark one tests depth holes)."""
    lay = Layout("easy", 0, (0.0, 0.0, 4.0, 3.0), 2.5, rooms=[(0.0, 0.0, 4.0, 3.0)])
    g = np.array([0.8, 0.8, 0.8])
    for c, s in (((2, -0.05, 1.25), (4.2, 0.1, 2.5)), ((2, 3.05, 1.25), (4.2, 0.1, 2.5)),
                 ((-0.05, 1.5, 1.25), (0.1, 3.0, 2.5)), ((4.05, 1.5, 1.25), (0.1, 3.0, 2.5))):
        lay.boxes.append(Box3D(WALL, np.array(c, float), np.array(s, float), g, 1))
    lay.boxes.append(Box3D(FURNITURE, np.array([3.4, 1.5, 0.375]), np.array([0.8, 1.2, 0.75]),
                           np.array([.5, .3, .2]), 2))
    lay.boxes.append(Box3D(FURNITURE, np.array([0.3, 2.6, 1.0]), np.array([0.6, 0.8, 2.0]),
                           np.array(wardrobe, float), 3))
    lay.boxes.append(Box3D(OBJECT, np.array([3.3, 1.3, 0.85]), np.array([0.12, 0.12, 0.2]),
                           np.array([.9, .1, .1]), 4, 5, "coca_cola_glass_bottle"))
    lay.boxes.append(Box3D(OBJECT, np.array([3.5, 1.8, 0.82]), np.array([0.1, 0.1, 0.14]),
                           np.array([.1, .2, .9]), 5, 33, "red_cup"))
    return lay
