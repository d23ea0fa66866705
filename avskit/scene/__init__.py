"""The scene model: everything an episode needs about an environment, as numpy arrays.

Holds the :class:`Scene` data model (``model``), the pose graph and its shortest paths
(``pose_graph``), the floor map built from depth (``floor_map``), visibility ``L``
(``visibility``), camera projection (``projection``) and the localisation of a detected
box on the map (``localisation``); see docs/design.md §2.

Imports only :mod:`avskit.errors` and :mod:`avskit.runtime`.
"""
from avskit.scene.model import (ACTIONS, AVD_CAMERA, EXTRA_ACTIONS, Camera, Cell, FrameSource, GridMap, Scene,
                                Target, crop_window, frame_crop, max_crop_scale, scaled_size)

__all__ = ["ACTIONS", "AVD_CAMERA", "EXTRA_ACTIONS", "Camera", "Cell", "FrameSource", "GridMap", "Scene", "Target",
           "crop_window", "frame_crop", "max_crop_scale", "scaled_size"]
