"""Random-walk baseline: every action uniform over the legal ones."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from avskit.interfaces import Planner, legal_actions

if TYPE_CHECKING:
    from avskit.scene import Scene


class RandomPlanner(Planner):
    """Uniform random choice among the legal actions, drawn from the episode's rng."""

    name = "random"
    summary = "random walk: uniform over the legal actions (baseline)"

    def __init__(self, options: "Planner.Options | None" = None) -> None:
        super().__init__(options)
        self._next_pose: np.ndarray | None = None

    def reset(self, scene: "Scene", start: int, rng: np.random.Generator) -> None:
        """Remember the pose graph; the walk has no other state."""
        self._next_pose = scene.next_pose

    def plan(self, particles: np.ndarray, pose: int, visited: np.ndarray,
             rng: np.random.Generator) -> int:
        """A legal action at ``pose``, uniformly at random (the belief is ignored)."""
        if self._next_pose is None:
            raise RuntimeError("random: plan() before reset()")
        legal = legal_actions(self._next_pose, int(pose))
        if legal.size == 0:
            raise RuntimeError(f"random: pose {pose} has no legal action")
        return int(legal[rng.integers(legal.size)])
