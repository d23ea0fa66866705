"""Object placement of the ``camera`` world: the catalogue's products, look-alikes together.

As :func:`~.objects.place_objects` (``n_objects`` instances on tables, desks, sideboards and
counters, 5 cm inside the top's edges), with three differences: each product has its
catalogue size and a random quarter-turn yaw (:mod:`.catalogue`); footprints keep a gap of
:data:`MIN_GAP`; and when an instance of a family (:data:`~.catalogue.FAMILIES`) is drawn, each
other member joins it with probability :data:`FAMILY_PROB`, placed :data:`FAMILY_DISTANCE`
from it on the same surface where it fits (else anywhere, like a new draw).
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from avskit_scenes.synthetic.catalogue import CATALOGUE, families, placed_size, product
from avskit_scenes.synthetic.furniture import OBJECT_SUPPORT
from avskit_scenes.synthetic.layout import OBJECT, Box3D

if TYPE_CHECKING:
    from avskit_scenes.synthetic.params import GenParams

#: chance that each other member of a drawn instance's family is in the scene too. AVD's homes
#: hold several members of a family, often on the same or a nearby surface; 0.6 is our
#: estimate of how often, NOT a count: the fraction of AVD scans holding an instance that also
#: hold each other member should be counted from AVD's annotations (instance ids per scan) and
#: replace it (docs/scenes.md, "The camera world")
FAMILY_PROB = 0.6
#: centre distance (m) of a joining member from the member it joins: side by side on one
#: surface (a hand's width to an arm's length apart); an estimate like :data:`FAMILY_PROB`
FAMILY_DISTANCE = (0.12, 0.6)
#: the least gap (m) between two footprints
MIN_GAP = 0.03


def draw_order(n: int, rng: np.random.Generator) -> list[tuple[int, int]]:
    """(instance id, the id it joins or 0) for ``n`` instances: a random draw, families joining."""
    fam = families()
    pool = [int(i) + 1 for i in rng.permutation(len(CATALOGUE))]
    order: list[tuple[int, int]] = []
    while pool and len(order) < n:
        iid = pool.pop(0)
        order.append((iid, 0))
        others = [m for m in fam[product(iid).family] if m != iid]
        for m in rng.permutation(others) if others else []:
            if len(order) < n and int(m) in pool and rng.uniform() < FAMILY_PROB:
                pool.remove(int(m))
                order.append((int(m), iid))
    return order


def _fits(c: np.ndarray, s: np.ndarray, top: Box3D, placed: list[tuple[np.ndarray, np.ndarray]]) -> bool:
    lo, hi = top.lo, top.hi
    if c[0] - s[0] / 2 < lo[0] + 0.05 or c[0] + s[0] / 2 > hi[0] - 0.05:
        return False
    if c[1] - s[1] / 2 < lo[1] + 0.05 or c[1] + s[1] / 2 > hi[1] - 0.05:
        return False
    return all(abs(c[0] - q[0]) >= (s[0] + t[0]) / 2 + MIN_GAP or abs(c[1] - q[1]) >= (s[1] + t[1]) / 2 + MIN_GAP
               for q, t in placed)


def place_catalogue_objects(p: GenParams, rng: np.random.Generator, furniture: list[Box3D]) -> list[Box3D]:
    """The catalogue's products on the object-holding ``furniture`` (module docstring)."""
    lows = [b for b in furniture if b.name in OBJECT_SUPPORT]
    if not lows:
        return []
    area = np.array([b.size[0] * b.size[1] for b in lows])
    boxes: list[Box3D] = []
    placed: list[tuple[np.ndarray, np.ndarray]] = []
    where: dict[int, tuple[int, np.ndarray]] = {}  # instance id → (support index, centre xy)
    for iid, near in draw_order(p.n_objects, rng):
        yaw = int(rng.integers(4))
        s = placed_size(iid, yaw)
        for attempt in range(120):
            if near in where and attempt < 60:  # beside the member it joins, on its surface
                k, q = where[near]
                r, a = rng.uniform(*FAMILY_DISTANCE), rng.uniform(0, 2 * math.pi)
                c = q + r * np.array([math.cos(a), math.sin(a)])
            else:
                k = int(rng.choice(len(lows), p=area / area.sum()))
                lo, hi = lows[k].lo, lows[k].hi
                c = np.array([rng.uniform(lo[0], hi[0]), rng.uniform(lo[1], hi[1])])
            if not _fits(c, s, lows[k], placed):
                continue
            top = lows[k].hi[2]
            prod = product(iid)
            boxes.append(Box3D(OBJECT, np.array([c[0], c[1], top + s[2] / 2]), s, prod.color, 0, iid, prod.name, yaw))
            placed.append((c, s))
            where[iid] = (k, c)
            break
    return boxes
