"""The ``.npz`` cache format of generated scenes: every array of a Scene plus its layout.

:func:`save_npz` writes a generated scene's arrays (poses, pose graph, map, L, GT boxes,
destinations and starts as flat arrays with offsets) and, as JSON, its layout, targets and
metadata, atomically; :func:`load_npz` rebuilds the Scene, its frames rendered lazily from
the stored layout. The ``synthetic`` source keeps quick scenes (and benchmark scenes with
``benchmark_format=npz``) in this format (:mod:`avskit_scenes.synthetic.source`).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from avskit.runtime.fileio import atomic_write


def save_npz(scene, path: Path) -> None:
    """Write a generated scene's arrays (+ layout, targets as JSON) to ``path`` atomically."""
    from avskit_scenes.synthetic.layout import layout_to_dict

    n = scene.n
    gt = [np.asarray(b, dtype=np.int64).reshape(-1, 6) for b in scene.gt_boxes]
    off = np.zeros(n + 1, dtype=np.int64)
    off[1:] = np.cumsum([len(b) for b in gt])
    tids = sorted(scene.targets)
    dest = [scene.targets[t].destinations for t in tids]
    sts = [scene.targets[t].starts for t in tids]
    meta = {
        "name": scene.name, "difficulty": scene.difficulty, "image_names": scene.image_names,
        "layout": layout_to_dict(scene.meta["layout"]), "frame_size": list(scene.meta["frame_size"]),
        "seed": scene.meta.get("seed"), "dest_difficulty": {str(k): v for k, v in scene.meta["dest_difficulty"].items()},
        "targets": [{"id": int(t), "name": scene.targets[t].name, "location": int(scene.targets[t].location),
                     "position": scene.targets[t].position.tolist(), "extent": scene.targets[t].extent.tolist()}
                    for t in tids],
    }
    if scene.meta.get("world", "v1") != "v1":  # (v1 files stay as they were)
        meta["world"] = scene.meta["world"]
    arrays = dict(
        poses=scene.poses, next_pose=scene.next_pose, cells=scene.grid.cells, origin=np.array(scene.grid.origin),
        resolution=np.array(scene.grid.resolution), locations=scene.locations,
        L=np.packbits(scene.L, axis=1), k=np.array(scene.k),
        gt=np.concatenate(gt) if gt else np.zeros((0, 6), np.int64), gt_off=off,
        dest=np.concatenate(dest) if dest else np.zeros(0, np.int64),
        dest_off=np.concatenate([[0], np.cumsum([len(x) for x in dest])]).astype(np.int64),
        starts=np.concatenate(sts) if sts else np.zeros(0, np.int64),
        starts_off=np.concatenate([[0], np.cumsum([len(x) for x in sts])]).astype(np.int64),
        meta=np.array(json.dumps(meta)),
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, suffix=".npz") as tmp:
        np.savez(tmp, **arrays)


def load_npz(path: Path):
    """The Scene saved by :func:`save_npz` (frames rendered lazily from the stored layout)."""
    from avskit.scene import AVD_CAMERA, GridMap, Scene, Target

    from avskit_scenes.synthetic.camera_world import frames_for
    from avskit_scenes.synthetic.layout import layout_from_dict

    z = np.load(path, allow_pickle=False)
    meta = json.loads(str(z["meta"]))
    n = z["poses"].shape[0]
    gt, off = z["gt"], z["gt_off"]
    boxes = [gt[off[i]:off[i + 1]] for i in range(n)]
    k = int(z["k"])
    L = np.unpackbits(z["L"], axis=1, count=k).astype(bool)
    dest, doff, sts, soff = z["dest"], z["dest_off"], z["starts"], z["starts_off"]
    targets = {}
    for j, t in enumerate(meta["targets"]):
        targets[t["id"]] = Target(t["id"], t["name"], t["location"], np.array(t["position"]), np.array(t["extent"]),
                                  dest[doff[j]:doff[j + 1]].copy(), sts[soff[j]:soff[j + 1]].copy())
    layout = layout_from_dict(meta["layout"])
    grid = GridMap(z["cells"].astype(np.uint8), tuple(float(v) for v in z["origin"]), float(z["resolution"]))
    poses = z["poses"]
    fs = tuple(meta["frame_size"])
    return Scene(name=meta["name"], poses=poses, next_pose=z["next_pose"], grid=grid, locations=z["locations"], L=L,
                 camera=AVD_CAMERA, targets=targets, gt_boxes=boxes, image_names=meta["image_names"],
                 frames=frames_for(meta.get("world", "v1"), layout, AVD_CAMERA, poses, fs),
                 difficulty=meta["difficulty"], source="synthetic",
                 meta={"layout": layout, "seed": meta["seed"], "frame_size": fs, "world": meta.get("world", "v1"),
                       "dest_difficulty": {int(a): b for a, b in meta["dest_difficulty"].items()}})
