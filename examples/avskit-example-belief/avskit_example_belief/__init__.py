"""A third-party belief updater for avskit, in a few dozen lines.

``nearby``: like the exploration belief (only locations not yet observed), but each
particle is drawn with probability ∝ exp(−distance / scale) from the agent, so POMCP
plans towards the nearest unexplored areas first. Install with ``pip install .`` and run
``avskit search --belief nearby``.
"""
from dataclasses import dataclass, field

import numpy as np

from avskit.hookspecs import hookimpl
from avskit.interfaces import BeliefUpdater


class NearbyBelief(BeliefUpdater):
    name = "nearby"
    summary = "unobserved locations, weighted towards the agent (example plugin)"

    @dataclass(frozen=True)
    class Options:
        n_particles: int = field(default=1024, metadata={"help": "particles drawn after every step"})
        scale: float = field(default=2.0, metadata={"help": "distance (m) at which a location's weight falls by 1/e"})

    def reset(self, scene, first, rng):
        self.scene = scene
        self.unseen = np.ones(scene.k, dtype=bool)
        return self._sample(first, rng)

    def update(self, step, rng):
        return self._sample(step.observation, rng)

    def _sample(self, obs, rng):
        if not obs.detected:
            self.unseen &= ~obs.fov
        if not self.unseen.any():
            self.unseen[:] = True
        xy = self.scene.poses[obs.pose, :2]
        dist = np.hypot(*(self.scene.locations - xy).T)
        w = np.where(self.unseen, np.exp(-dist / self.options.scale), 0.0)
        return rng.choice(self.scene.k, self.options.n_particles, p=w / w.sum()).astype(np.int32)


@hookimpl
def register_belief_updaters(register):
    register(NearbyBelief)
