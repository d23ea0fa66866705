"""Write a Scene as an AVD-format scene folder (``docs/avd-format.md``), readable by the ``avd`` loader.

:func:`write_scene` stores what the AVD tools expect — ``annotations.json``,
``image_structs.mat``, ``present_instance_names.txt``, ``jpg_rgb/``, ``high_res_depth/``,
``AVDB/`` benchmark files, ``cameras.txt`` — plus ``target_views/<name>/*.jpg`` and
``avskit_scene.json`` (avskit's metadata: name, difficulty, camera height, generator;
AVD's tools ignore it). ``instance_id_map.txt`` lives at the dataset root (the folder's
parent) and is merged with what is there.

Conventions (the loader's, :mod:`avskit_scenes.avd.source`):

* AVD world frame: X = x, Y = −z (AVD's y points down, COLMAP-style), Z = y; the floor is
  at Y = 0, cameras at Y = −mount_height. ``world_pos × scale`` is millimetres;
  ``scale`` (an integer, :data:`DEFAULT_SCALE`) makes world units arbitrary, as COLMAP's are.
* ``R`` (world → camera, rows = camera right, down, forward in world coordinates), ``t`` =
  −R·world_pos and ``quat`` (w, x, y, z of R) are filled for every view.
* Folder and image names (:mod:`.names`; the official loader's convention: it finds a
  scene's folder from an image name, first digit 0/1 = Home/Office, digits 2–4 the house
  number, digit 5 the scan: ``090010000010101.jpg`` → ``Home_900_1``): a folder named
  ``Home_NNN_S`` gets image names ``0NNNS<index:06d>0101.jpg`` (the Scene's own names
  re-prefixed); other folder names keep the Scene's names (avskit reads them; the official
  loader does not find them). Synthetic scenes are ``Home`` scenes with house numbers in
  :data:`SYNTHETIC_HOUSES` (900–999), clear of the real AVD's (001–016 public, 101–109
  in TDID's extra scans).
* Boxes: in the pixels of the written image (AVD's rule: a box is in the pixels of the
  image it annotates), the covering box of the Scene's full-resolution box
  (:func:`avskit_scenes.synthetic.frames.full_to_image_boxes`: inside the image, exact when the
  sizes agree); the difficulty is the Scene's (AVD defines it at 1920×1080). Smaller
  images cannot hold 1920×1080 precision, so the Scene's boxes are also kept in
  ``avskit_full_boxes.json`` (:data:`FULL_BOXES_FILE`), which the loader uses only while
  it agrees with ``annotations.json``; ``avskit_scene.json`` records
  ``"box_pixels": "image"`` (the loader reads a folder without that entry as having its
  boxes at the camera's resolution).
* ``cameras.txt``: the camera at its calibration resolution (1920×1080, as the real AVD
  ships it, also when users halve the images); the loader scales it to the stored images.
* Movement pointers: ``next_pose`` → file names; −1 → ``""``; every pointer names a
  written image.
* ``AVDB/shortest_path_lengths.json``: ``[L0, L1]`` with L0 the BFS moves to the nearest
  destination and L1 = L0 (AVDB's second figure is undocumented).
* ``AVDB/object_locations.json`` and ``image_positions.json``: AVD world frame, mm.
* ``avskit_scene.json`` also records the generator's floor-map and visibility parameters
  (``scene.meta["floor_map"]`` / ``["visibility"]``), which the loader then uses.
* Frames (:mod:`.writer_frames`): rendered from ``scene.meta["layout"]``
  (:func:`avskit_scenes.synthetic.render.render`) at ``image_size``, else copied from ``scene.frames``
  (resized to ``image_size`` when it differs: RGB by area, depth by nearest neighbour).
* Target views: for every object instance of the layout, the synthetic frames' close-up
  crops (:func:`avskit_scenes.synthetic.frames.target_views`); without a layout, crops of the two
  largest GT boxes of each target from the frames.

The folder is written under a temporary name next to ``scene_dir`` and renamed at the
end, so a crash never leaves a half-written scene. A scene with a layout is written in a
resumable folder (:func:`~.writer_frames.partial_folder`): a write killed or interrupted
while storing frames leaves it, and the next write of the same scene and settings keeps its
complete frames and renders only the rest.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, is_dataclass
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from avskit.errors import DatasetError
from avskit.runtime.fileio import atomic_write
from avskit.scene import Scene

from avskit_scenes.avd.files import FULL_BOXES_FILE, MAT_FIELDS, META_FILE, read_instance_id_map
from avskit_scenes.avd.names import (AVD_FOLDER_RE, DEFAULT_PREFIX, SYNTHETIC_HOUSES, folder_of_image, folder_prefix,
                        image_names_for, synthetic_folder_name)
from avskit_scenes.avd.writer_frames import POOL_MIN_IMAGES, Progress, frame_function, partial_folder, write_frames
from avskit_scenes.synthetic.frames import full_to_image_boxes

#: integer scale of image_structs.mat: world units × 250 = mm
DEFAULT_SCALE = 250


def _quat(R: np.ndarray) -> np.ndarray:
    w = math.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = math.copysign(math.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1])
    return np.array([w, x, y, z])


def avd_world_mm(xyz: np.ndarray) -> np.ndarray:
    """avskit world (…, 3) metres → AVD world (…, 3) millimetres (X = x, Y = −z, Z = y)."""
    p = np.asarray(xyz, dtype=float)
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1) * 1000.0


def image_structs_array(scene: Scene, names: list[str], scale: int = DEFAULT_SCALE) -> np.ndarray:
    """The 1×N struct array of ``image_structs.mat`` (AVD field order, object fields)."""
    n = scene.n
    arr = np.empty((1, n), dtype=[(f, object) for f in MAT_FIELDS])
    h = scene.camera.mount_height
    _, cluster = np.unique(np.round(scene.poses[:, :2], 6), axis=0, return_inverse=True)
    cluster = cluster.reshape(-1)
    col = {a: i for i, a in enumerate(scene.actions)}

    def nb(i: int, action: str) -> np.ndarray:
        if action in col:
            j = int(scene.next_pose[i, col[action]])
        elif action in scene.extra_moves:
            j = int(scene.extra_moves[action][i])
        else:
            j = -1
        return np.array([[j + 1 if j >= 0 else -1]], dtype=np.float64)

    for i in range(n):
        x, y, th = (float(v) for v in scene.poses[i])
        c, s = math.cos(th), math.sin(th)
        C = avd_world_mm(np.array([x, y, h])) / scale
        f = np.array([c, 0.0, s])
        R = np.array([[s, 0.0, -c], [0.0, 1.0, 0.0], f])
        t = -R @ C
        rec = arr[0, i]
        rec["image_name"] = names[i]
        rec["t"] = t.reshape(3, 1)
        rec["R"] = R
        rec["world_pos"] = C.reshape(3, 1)
        rec["direction"] = f.reshape(3, 1)
        rec["quat"] = _quat(R).reshape(4, 1)
        rec["scaled_world_pos"] = (C * scale).reshape(3, 1)
        rec["image_id"] = np.array([[i + 1]], dtype=np.float64)
        rec["camera_id"] = np.array([[1]], dtype=np.float64)
        rec["cluster_id"] = np.array([[int(cluster[i]) + 1]], dtype=np.float64)
        rec["rotate_cw"] = nb(i, "rotate_cw")
        rec["rotate_ccw"] = nb(i, "rotate_ccw")
        rec["translate_forward"] = nb(i, "forward")
        rec["translate_backward"] = nb(i, "backward")
        rec["translate_right"] = nb(i, "right")
        rec["translate_left"] = nb(i, "left")
    return arr


def annotations_dict(scene: Scene, names: list[str], image_size: tuple[int, int] | None = None) -> dict:
    """``annotations.json``: every key of every image, integer boxes in the pixels of images of
    ``image_size`` (default: the Scene camera's), pointers by file name."""
    col = {a: i for i, a in enumerate(scene.actions)}
    full = (scene.camera.width, scene.camera.height)
    size = tuple(image_size) if image_size is not None else full
    out = {}
    for i, nm in enumerate(names):
        boxes = full_to_image_boxes(np.asarray(scene.gt_boxes[i]).reshape(-1, 6), full, size)
        rec = {"bounding_boxes": [[int(v) for v in b[:6]] for b in boxes]}
        for key in ("forward", "backward", "left", "right", "rotate_ccw", "rotate_cw"):
            if key in col:
                j = int(scene.next_pose[i, col[key]])
            elif key in scene.extra_moves:
                j = int(scene.extra_moves[key][i])
            else:
                j = -1
            rec[key] = names[j] if j >= 0 else ""
        out[nm] = rec
    return out


def full_boxes_dict(scene: Scene, names: list[str], image_size: tuple[int, int]) -> dict:
    """``avskit_full_boxes.json``: the Scene's boxes at its camera's resolution, per image that has any."""
    cam = scene.camera
    return {"camera_size": [cam.width, cam.height], "image_size": [int(v) for v in image_size],
            "boxes": {nm: [[int(v) for v in b[:6]] for b in np.asarray(scene.gt_boxes[i]).reshape(-1, 6)]
                      for i, nm in enumerate(names) if len(scene.gt_boxes[i])}}


def _instances(scene: Scene) -> dict[int, str]:
    layout = scene.meta.get("layout")
    inst: dict[int, str] = {}
    if layout is not None:
        for b in layout.objects():
            if b.instance_id > 0:
                inst[int(b.instance_id)] = b.name or f"instance_{b.instance_id}"
    for tid, t in scene.targets.items():
        inst.setdefault(int(tid), t.name)
    return dict(sorted(inst.items()))


def merge_instance_id_map(root: Path, instances: dict[int, str]) -> None:
    """Add ``instances`` to ``<root>/instance_id_map.txt`` (atomically); a clash is a DatasetError."""
    path = root / "instance_id_map.txt"
    have = read_instance_id_map(path) if path.exists() else {}
    have.setdefault("background", 0)
    by_id = {v: k for k, v in have.items()}
    for iid, name in instances.items():
        if name in have and have[name] != iid:
            raise DatasetError(f"{path}: {name} has id {have[name]}, the scene gives it {iid}")
        if iid in by_id and by_id[iid] != name:
            raise DatasetError(f"{path}: id {iid} is {by_id[iid]}, the scene gives it to {name}")
        have[name] = iid
        by_id[iid] = name
    text = "".join(f"{nm} {iid}\n" for nm, iid in sorted(have.items(), key=lambda kv: (kv[1], kv[0])))
    _atomic_text(path, text)


def _atomic_text(path: Path, text: str) -> None:
    with atomic_write(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _json(path: Path, obj) -> None:
    path.write_text(json.dumps(obj, indent=1) + "\n", encoding="utf-8")


def _frame_target_views(scene: Scene, iid: int, frame, image_size, n_views: int = 2):
    """Crops of the two largest GT boxes of instance ``iid`` (no layout)."""
    sx, sy = image_size[0] / scene.camera.width, image_size[1] / scene.camera.height
    boxes = [(int((b[2] - b[0] + 1) * (b[3] - b[1] + 1)), i, b) for i, bb in enumerate(scene.gt_boxes)
             for b in np.asarray(bb).reshape(-1, 6) if b[4] == iid]
    boxes.sort(key=lambda t: -t[0])
    out = []
    for _, i, b in boxes[:n_views]:
        bgr, _ = frame(i)
        x0, y0 = int(b[0] * sx), int(b[1] * sy)
        x1, y1 = int(math.ceil((b[2] + 1) * sx)), int(math.ceil((b[3] + 1) * sy))
        crop = bgr[max(y0, 0):y1, max(x0, 0):x1]
        if crop.size:
            out.append(crop.copy())
    return out


def write_scene(scene: Scene, scene_dir: Path | str, *, image_size: tuple[int, int] = (320, 180),
                progress: Progress | None = None, scale: int = DEFAULT_SCALE, prefix: str = DEFAULT_PREFIX,
                overwrite: bool = True, jpeg_quality: int = 92, workers: int = 1) -> Path:
    """Write ``scene`` as the AVD-format folder ``scene_dir`` (module docstring); returns it.

    ``progress(done, total)`` is called as images are written. An existing ``scene_dir`` is
    replaced when ``overwrite`` (only once the new one is complete), else a DatasetError.
    Rendering uses ``workers`` processes (one numba thread each) when the scene has a
    layout and at least :data:`POOL_MIN_IMAGES` poses; 1 (the default) renders in this
    process. A spawn pool re-imports the caller's ``__main__``, so only callers that know
    it is guarded (the ``avskit`` console script) should ask for more.
    """
    scene_dir = Path(scene_dir)
    root = scene_dir.parent
    root.mkdir(parents=True, exist_ok=True)
    if scene_dir.exists() and not overwrite:
        raise DatasetError(f"{scene_dir} exists (overwrite=False)")
    W, H = (int(v) for v in image_size)
    if W <= 0 or H <= 0:
        raise DatasetError(f"image size must be positive, got {W}x{H}")
    names = image_names_for(scene, prefix, scene_dir.name)
    instances = _instances(scene)
    _check_id_map(root / "instance_id_map.txt", instances, scene.name)  # before any work: nothing left behind
    frame = frame_function(scene, (W, H))
    part = partial_folder(scene, root, scene_dir.name, (W, H), jpeg_quality)
    tmp = part if part is not None else Path(tempfile.mkdtemp(prefix=f".{scene_dir.name}.tmp-", dir=str(root)))
    old = None
    framed = False  # frames all stored: a crash after this leaves nothing to resume
    try:
        write_frames(scene, names, tmp, frame, (W, H), jpeg_quality, workers, progress)
        framed = True
        _write_annotations(tmp, scene, names, (W, H), scale, instances)
        _write_avdb(tmp, scene, names)
        _write_target_views(tmp, scene, instances, frame, (W, H))
        _json(tmp / META_FILE, _metadata(scene, (W, H), scale))
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes it 0700: the mode a plain mkdir would give

        # publish: swap in the finished folder, then merge the root's id map
        if scene_dir.exists():
            old = root / f".{scene_dir.name}.old-{os.getpid()}"
            os.rename(scene_dir, old)
        os.rename(tmp, scene_dir)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        merge_instance_id_map(root, instances)
    except BaseException:
        if part is None or framed:
            shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists() and not scene_dir.exists():
            os.rename(old, scene_dir)  # crashed between the two renames: put the old scene back
        raise
    return scene_dir


def _check_id_map(idmap: Path, instances: dict[int, str], scene_name: str) -> None:
    """DatasetError if the dataset root's id map gives an instance another id, or an id another name."""
    if not idmap.exists():
        return
    have = read_instance_id_map(idmap)
    for iid, nm in instances.items():
        if nm in have and have[nm] != iid:
            raise DatasetError(f"{idmap}: {nm} has id {have[nm]}, scene {scene_name!r} gives it {iid}")
    by_id = {v: k for k, v in have.items()}
    for iid, nm in instances.items():
        if iid in by_id and by_id[iid] != nm:
            raise DatasetError(f"{idmap}: id {iid} is {by_id[iid]}, scene {scene_name!r} gives it to {nm}")


def _write_annotations(folder: Path, scene: Scene, names: list[str], size: tuple[int, int], scale: int,
                       instances: dict[int, str]) -> None:
    """annotations.json (+ avskit_full_boxes.json when the images are smaller than the camera),
    image_structs.mat, present_instance_names.txt and cameras.txt."""
    import scipy.io

    _json(folder / "annotations.json", annotations_dict(scene, names, size))
    if tuple(size) != (scene.camera.width, scene.camera.height):  # the boxes at the Scene's precision
        _json(folder / FULL_BOXES_FILE, full_boxes_dict(scene, names, size))
    scipy.io.savemat(str(folder / "image_structs.mat"),
                     {"image_structs": image_structs_array(scene, names, scale),
                      "scale": np.array([[int(scale)]], dtype=np.int32)})
    (folder / "present_instance_names.txt").write_text("".join(f"{nm}\n" for nm in instances.values()))
    cam = scene.camera
    (folder / "cameras.txt").write_text(
        "# Camera list with one line of data per camera:\n"
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n# Number of cameras: 1\n"
        f"1 PINHOLE {cam.width} {cam.height} {cam.fx!r} {cam.fy!r} {cam.cx!r} {cam.cy!r}\n")


def _write_avdb(folder: Path, scene: Scene, names: list[str]) -> None:
    """The AVDB benchmark files: instances, starts, destinations, shortest paths, object and camera positions."""
    from avskit.scene.pose_graph import distances_to

    avdb = folder / "AVDB"
    avdb.mkdir()
    tids = sorted(scene.targets)
    (avdb / "instances_for_AOS.txt").write_text("".join(f"{tid} {scene.targets[tid].name}\n" for tid in tids))
    _json(avdb / "AOS_initial_positions.json",
          {str(t): [names[int(s)] for s in scene.targets[t].starts] for t in tids})
    _json(avdb / "destination_images.json",
          {str(t): [names[int(d)] for d in scene.targets[t].destinations] for t in tids})
    spl = {}
    for t in tids:
        d = distances_to(scene.next_pose, scene.targets[t].destinations)
        spl[str(t)] = {names[int(s)]: [int(d[s]), int(d[s])] for s in scene.targets[t].starts}
    _json(avdb / "shortest_path_lengths.json", spl)
    _json(avdb / "object_locations.json",
          {str(t): [float(v) for v in avd_world_mm(scene.targets[t].position)] for t in tids})
    cams = np.column_stack([scene.poses[:, :2], np.full(scene.n, scene.camera.mount_height)])
    pos_mm = avd_world_mm(cams)
    _json(avdb / "image_positions.json", {nm: [float(v) for v in pos_mm[i]] for i, nm in enumerate(names)})


def _write_target_views(folder: Path, scene: Scene, instances: dict[int, str], frame, size: tuple[int, int]) -> None:
    """``target_views/<name>/<name>_<j>.jpg`` for every object instance (module docstring)."""
    import cv2

    for iid, nm in instances.items():
        if scene.meta.get("layout") is not None:
            from avskit_scenes.synthetic.frames import target_views

            views = target_views(scene.meta["layout"], scene.camera, iid)
        else:
            views = _frame_target_views(scene, iid, frame, size)
        if views:
            vd = folder / "target_views" / nm
            vd.mkdir(parents=True, exist_ok=True)
            for j, v in enumerate(views):
                cv2.imwrite(str(vd / f"{nm}_{j + 1}.jpg"), v, [cv2.IMWRITE_JPEG_QUALITY, 95])


def _metadata(scene: Scene, size: tuple[int, int], scale: int) -> dict:
    """``avskit_scene.json``: name, difficulty, camera height, image size, generator and the map rule's parameters."""
    W, H = size
    layout = scene.meta.get("layout")
    meta = {"name": scene.name, "difficulty": scene.difficulty, "mount_height": float(scene.camera.mount_height),
            "source": scene.source, "image_size": [W, H], "scale": int(scale), "avd_frame": "y_down",
            "box_pixels": "image"}
    if scene.meta.get("world", "v1") != "v1" and layout is not None:  # (v1 folders stay as they were)
        meta["world"] = scene.meta["world"]
    if layout is not None:
        meta["generator"] = {"difficulty": getattr(layout, "difficulty", None), "seed": getattr(layout, "seed", None)}
    for key in ("floor_map", "visibility"):  # the map rule's parameters, so the loader rebuilds the same map
        val = scene.meta.get(key)
        if is_dataclass(val):
            meta[key] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(val).items()}
    return meta


__all__ = ["write_scene", "image_names_for", "folder_prefix", "folder_of_image", "synthetic_folder_name",
           "full_boxes_dict", "SYNTHETIC_HOUSES", "AVD_FOLDER_RE", "image_structs_array", "annotations_dict", "merge_instance_id_map",
           "avd_world_mm", "DEFAULT_SCALE", "DEFAULT_PREFIX", "POOL_MIN_IMAGES"]
