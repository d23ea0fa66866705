"""The ``camera`` world: every rendered frame goes through the camera model (:mod:`.camera_model`).

``GenParams.world`` picks the world: ``"v1"`` (the default: the ray caster's clean frames,
stored as the AVD writer's JPEG-92) or ``"camera"`` (:data:`WORLDS`). In the camera world:

* frames are rendered at ``GenParams.frame_size`` (default :data:`CAMERA_FRAME_SIZE`,
  AVD's 1920×1080) and developed by :func:`~.camera_model.develop` with the seed
  :func:`frame_seed` (a hash of the layout's difficulty, generator seed and light seed, and
  the pose index), so a scene generated in memory and the same scene written to disk have
  the same pixels;
* :class:`CameraFrames` (the in-memory frames) return the *decoded JPEG*, and the AVD
  writer stores the very same JPEG bytes (:func:`camera_frame`), so a detector sees
  identical pixels either way;
* crops are cut from the stored frame (there is no cleaner full-size picture to crop from).
"""
from __future__ import annotations

import hashlib

import numpy as np

from avskit_scenes.synthetic.camera_model import CameraParams, decode_jpeg, develop
from avskit_scenes.synthetic.frames import SyntheticFrames, _pose_index
from avskit_scenes.synthetic.layout import WORLDS

#: the camera world's default frame size: AVD's colour frames (a Kinect v2's 1920×1080)
CAMERA_FRAME_SIZE = (1920, 1080)
#: the camera model of the camera world
CAMERA = CameraParams()


def check_world(world: str) -> str:
    """``world`` if known, else a ValueError naming the known ones."""
    if world not in WORLDS:
        raise ValueError(f"unknown world {world!r}; known: {', '.join(WORLDS)}")
    return world


#: the modules whose source determines a camera-world frame (hashed by :func:`world_key`)
CAMERA_MODULES = ("camera_model.py", "camera_depth.py", "camera_world.py")


def world_key(world: str) -> str:
    """What a scene's cache key gets for its world: "" for ``v1`` (its keys stay as they were), else
    ``-<world><hash of the camera model's sources>``, so an edited camera model never reads stale scenes."""
    if check_world(world) == "v1":
        return ""
    from pathlib import Path

    h = hashlib.sha256()
    for m in CAMERA_MODULES:
        h.update((Path(__file__).parent / m).read_bytes())
    return f"-{world}{h.hexdigest()[:8]}"


def frame_seed(layout, pose_index: int) -> int:
    """The camera model's seed of one pose: a hash of the layout's identity and the pose index."""
    key = f"{layout.difficulty}|{int(layout.seed)}|{int(layout.light_seed)}|{int(pose_index)}"
    return int.from_bytes(hashlib.sha256(key.encode()).digest()[:8], "little") >> 1


def camera_frame(layout, camera, pose, pose_index: int, size: tuple[int, int],
                 params: CameraParams = CAMERA) -> tuple[bytes, np.ndarray, np.ndarray]:
    """(JPEG bytes, depth uint16 mm, instance ids) of one pose rendered at ``size`` and developed."""
    from avskit_scenes.synthetic.render import render

    bgr, depth, ids = render(layout, camera, pose, size)
    extra = None
    if params.depth_size is not None and tuple(params.depth_size) != tuple(size):
        extra = render(layout, camera, pose, tuple(params.depth_size))
    jpeg, d = develop(bgr, depth, frame_seed(layout, pose_index), params, ids, extra)
    return jpeg, d, ids


class CameraFrames(SyntheticFrames):
    """:class:`~.frames.SyntheticFrames` of the camera world: each pose's frame as the camera
    stores it (the decoded JPEG, the camera model's depth; the instance ids are the clean
    render's). Depth is at :attr:`CameraParams.depth_size` when that is set."""

    world = "camera"

    def __init__(self, layout, camera, poses, image_size=CAMERA_FRAME_SIZE, cache_size: int = 8,
                 params: CameraParams = CAMERA) -> None:
        super().__init__(layout, camera, poses, image_size, cache_size)
        self.params = params

    def _render(self, pose: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        jpeg, depth, ids = camera_frame(self.layout, self.full_camera, self.poses[pose], pose,
                                        self.image_size, self.params)
        return decode_jpeg(jpeg), depth, ids

    @property
    def max_crop_scale(self) -> float:
        """1: crops come from the stored frame, as from an AVD folder without full-size images."""
        return 1.0

    def crop(self, pose: int, box, scale: float) -> np.ndarray:
        """BGR of ``box`` (stored-frame pixels, inclusive) cut from the stored frame (scale ≤ 1 → the frame's size)."""
        from avskit_scenes.synthetic.crops import crop_window, scaled_size

        pose = _pose_index(pose, len(self.poses))
        size = scaled_size(self.image_size, scale, self.max_crop_scale)
        r0, r1, c0, c1 = crop_window(box, self.image_size, size)
        out = self.bgr(pose)[r0:r1, c0:c1].copy()
        out.setflags(write=False)
        return out


def frames_for(world: str, layout, camera, poses, image_size):
    """The in-memory frames of a scene of ``world``."""
    if check_world(world) == "camera":
        return CameraFrames(layout, camera, poses, image_size)
    return SyntheticFrames(layout, camera, poses, image_size)


def flat_residual(stored: np.ndarray, clean: np.ndarray, patch: int = 8, flat_std: float = 0.5,
                  how: str = "median") -> float:
    """Median noise left in flat regions of a stored frame, in grey levels (NaN: no flat patch).

    ``patch``×``patch`` blocks (the JPEG grid) whose clean render (BGR, same size) has a
    per-channel std below ``flat_std`` are flat; in each, the std of stored − clean grey
    (``cv2.COLOR_BGR2GRAY``) about the block's own mean (an exposure or colour shift is a
    constant there); the median (``how="mean"``: the mean) over flat blocks. The ``v1``
    world's JPEG-92 gives most flat blocks back exactly (median 0, mean ~0.1).
    """
    import cv2

    def grey(a):
        return cv2.cvtColor(np.asarray(a, np.uint8), cv2.COLOR_BGR2GRAY).astype(np.float64)

    g = grey(stored) - grey(clean)
    c = np.asarray(clean, np.float64)
    H, W = (g.shape[0] // patch) * patch, (g.shape[1] // patch) * patch

    def blocks(a):
        a = a[:H, :W].reshape(H // patch, patch, W // patch, patch, -1)
        return a.transpose(0, 2, 1, 3, 4).reshape(H // patch, W // patch, patch * patch, -1)

    flat = blocks(c).std(axis=2).max(axis=-1) < flat_std
    if not flat.any():
        return float("nan")
    per_block = blocks(g[..., None]).std(axis=2)[..., 0][flat]
    return float(np.mean(per_block) if how == "mean" else np.median(per_block))
