"""``visual``: POMP's robust visual docking, re-detecting and replanning at every step."""
from __future__ import annotations

from avskit.interfaces import DockingStrategy, Exit

from .common import DockingOptions, plan_to


class VisualDocking(DockingStrategy):
    """POMP's robust visual docking: the detector runs at every docking step; a new
    detection re-estimates the location and replans; losing the target keeps the last
    estimate."""

    name = "visual"
    summary = "re-detect at every docking step and replan; keep the last estimate when lost (POMP)"
    Options = DockingOptions

    def dock(self, env, exit: Exit) -> str:
        location = exit.location
        dest, path = plan_to(env, location, self.options)
        while True:
            if path is None:
                return "no_path"
            if not path:
                return "reached"
            if env.moves_left <= 0:
                return "step_limit"
            env.step(path[0])
            obs = env.observe()
            if obs.detected and obs.detections[0].location != location:
                location = obs.detections[0].location
                dest, path = plan_to(env, location, self.options)
            else:
                path = path[1:]
