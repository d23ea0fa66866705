"""The target's views for the image detectors (``template``, ``tdid``): checked, cropped, memoised."""
from __future__ import annotations

from typing import Callable

import numpy as np

from avskit.errors import AvskitError


def crop_nonzero(view: np.ndarray) -> np.ndarray:
    """A view crop without its zero padding (empty if the view is all zero)."""
    mask = view.reshape(view.shape[0], view.shape[1], -1).max(axis=2) > 0
    if not mask.any():
        return view[:0]
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return np.ascontiguousarray(view[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1])


def target_views(detector: str, scene, target) -> list[np.ndarray]:
    """The target's views as BGR crops without padding; a one-line error if the scene has none."""
    if scene.frames is None:
        raise AvskitError(f"the {detector} detector needs images, but scene {scene.name!r} has no frames "
                          "(use --detector sim or gt for in-memory scenes)")
    views = [crop_nonzero(np.asarray(v)[..., :3]) for v in scene.frames.target_views(target.instance_id)]
    views = [v for v in views if v.size]
    if not views:
        raise AvskitError(f"the {detector} detector needs views of the target, but scene {scene.name!r} has none "
                          f"for {target.name} ({target.instance_id})")
    return views


class ViewCache:
    """``prepare(target_views(...))`` once per (scene object, target) for one detector."""

    def __init__(self, detector: str, prepare: Callable[[list[np.ndarray]], object]) -> None:
        self.detector, self.prepare = detector, prepare
        self._memo: dict = {}

    def get(self, scene, target):
        key = (id(scene), target.instance_id)
        hit = self._memo.get(key)
        if hit is not None and hit[0] is scene:  # id() of a freed scene can be reused
            return hit[1]
        value = self.prepare(target_views(self.detector, scene, target))
        self._memo[key] = (scene, value)
        return value
