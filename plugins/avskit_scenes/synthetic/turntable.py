"""Target views as BigBIRD gives them: each catalogue product alone on a turntable.

``turntable_views(instance_id)`` renders the ``camera`` world's product (:mod:`.catalogue`)
by itself: neutral grey background (:data:`~.lights.STUDIO_BACKGROUND`), no floor, its own
point light (:func:`~.lights.studio_light`, which turns with the camera, as a turntable turns
the object under fixed cameras and lights), the camera level with the product's middle at
:data:`DISTANCE`, on :data:`N_VIEWS` azimuths from the front; each view is cropped to the
product's pixels + ``pad``. A function of the instance id alone: the same images for every
scene (memoised; copies are returned).
"""
from __future__ import annotations

import math
from dataclasses import replace
from functools import lru_cache

import numpy as np

from avskit.scene import AVD_CAMERA

from avskit_scenes.synthetic.layout import OBJECT, Box3D, Layout

#: camera-to-product distance (m), the same for every product (so a larger product fills more
#: of the image, as on a turntable)
DISTANCE = 0.7
#: views per product, evenly spaced azimuths from the front
N_VIEWS = 8
#: the turntable camera: AVD's camera at 640×360
IMAGE_SIZE = (640, 360)


def studio_layout(instance_id: int) -> Layout:
    """The product alone at the origin, standing on z = 0, front towards +x."""
    from avskit_scenes.synthetic.catalogue import placed_size, product

    s = placed_size(instance_id, 0)
    prod = product(instance_id)
    box = Box3D(OBJECT, np.array([0.0, 0.0, s[2] / 2]), s, prod.color, 0, int(instance_id), prod.name, 0)
    return Layout("turntable", 0, (-1.5, -1.5, 1.5, 1.5), 3.0, [box], [], 0, "camera")


@lru_cache(maxsize=64)
def _views(instance_id: int, n_views: int, pad: int) -> tuple[np.ndarray, ...]:
    from avskit_scenes.synthetic.lights import STUDIO_BACKGROUND, studio_light
    from avskit_scenes.synthetic.render import CameraPack, render

    lay = studio_layout(instance_id)
    box = lay.boxes[0]
    cam = replace(AVD_CAMERA, mount_height=float(box.center[2]))
    out = []
    for k in range(n_views):
        a = k * 2 * math.pi / n_views  # azimuth of the camera around the product, 0 = in front
        xy = np.array([DISTANCE * math.cos(a), DISTANCE * math.sin(a)])
        pack = CameraPack(lay, lights=studio_light(box.center, xy), planes=False, background=STUDIO_BACKGROUND)
        lay.__dict__["_packed"] = (len(lay.boxes), pack)
        bgr, _, ids = render(lay, cam, (xy[0], xy[1], a + math.pi), IMAGE_SIZE)
        rr, cc = np.nonzero(ids == instance_id)
        if not rr.size:
            continue
        r0, r1 = max(rr.min() - pad, 0), min(rr.max() + pad + 1, bgr.shape[0])
        c0, c1 = max(cc.min() - pad, 0), min(cc.max() + pad + 1, bgr.shape[1])
        v = np.ascontiguousarray(bgr[r0:r1, c0:c1])
        v.setflags(write=False)
        out.append(v)
    return tuple(out)


def turntable_views(instance_id: int, n_views: int = N_VIEWS, pad: int = 4) -> list[np.ndarray]:
    """BGR crops of the product on :data:`N_VIEWS` azimuths (module docstring); [] for an unknown id."""
    from avskit_scenes.synthetic.catalogue import CATALOGUE

    if int(instance_id) not in CATALOGUE:
        return []
    return [v.copy() for v in _views(int(instance_id), int(n_views), int(pad))]
