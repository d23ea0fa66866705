"""``gt``: the ground-truth detector (AVD's box annotations, score 1)."""
from __future__ import annotations

from avskit.interfaces import Detection, Detector


class GTDetector(Detector):
    """Every annotated box of the target in the frame, with score 1.

    The map point is the target's true position (the annotation is of that object), so
    ``gt`` runs without depth frames.
    """

    name = "gt"
    summary = "ground-truth boxes of the target, score 1 (no detector errors)"
    default_f1 = 1.0

    def default_calibration(self):
        """Shipped calibration (non-benchmark scenes): no false positives, recall < 1 only
        where the 2D visibility L and the image disagree."""
        from .sim import CALIBRATION_DIR

        return str(CALIBRATION_DIR / "gt.json")

    def detect(self, scene, pose, target):
        point = (float(target.position[0]), float(target.position[1]))
        return [Detection(box=tuple(float(v) for v in b[:4]), score=1.0, instance_id=target.instance_id,
                          point=point, location=target.location)
                for b in scene.boxes_of(pose, target.instance_id)]
