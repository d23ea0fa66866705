"""A third-party belief updater for avskit, in a few dozen lines.

``nearby``: like the exploration belief (only locations not yet observed), but each
particle is drawn with probability ∝ exp(−distance / scale) from the agent, so POMCP
plans towards the nearest unexplored areas first. Install with ``pip install .`` and run
``avskit search --belief nearby``.

It also adds a command (the ``register_commands`` hook): ``avskit nearby-weights SCENE
--pose N`` prints the locations the belief favours at a pose, before anything is observed.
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


def _weights(scene, pose: int, scale: float) -> np.ndarray:
    """Normalised weight of every location seen from nowhere yet, as ``_sample`` uses them."""
    xy = scene.poses[pose, :2]
    w = np.exp(-np.hypot(*(scene.locations - xy).T) / scale)
    return w / w.sum()


@hookimpl
def register_commands(cli):
    import typer

    @cli.command("nearby-weights")
    def nearby_weights(scene: str = typer.Argument(..., help="Scene name (e.g. easy)."),
                       pose: int = typer.Option(0, help="Agent pose index."),
                       scale: float = typer.Option(2.0, help="Distance scale (m), as the belief's option."),
                       top: int = typer.Option(5, min=1, help="How many locations to print.")):
        """Print the locations the 'nearby' belief favours at a pose (JSON, best first)."""
        import json

        import avskit
        from avskit.errors import AvskitError

        sc = avskit.load_scene(scene)
        if not 0 <= pose < sc.n:
            raise AvskitError(f"pose {pose} out of range 0..{sc.n - 1}")
        w = _weights(sc, pose, scale)
        best = np.argsort(-w)[:top]
        typer.echo(json.dumps([{"location": int(j), "weight": round(float(w[j]), 6)} for j in best]))
