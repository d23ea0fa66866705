"""Docking strategies: ``prob`` (Dijkstra on G, no detector) and ``visual`` (POMP)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from avskit.interfaces import DockingStrategy, Exit
from avskit.pose_graph import shortest_actions

from .destination import destination_pose


@dataclass(frozen=True)
class DockingOptions:
    """Options of the ``prob`` and ``visual`` docking strategies."""

    facing_tol_deg: float = field(default=15.0, metadata={
        "help": "max angle between the destination's heading and its bearing to the location (degrees)"})
    min_distance: float = field(default=0.6, metadata={
        "help": "preferred minimum distance of the destination pose from the location (m)"})


def _plan(env, location: int, opts: DockingOptions):
    dest = destination_pose(env.scene, location, env.pose, facing_tol=math.radians(opts.facing_tol_deg),
                            min_distance=opts.min_distance)
    if dest is None:
        return None, None
    return dest, shortest_actions(env.scene.next_pose, env.pose, [dest])


class ProbDocking(DockingStrategy):
    """Probabilistic docking: go to the destination pose of the exit location by a shortest
    path; the detector is not used while docking (paper §3.3.3)."""

    name = "prob"
    summary = "shortest path (Dijkstra on G) to the pose facing the exit location; no detector"
    Options = DockingOptions

    def dock(self, env, exit: Exit) -> str:
        dest, path = _plan(env, exit.location, self.options)
        if path is None:
            return "no_path"
        for a in path:
            if env.moves_left <= 0:
                return "step_limit"
            env.step(a)
        return "reached"


class VisualDocking(DockingStrategy):
    """POMP's robust visual docking: the detector runs at every docking step; a new
    detection re-estimates the location and replans; losing the target keeps the last
    estimate."""

    name = "visual"
    summary = "re-detect at every docking step and replan; keep the last estimate when lost (POMP)"
    Options = DockingOptions

    def dock(self, env, exit: Exit) -> str:
        location = exit.location
        dest, path = _plan(env, location, self.options)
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
                dest, path = _plan(env, location, self.options)
            else:
                path = path[1:]
