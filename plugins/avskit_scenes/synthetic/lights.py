"""The lights of the ``camera`` world: ceiling lights per room, and the turntable's studio light.

Each room gets point lights 5 cm below the ceiling: one at its centre, or two on its long axis
(at ¼ and ¾) when the room is longer than :data:`TWO_LIGHTS_OVER` m. A light's luminous flux
is drawn per scene from :data:`LUMENS` (the rated output of the household bulbs a ceiling
fixture holds: 800 lm is the usual "60 W equivalent" LED, 1600 lm the "100 W equivalent"),
its colour from :data:`WHITES` (warm white 2700 K to neutral 4000 K, the usual range of
household bulbs). Its intensity is lm / 4π candela (an isotropic point source), falling off as
1/d²; :data:`EXPOSURE` turns candela into the renderer's units (a fixed camera exposure).
Everything is a function of the layout's ``light_seed``: deterministic per scene.
"""
from __future__ import annotations

import math

import numpy as np

#: luminous flux of one ceiling light (lm): household bulbs, "60 W" to "100 W equivalent" ratings
LUMENS = (800.0, 1600.0)
#: the light colours (RGB weights) of 2700 K (warm white) and 4000 K (neutral white) bulbs
WHITES = (np.array([1.0, 0.84, 0.66]), np.array([1.0, 0.94, 0.88]))
#: renderer units per candela: a fixed exposure, chosen so that a 1200 lm light 1.7 m above a
#: white table top lights it to 0.9 of full scale (a camera setting, not a property of a room)
EXPOSURE = 0.9 / (1200.0 / (4 * math.pi) / 1.7 ** 2)
#: rooms longer than this (m) get two ceiling lights on their long axis
TWO_LIGHTS_OVER = 4.5
#: ambient light (the indirect light a ray caster does not trace), in renderer units
AMBIENT = 0.18
#: the turntable's background grey and its light: one point light above and beside the camera
STUDIO_BACKGROUND = (0.5, 0.5, 0.5)
#: its flux: the product's front (0.7 m from the camera, the light 0.5 m above it) is lit to 0.9
#: of full scale, as a table top under a ceiling light (:data:`EXPOSURE`)
STUDIO_LUMENS = 0.9 * (0.7 ** 2 + 0.5 ** 2) ** 1.5 / 0.7 / EXPOSURE * 4 * math.pi


def _row(x, y, z, lumens, white, room) -> list[float]:
    rgb = white * lumens / (4 * math.pi) * EXPOSURE
    return [x, y, z, *rgb.tolist(), float(room), float(rgb.sum())]


def room_lights(rooms, wall_height: float, light_seed: int) -> np.ndarray:
    """(n, 8) float64: x, y, z, r, g, b (renderer units at 1 m), room index, luminance weight."""
    rng = np.random.default_rng([int(light_seed), 0x119])
    rows = []
    for k, (x0, y0, x1, y1) in enumerate(rooms):
        lm = rng.uniform(*LUMENS)
        a = rng.uniform()
        white = (1 - a) * WHITES[0] + a * WHITES[1]
        w, h = x1 - x0, y1 - y0
        z = wall_height - 0.05
        if max(w, h) > TWO_LIGHTS_OVER:
            for f in (0.25, 0.75):
                x, y = (x0 + f * w, (y0 + y1) / 2) if w >= h else ((x0 + x1) / 2, y0 + f * h)
                rows.append(_row(x, y, z, lm, white, k))
        else:
            rows.append(_row((x0 + x1) / 2, (y0 + y1) / 2, z, lm, white, k))
    return np.array(rows, dtype=np.float64).reshape(-1, 8)


def studio_light(target: np.ndarray, camera_xy: np.ndarray) -> np.ndarray:
    """The turntable's light: 0.5 m above the target, over the camera's position (turns with it)."""
    x, y = float(camera_xy[0]), float(camera_xy[1])
    return np.array([_row(x, y, float(target[2]) + 0.5, STUDIO_LUMENS, np.ones(3), -1)], dtype=np.float64)
