"""The frames of an AVD scene folder: lazy RGB, depth and target views, as stored on disk.

:class:`AVDFrames` is the :class:`avskit.scene.FrameSource` of a loaded AVD scene. It reads
``jpg_rgb/<name>``, ``high_res_depth/<depth name>`` and the target views on demand and
maps between the Scene's full-resolution boxes and the pixels of the stored images
(:class:`~avskit_scenes.frames.BoxScaling`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from avskit.errors import DatasetError
from avskit.scene import Camera

from .avd_files import depth_name
from .frames import BoxScaling


class AVDFrames(BoxScaling):
    """Lazy RGB-D frames of one scene folder, returned as stored on disk.

    ``camera`` is the camera of the stored RGB images (the Scene's full-resolution camera
    scaled to their size); ``box_scale`` = (sx, sy) maps full-resolution boxes (the
    Scene's ``gt_boxes``, detector outputs in Scene pixels) to stored-image pixels
    (multiply x by sx, y by sy); ``scale`` = 1 / sx, as the synthetic frames have it.
    Depth may be stored at another size than RGB: use the depth array's own shape
    (:func:`avskit.scene.localisation.localise_in_frame` does).
    """

    def __init__(self, scene_dir: Path, image_names: list[str], full_camera: Camera,
                 image_size: tuple[int, int], instance_names: dict[int, str], views_dir: str = "") -> None:
        self.scene_dir = Path(scene_dir)
        self.image_names = list(image_names)
        self.full_camera = full_camera
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.camera = full_camera.scaled(*self.image_size) if self.image_size != (full_camera.width, full_camera.height) else full_camera
        self.box_scale = (self.image_size[0] / full_camera.width, self.image_size[1] / full_camera.height)
        #: full-resolution pixels per stored pixel (as :class:`avskit_scenes.frames.SyntheticFrames`)
        self.scale = full_camera.width / self.image_size[0]
        self.instance_names = dict(instance_names)
        self.views_dir = views_dir
        self._views: dict[int, list[np.ndarray]] = {}

    def rgb_path(self, pose: int) -> Path:
        return self.scene_dir / "jpg_rgb" / self.image_names[pose]

    def depth_path(self, pose: int) -> Path:
        return self.scene_dir / "high_res_depth" / depth_name(self.image_names[pose])

    def bgr(self, pose: int) -> np.ndarray:
        import cv2

        p = self.rgb_path(pose)
        img = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if img is None:
            raise DatasetError(f"scene {self.scene_dir.name!r}: cannot read {p}")
        return img

    def depth(self, pose: int) -> np.ndarray:
        import cv2

        p = self.depth_path(pose)
        d = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        if d is None:
            raise DatasetError(f"scene {self.scene_dir.name!r}: cannot read {p}")
        if d.ndim == 3:
            d = d[..., 0]
        return d.astype(np.uint16, copy=False)

    def target_view_paths(self, instance_id: int) -> list[Path]:
        name = self.instance_names.get(int(instance_id))
        if not name:
            return []
        base = Path(self.views_dir) if self.views_dir else self.scene_dir / "target_views"
        found = sorted((base / name).glob("*.jpg")) + sorted((base / name).glob("*.png"))
        if not found:
            found = sorted(base.glob(f"{name}*.jpg")) + sorted(base.glob(f"{name}*.png"))
        return found

    def target_views(self, instance_id: int) -> list[np.ndarray]:
        import cv2

        if instance_id not in self._views:
            views = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in self.target_view_paths(instance_id)]
            self._views[instance_id] = [v for v in views if v is not None]
        return self._views[instance_id]
