"""``prob``: probabilistic docking, a shortest path to the exit location's destination pose."""
from __future__ import annotations

from avskit.interfaces import DockingStrategy, Exit

from .common import DockingOptions, plan_to


class ProbDocking(DockingStrategy):
    """Probabilistic docking: go to the destination pose of the exit location by a shortest
    path; the detector is not used while docking (paper §3.3.3)."""

    name = "prob"
    summary = "shortest path (Dijkstra on G) to the pose facing the exit location; no detector"
    Options = DockingOptions

    def dock(self, env, exit: Exit) -> str:
        dest, path = plan_to(env, exit.location, self.options)
        if path is None:
            return "no_path"
        for a in path:
            if env.moves_left <= 0:
                return "step_limit"
            env.step(a)
        return "reached"
