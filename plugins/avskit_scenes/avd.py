"""The ``avd`` scene source: reads Active Vision Dataset scene folders (AVD-FORMAT.md).

One loader serves the real dataset and the synthetic scenes the generator writes in the
same format (:mod:`avskit_scenes.avd_writer`). :func:`load_scene_folder` turns one scene
folder into an :class:`avskit.scene.Scene`; :class:`AVDSource` lists and loads the scene
folders under a dataset root.

Rules (each parameter is a field of :class:`AVDLoadParams`, also an ``-o`` option of the
``avd`` source):

* **Frames and handedness.** AVD's world has y vertical and the floor in x–z; the camera
  frame is x right, y down, z forward and ``R`` maps world → camera, so the camera's right
  axis in world coordinates is ``R[0]``. avskit's floor is x–y with z up and a camera
  whose right axis is (sin θ, −cos θ) (:func:`avskit.scene.localisation.camera_to_world`). The
  map (X, Z) → (x, y) is a proper rotation iff AVD's y points *down*; then θ =
  atan2(dir_z, dir_x). If AVD's y points up, (X, Z) → (x, y) would mirror the scene (depth
  back-projected to the left of where the camera looks), so y is negated: (X, Z) →
  (x, −z) and θ = atan2(−dir_z, dir_x). ``handedness="auto"`` decides from the sign of
  heading × right over the records that have ``R`` (majority vote); records without
  ``R``/``t`` (interpolated views) follow the same decision; with no ``R`` at all the
  default is ``"y_down"`` (COLMAP's convention, which the writer follows).
* **Units.** ``world_pos × scale`` is millimetres; poses are metres.
* **Camera height** (``mount_height``): given, else read from ``avskit_scene.json`` (the
  writer's metadata), else estimated from depth (:func:`estimate_mount_height`: the
  lowest dense 1 cm height level of the back-projected points).
* **Intrinsics**: ``cameras.txt`` (COLMAP tokens 4–7 of the first camera line, at that
  line's width × height) when present, else AVD's factory values at 1920×1080. The
  Scene's ``camera`` and ``gt_boxes`` are at that full resolution; the frames are
  returned as stored (e.g. 960×540 or 320×180): ``scene.frames.camera`` is the camera of
  the stored RGB images and ``scene.frames.box_scale`` = (sx, sy) maps a full-resolution
  box to them (``frames.to_image_boxes`` / ``frames.to_full_boxes``).
* **Boxes** in ``annotations.json`` are in the pixels of the stored images (AVD's rule; the
  official loader crops them from the image directly), so the Scene's ``gt_boxes`` are
  those scaled to the full-resolution camera (:func:`avskit_scenes.frames.image_to_full_boxes`;
  the identity for 1920×1080 images). Folders written by avskit keep the exact
  full-resolution boxes in ``avskit_full_boxes.json``, used instead while they agree with
  ``annotations.json`` (each one's covering image box is the annotated box), else ignored.
  A folder whose ``avskit_scene.json`` has no ``box_pixels`` entry was written by an older
  avskit with boxes at the camera's resolution, and is read so.
* **Floor map**: :func:`avskit.scene.floor_map.floor_map_from_depth` over every pose's depth
  image (the generator calls the same function on the same depth, so a written synthetic
  scene gets its own map back), with the :class:`~avskit.scene.floor_map.FloorMapParams` the
  writer recorded in ``avskit_scene.json`` (else the defaults), overridden by
  ``map_resolution``, ``max_depth_m`` and ``depth_stride`` (0 = the recorded/default stride
  × max(1, depth width // 320), so full-resolution AVD depth is sampled about as densely
  as 320-pixel synthetic depth). Candidate locations:
  :func:`avskit.scene.floor_map.candidate_locations`.
* **Visibility** ``L``: :func:`avskit.scene.visibility.compute_visibility` with the recorded
  visibility parameters (else the camera's horizontal FOV and VisibilityParams' ranges),
  ``max_range`` / ``min_range`` overriding.
* **Cache**: grid, locations, L and fused target positions are kept in
  ``<scene>/avskit_cache.npz`` under a hash of the inputs (image_structs.mat,
  annotations.json, AVDB/object_locations.json, the depth folder's listing, avskit_scene.json,
  cameras.txt, the loader parameters and the source of the floor-map and visibility
  modules); a stale or unreadable cache is recomputed and rewritten (atomically; a
  read-only folder is simply not cached).
* **Target location**: ``AVDB/object_locations.json`` when present (AVD world frame, in
  the units of ``AVDB/image_positions.json``: ``avdb_units="auto"`` compares
  image_positions with the poses to tell mm / m / raw world units; without it mm); else
  fused from the GT boxes: each box of the instance with difficulty ≤
  ``fuse_max_difficulty`` (all boxes if there is none) is localised with the depth under
  its central part (:func:`avskit.scene.localisation.localise_in_frame`) and the component-wise
  median over views is the position. The location is the nearest candidate location.
* **Destinations**: ``AVDB/destination_images.json`` when present; else the poses whose
  frame shows the target with difficulty ≤ ``dest_max_difficulty`` and the box centre in
  the middle ``dest_center_fraction`` of the image width; if none, the poses with the
  target's best difficulty; if the target has no box, the ``3`` nearest poses that see
  its location.
* **Starts**: ``AVDB/AOS_initial_positions.json`` when present; else, for each path
  length ℓ in ``start_lengths``, one pose (seeded by ``start_seed`` + instance id) among
  those ℓ moves from the nearest destination (BFS on G) whose frame has no box of the
  target — or at the nearest length available.
* **Targets**: the ids of ``AVDB/instances_for_AOS.txt`` when present, else every
  instance of ``present_instance_names.txt`` (all annotated ids if that file is missing)
  that has at least one box. Names come from ``instance_id_map.txt`` at the dataset root.
* **Target views** (for target-driven detectors): ``<scene>/target_views/<name>/*.jpg``
  (the writer's layout), or ``target_views_dir`` (``<dir>/<name>/*.jpg`` or
  ``<dir>/<name>*.jpg``, e.g. a copy of the dataset's own instance pictures).
"""
from __future__ import annotations

import hashlib
import inspect
import json
import os
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from avskit.errors import DatasetError, OptionError
from avskit.interfaces import SceneSource
from avskit.scene import ACTIONS, AVD_CAMERA, EXTRA_ACTIONS, Camera, GridMap, Scene, Target

from .frames import BoxScaling, full_to_image_boxes, image_to_full_boxes

#: bump to invalidate every avskit_cache.npz
CACHE_VERSION = 1
CACHE_FILE = "avskit_cache.npz"
META_FILE = "avskit_scene.json"
#: the writer's full-resolution copy of the boxes (module docstring, "Boxes")
FULL_BOXES_FILE = "avskit_full_boxes.json"
#: the paper's (and EAT's) difficulty classes of AVD scenes
AVD_DIFFICULTY = {"Home_005_2": "easy", "Home_015_1": "easy", "Home_001_2": "medium",
                  "Home_016_1": "medium", "Home_014_2": "medium", "Home_003_2": "hard",
                  "Home_004_2": "hard", "Home_013_1": "hard"}
ANNOTATION_KEYS = ("bounding_boxes", "forward", "backward", "left", "right", "rotate_ccw", "rotate_cw")
MAT_FIELDS = ("image_name", "t", "R", "world_pos", "direction", "quat", "scaled_world_pos", "image_id",
              "camera_id", "cluster_id", "rotate_cw", "rotate_ccw", "translate_forward",
              "translate_backward", "translate_right", "translate_left")


@dataclass(frozen=True)
class AVDLoadParams:
    """Parameters of the AVD loader (see the module docstring for the rules they tune)."""

    handedness: str = "auto"  #: auto | y_down | y_up (AVD's vertical axis direction)
    mount_height: float | None = None  #: camera height above the floor (m); None: metadata or depth
    depth_stride: int = 0  #: depth pixels sampled every N; 0 = FloorMapParams.stride × max(1, width // 320)
    max_depth_m: float = 0.0  #: depth beyond this is dropped (m); 0 = FloorMapParams.max_depth
    map_resolution: float = 0.0  #: grid cell size (m); 0 = FloorMapParams.resolution
    max_range: float = 0.0  #: visibility range (m); 0 = VisibilityParams.max_range
    min_range: float = -1.0  #: visibility minimum range (m); < 0 = VisibilityParams.min_range
    avdb_units: str = "auto"  #: auto | mm | m | raw: units of AVDB image_positions/object_locations
    fuse_max_difficulty: int = 4  #: boxes used to fuse a target's position
    dest_max_difficulty: int = 2  #: destination rule: box difficulty at most this
    dest_center_fraction: float = 0.5  #: destination rule: box centre in this middle part of the width
    start_lengths: tuple[int, ...] = (5, 10, 15, 20, 25)  #: start rule: path lengths
    start_seed: int = 0  #: start rule: seed (plus the instance id)
    target_views_dir: str = ""  #: folder of target views; "" = <scene>/target_views
    cache: bool = True  #: read/write <scene>/avskit_cache.npz

    def __post_init__(self) -> None:
        if self.handedness not in ("auto", "y_down", "y_up"):
            raise DatasetError(f"avd: handedness must be auto, y_down or y_up, got {self.handedness!r}")
        if self.avdb_units not in ("auto", "mm", "m", "raw"):
            raise DatasetError(f"avd: avdb_units must be auto, mm, m or raw, got {self.avdb_units!r}")


# --------------------------------------------------------------------------- file readers
def _need(path: Path, scene_dir: Path) -> Path:
    if not path.exists():
        raise DatasetError(f"scene {scene_dir.name!r}: missing {path.relative_to(scene_dir.parent)} ({path})")
    return path


def read_json(path: Path):
    """JSON from ``path``; :class:`DatasetError` naming the file and line/column when malformed."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DatasetError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise DatasetError(f"{path}: malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None


def read_instance_id_map(path: Path) -> dict[str, int]:
    """``name id`` per line → {name: id}."""
    out: dict[str, int] = {}
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise DatasetError(f"cannot read {path}: {exc.strerror or exc}") from None
    for no, line in enumerate(lines, 1):
        tok = line.split()
        if not tok:
            continue
        if len(tok) != 2 or not tok[1].lstrip("-").isdigit():
            raise DatasetError(f"{path}: line {no} must be 'name id', got {line!r}")
        out[tok[0]] = int(tok[1])
    return out


def read_cameras_txt(path: Path) -> Camera:
    """The first camera line of a COLMAP ``cameras.txt``: width, height, fx, fy, cx, cy.

    Tokens 4–7 are fx, fy, cx, cy (PINHOLE, OPENCV); the SIMPLE_* / RADIAL models have a
    single focal length (tokens 4–6: f, cx, cy). Distortion is ignored.
    """
    for no, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        try:
            w, h = int(tok[2]), int(tok[3])
            if tok[1].upper() in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "SIMPLE_RADIAL_FISHEYE",
                                  "RADIAL_FISHEYE"):  # one focal length: f cx cy ...
                fx = fy = float(tok[4])
                cx, cy = float(tok[5]), float(tok[6])
            else:  # PINHOLE, OPENCV, FULL_OPENCV, ...: fx fy cx cy ... (tokens 4–7)
                fx, fy, cx, cy = (float(v) for v in tok[4:8])
        except (IndexError, ValueError):
            raise DatasetError(f"{path}: line {no} is not 'ID MODEL WIDTH HEIGHT fx fy cx cy ...'") from None
        return Camera(w, h, fx, fy, cx, cy)
    raise DatasetError(f"{path}: no camera line")


def read_annotations(path: Path) -> dict[str, dict]:
    """``annotations.json`` checked: every image has every key, boxes are 6 integers."""
    data = read_json(path)
    if not isinstance(data, dict) or not data:
        raise DatasetError(f"{path}: expected a non-empty object keyed by image name")
    for img, rec in data.items():
        if not isinstance(rec, dict):
            raise DatasetError(f"{path}: image {img}: expected an object")
        for key in ANNOTATION_KEYS:
            if key not in rec:
                raise DatasetError(f"{path}: image {img} has no key {key!r}")
        boxes = rec["bounding_boxes"]
        if not isinstance(boxes, list) or any(not isinstance(b, list) or len(b) != 6 for b in boxes):
            raise DatasetError(f"{path}: image {img}: bounding_boxes must be a list of "
                               "[xmin, ymin, xmax, ymax, instance_id, difficulty]")
    return data


@dataclass
class _Structs:
    names: list[str]
    world_pos: np.ndarray  # (N, 3) AVD units (× scale = mm)
    direction: np.ndarray  # (N, 3)
    right: np.ndarray  # (N, 3), NaN where R is empty
    scale: float


def read_image_structs(path: Path) -> _Structs:
    """``image_structs.mat``: names, positions, directions and (where present) right axes."""
    import scipy.io

    try:
        m = scipy.io.loadmat(str(path))
    except Exception as exc:  # scipy raises ValueError/TypeError/... on a bad file
        raise DatasetError(f"{path}: not a readable MAT file ({type(exc).__name__}: {exc})") from None
    for var in ("image_structs", "scale"):
        if var not in m:
            raise DatasetError(f"{path}: no variable {var!r} (has: {', '.join(k for k in m if not k.startswith('__'))})")
    S = np.asarray(m["image_structs"]).reshape(-1)
    names_ = S.dtype.names or ()
    missing = [f for f in ("image_name", "world_pos", "direction") if f not in names_]
    if missing:
        raise DatasetError(f"{path}: image_structs has no field {missing[0]!r} (fields: {', '.join(names_) or 'none'})")
    try:
        scale = float(np.asarray(m["scale"]).reshape(-1)[0])
    except (IndexError, ValueError, TypeError):
        raise DatasetError(f"{path}: scale must be a number") from None
    n = S.shape[0]
    names: list[str] = []
    wp = np.empty((n, 3))
    dr = np.empty((n, 3))
    right = np.full((n, 3), np.nan)
    has_r = "R" in names_
    for i in range(n):
        c = S[i]
        try:
            names.append(str(np.asarray(c["image_name"]).reshape(-1)[0]))
            wp[i] = np.asarray(c["world_pos"], dtype=float).reshape(-1)[:3].copy()
            dr[i] = np.asarray(c["direction"], dtype=float).reshape(-1)[:3].copy()
        except (IndexError, ValueError):
            who = names[-1] if len(names) > i else f"record {i + 1}"
            raise DatasetError(f"{path}: {who}: image_name, world_pos (3×1) and direction (3×1) are required") from None
        if has_r:
            R = np.asarray(c["R"], dtype=float)
            if R.size == 9:
                right[i] = R.reshape(3, 3)[0]
    return _Structs(names, wp, dr, right, scale)


def _floor_mirrored(st: _Structs, handedness: str) -> bool:
    """True if AVD's y points up, so that the floor's second axis must be −z (module docstring)."""
    if handedness == "y_down":
        return False
    if handedness == "y_up":
        return True
    ok = np.isfinite(st.right[:, 0])
    if not ok.any():
        return False
    d, r = st.direction[ok], st.right[ok]
    cross = d[:, 0] * r[:, 2] - d[:, 2] * r[:, 0]  # heading × right on (X, Z): −1 when proper
    return bool(np.sum(np.sign(cross)) > 0)


# --------------------------------------------------------------------------- frames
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


def depth_name(rgb_name: str) -> str:
    """``000110000010101.jpg`` → ``000110000010103.png`` (AVD-FORMAT.md)."""
    stem = rgb_name.rsplit(".", 1)[0]
    return stem[:-2] + "03.png"


def _image_size(path: Path) -> tuple[int, int]:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise DatasetError(f"cannot read image {path}")
    return int(img.shape[1]), int(img.shape[0])


# --------------------------------------------------------------------------- helpers
def _file_sig(path: Path) -> str:
    if not path.exists():
        return "-"
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _dir_sig(path: Path) -> str:
    if not path.is_dir():
        return "-"
    h = hashlib.sha256()
    for e in sorted(os.scandir(path), key=lambda e: e.name):
        st = e.stat()
        h.update(f"{e.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()


def _module_sig(*mods) -> str:
    h = hashlib.sha256()
    for m in mods:
        try:
            h.update(inspect.getsource(m).encode())
        except (OSError, TypeError):
            h.update(getattr(m, "__name__", "?").encode())
    return h.hexdigest()


def _floor_map_params(params: AVDLoadParams, depth_width: int, written: dict | None = None):
    """The :class:`avskit.scene.floor_map.FloorMapParams` used: the writer's (``avskit_scene.json``) or the
    defaults, then this loader's ``map_*`` overrides."""
    from avskit.scene.floor_map import FloorMapParams

    names = {f.name for f in fields(FloorMapParams)}
    base = FloorMapParams(**{k: (tuple(v) if isinstance(v, list) else v)
                             for k, v in (written or {}).items() if k in names})
    kw = {}
    if params.map_resolution > 0:
        kw["resolution"] = params.map_resolution
    kw["stride"] = params.depth_stride if params.depth_stride > 0 else base.stride * max(1, depth_width // 320)
    if params.max_depth_m > 0:
        kw["max_depth"] = params.max_depth_m
    return replace(base, **kw)


def _visibility_kwargs(params: AVDLoadParams, camera: Camera, written: dict | None = None) -> dict:
    """hfov (the writer's, else the camera's), max_range and min_range for compute_visibility."""
    from avskit.scene.visibility import VisibilityParams

    vp = VisibilityParams()
    w = written or {}
    return {"hfov": float(w.get("hfov", camera.hfov)),
            "max_range": params.max_range if params.max_range > 0 else float(w.get("max_range", vp.max_range)),
            "min_range": params.min_range if params.min_range >= 0 else float(w.get("min_range", vp.min_range))}


def estimate_mount_height(frames: "AVDFrames", poses: np.ndarray, fmp, sample: int = 80) -> float:
    """Camera height above the floor, from depth (when neither a parameter nor metadata gives it).

    Points are back-projected relative to the camera (height 0) from up to ``sample``
    frames; the floor is the lowest horizontal level: starting from the 0.5th percentile of
    the heights (robust to a few points below the floor), the densest 1 cm bin within
    [−5 cm, +15 cm] of it.
    """
    from avskit.scene.floor_map import points_from_depth

    idx = np.unique(np.linspace(0, len(poses) - 1, min(sample, len(poses))).astype(int))
    cam = replace(frames.full_camera, mount_height=0.0)
    zs = [points_from_depth(frames.depth(int(i)), cam, poses[i], fmp.stride, fmp.max_depth)[:, 2] for i in idx]
    z = np.concatenate(zs) if zs else np.zeros(0)
    z = z[z < -0.2]
    if z.size < 50:
        raise DatasetError(f"scene {frames.scene_dir.name!r}: cannot estimate the camera height from depth "
                           "(too few points below the camera); pass mount_height")
    low = float(np.percentile(z, 0.5))
    near = z[(z >= low - 0.05) & (z <= low + 0.15)]
    hist, edges = np.histogram(near, bins=np.arange(low - 0.05, low + 0.15 + 1e-9, 0.01))
    j = int(np.argmax(hist))
    return float(-(edges[j] + edges[j + 1]) / 2)


def _nearest(locations: np.ndarray, p: np.ndarray) -> int:
    d = locations - np.asarray(p, dtype=float)[None, :2]
    return int(np.argmin(np.einsum("ij,ij->i", d, d)))


def _write_cache(path: Path, arrays: dict) -> None:
    from avskit.runtime.fileio import atomic_write

    try:
        with atomic_write(path, suffix=".npz") as tmp:
            np.savez(tmp, **arrays)
    except OSError:
        pass  # read-only dataset: no cache


def _read_cache(path: Path, key: str) -> dict | None:
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key:
                return None
            return {k: z[k] for k in z.files}
    except Exception:  # corrupt / truncated cache: recompute
        return None


# --------------------------------------------------------------------------- the loader
def load_scene_folder(scene_dir: Path | str, **params) -> Scene:
    """Load one AVD-format scene folder into a :class:`Scene` (rules: module docstring).

    ``params`` are the fields of :class:`AVDLoadParams` (or ``params=AVDLoadParams(...)``);
    :class:`DatasetError` on a missing or malformed file (naming it and the scene).
    """
    p = params.pop("params", None)
    if p is None:
        try:
            p = AVDLoadParams(**params)
        except TypeError:
            known = ", ".join(f.name for f in fields(AVDLoadParams))
            raise OptionError(f"avd: unknown loader parameter in {', '.join(params)}; known: {known}") from None
    scene_dir = Path(scene_dir)
    sname = scene_dir.name
    if not scene_dir.is_dir():
        raise DatasetError(f"scene folder {scene_dir} does not exist")
    ann_path = _need(scene_dir / "annotations.json", scene_dir)
    mat_path = _need(scene_dir / "image_structs.mat", scene_dir)
    _need(scene_dir / "jpg_rgb", scene_dir)
    idmap_path = _need(scene_dir.parent / "instance_id_map.txt", scene_dir)

    ann = read_annotations(ann_path)
    st = read_image_structs(mat_path)
    names = sorted(ann)
    index = {nm: i for i, nm in enumerate(names)}
    n = len(names)

    # -- poses (metres, radians, avskit frame) ---------------------------------------------
    rec_of = {nm: i for i, nm in enumerate(st.names)}
    missing = [nm for nm in names if nm not in rec_of]
    if missing:
        raise DatasetError(f"{mat_path}: no record for image {missing[0]} of annotations.json "
                           f"({len(missing)} images missing)")
    order = np.array([rec_of[nm] for nm in names])
    pos_mm = st.world_pos[order] * st.scale
    dirs = st.direction[order]
    mirrored = _floor_mirrored(st, p.handedness)
    fsign = -1.0 if mirrored else 1.0
    poses = np.empty((n, 3))
    poses[:, 0] = pos_mm[:, 0] / 1000.0
    poses[:, 1] = fsign * pos_mm[:, 2] / 1000.0
    poses[:, 2] = np.arctan2(fsign * dirs[:, 2], dirs[:, 0])

    # -- pose graph ------------------------------------------------------------------------
    def pointer(img: str, key: str) -> int:
        v = ann[img][key]
        if v in ("", None):
            return -1
        if v not in index:
            raise DatasetError(f"{ann_path}: image {img}: {key} points to {v!r}, which is not an image of the scene")
        return index[v]

    next_pose = np.array([[pointer(nm, a) for a in ACTIONS] for nm in names], dtype=np.int32).reshape(n, len(ACTIONS))
    extra = {a: np.array([pointer(nm, a) for nm in names], dtype=np.int32) for a in EXTRA_ACTIONS}

    # -- boxes -----------------------------------------------------------------------------
    gt_boxes = []
    for nm in names:
        try:
            b = np.array(ann[nm]["bounding_boxes"], dtype=np.int64).reshape(-1, 6)
        except (ValueError, TypeError):
            raise DatasetError(f"{ann_path}: image {nm}: bounding_boxes must be integers") from None
        gt_boxes.append(b)

    # -- instances, camera, metadata -------------------------------------------------------
    id_of = read_instance_id_map(idmap_path)
    name_of = {v: k for k, v in id_of.items()}
    present_path = scene_dir / "present_instance_names.txt"
    present = None
    if present_path.exists():
        present = [ln.strip() for ln in present_path.read_text(encoding="utf-8").splitlines() if ln.strip()]
        unknown = [nm for nm in present if nm not in id_of]
        if unknown:
            raise DatasetError(f"{present_path}: instance {unknown[0]!r} is not in {idmap_path}")
    cam_path = scene_dir / "cameras.txt"
    camera = read_cameras_txt(cam_path) if cam_path.exists() else AVD_CAMERA
    meta_path = scene_dir / META_FILE
    smeta = read_json(meta_path) if meta_path.exists() else {}
    if not isinstance(smeta, dict):
        raise DatasetError(f"{meta_path}: expected an object")

    rgb0 = scene_dir / "jpg_rgb" / names[0]
    _need(rgb0, scene_dir)
    frames = AVDFrames(scene_dir, names, camera, _image_size(rgb0), name_of, p.target_views_dir)

    gt_boxes, box_note = _scene_boxes(scene_dir, names, gt_boxes, frames.image_size, (camera.width, camera.height),
                                      legacy="box_pixels" not in smeta if meta_path.exists() else False)
    mount = p.mount_height if p.mount_height is not None else smeta.get("mount_height")
    depth_dir = scene_dir / "high_res_depth"

    dests_json = _avdb_names(scene_dir, "destination_images.json", index)
    starts_json = _avdb_names(scene_dir, "AOS_initial_positions.json", index)
    avdb_spl = scene_dir / "AVDB" / "shortest_path_lengths.json"
    avdb_spl = read_json(avdb_spl) if avdb_spl.exists() else None

    # -- cached products: grid, locations, L, fused positions --------------------------------
    avdb = scene_dir / "AVDB"
    from avskit.scene import floor_map
    from avskit.scene import visibility

    pdict = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(p).items() if k != "cache"}
    key_src = json.dumps({
        "v": CACHE_VERSION, "params": pdict, "camera": asdict(camera), "ann": _file_sig(ann_path),
        "mat": _file_sig(mat_path), "objloc": _file_sig(avdb / "object_locations.json"),
        "imgpos": _file_sig(avdb / "image_positions.json"), "meta": _file_sig(meta_path),
        "depth": _dir_sig(depth_dir), "img_size": frames.image_size,
        "code": _module_sig(floor_map, visibility),
        # only when present, so that caches of folders without it stay valid
        **({"full_boxes": _file_sig(scene_dir / FULL_BOXES_FILE)} if (scene_dir / FULL_BOXES_FILE).exists() else {}),
    }, sort_keys=True, default=str)
    key = hashlib.sha256(key_src.encode()).hexdigest()
    cache_path = scene_dir / CACHE_FILE
    cached = _read_cache(cache_path, key) if p.cache else None

    if cached is None:
        _need(depth_dir, scene_dir)
        _need(frames.depth_path(0), scene_dir)
        fmp = _floor_map_params(p, frames.depth(0).shape[1], smeta.get("floor_map"))
        if mount is None:
            mount = estimate_mount_height(frames, poses, fmp)
        full_cam = replace(camera, mount_height=float(mount))
        frames.full_camera = full_cam
        grid, locations, L = build_map(frames, poses, full_cam, fmp, _visibility_kwargs(p, full_cam, smeta.get("visibility")))
        cached = {"key": np.array(key), "cells": grid.cells, "origin": np.array(grid.origin, float),
                  "resolution": np.array(grid.resolution, float), "locations": locations,
                  "L": np.packbits(L, axis=1), "k": np.array(L.shape[1]), "mount_height": np.array(float(mount))}
        fused = {}
    else:
        fused = None
    mount = float(cached["mount_height"])
    camera = replace(camera, mount_height=mount)
    frames.full_camera = camera
    frames.camera = replace(frames.camera, mount_height=mount)
    grid = GridMap(np.asarray(cached["cells"], dtype=np.uint8), tuple(float(v) for v in cached["origin"]),
                   float(cached["resolution"]))
    locations = np.asarray(cached["locations"], dtype=np.float64)
    k = int(cached["k"])
    L = np.unpackbits(cached["L"], axis=1, count=k).astype(bool)

    # -- targets -----------------------------------------------------------------------------
    target_ids = _target_ids(scene_dir, gt_boxes, present, id_of)
    obj_pos = _avdb_object_positions(scene_dir, st, order, pos_mm, fsign, mount, p)
    positions: dict[int, np.ndarray] = {}
    for tid in target_ids:
        if obj_pos is not None and tid in obj_pos:
            positions[tid] = obj_pos[tid]
        elif fused is None and f"pos_{tid}" in cached:
            positions[tid] = np.asarray(cached[f"pos_{tid}"], dtype=float)
        else:
            pt = _fuse_position(frames, poses, gt_boxes, tid, p)
            if pt is not None:
                positions[tid] = pt
                cached[f"pos_{tid}"] = pt
                fused = fused if fused is not None else {}
                fused[tid] = pt
    targets: dict[int, Target] = {}
    skipped = []
    spl: dict[int, dict[int, int]] = {}
    for tid in target_ids:
        if tid not in positions:
            skipped.append(tid)
            continue
        pos = positions[tid]
        loc = _nearest(locations, pos)
        if dests_json is not None and str(tid) in dests_json:
            dest = np.array(sorted(set(dests_json[str(tid)])), dtype=np.int64)
        else:
            dest = destination_rule(gt_boxes, tid, camera, L, loc, poses, p)
        if dest.size == 0:
            skipped.append(tid)
            continue
        dist = _distances(next_pose, dest)
        if starts_json is not None and str(tid) in starts_json:
            starts = np.array(starts_json[str(tid)], dtype=np.int64)
        else:
            starts = start_rule(dist, gt_boxes, tid, p)
        spl[tid] = {int(s): int(dist[s]) for s in starts}
        targets[tid] = Target(tid, name_of.get(tid, f"instance_{tid}"), loc, np.asarray(pos, float),
                              np.zeros(3), dest, starts)

    meta = {"scene_dir": str(scene_dir), "mirrored": mirrored, "scale": st.scale,
            "shortest_path_lengths": spl, "skipped_targets": skipped, "loader_params": pdict,
            "boxes": box_note}
    if avdb_spl is not None:
        meta["avdb_shortest_path_lengths"] = avdb_spl
    difficulty = smeta.get("difficulty") or AVD_DIFFICULTY.get(sname)
    if smeta.get("name") and smeta["name"] != sname:
        meta["written_as"] = smeta["name"]  # the folder was renamed: the folder name wins
    scene = Scene(name=sname, poses=poses, next_pose=next_pose, grid=grid,
                 locations=locations, L=L, camera=camera, targets=targets, gt_boxes=gt_boxes,
                 image_names=names, frames=frames, actions=ACTIONS, extra_moves=extra,
                 difficulty=difficulty, source="avd", meta=meta)
    if p.cache and fused is not None:  # computed something new: (re)write the cache, last
        _write_cache(cache_path, cached)
    return scene


def _scene_boxes(scene_dir: Path, names: list[str], boxes: list[np.ndarray], image_size: tuple[int, int],
                 full_size: tuple[int, int], legacy: bool) -> tuple[list[np.ndarray], str]:
    """The Scene's full-resolution boxes from the annotated (image-pixel) ones (module docstring, "Boxes").

    Returns the boxes and how they were obtained: ``same size``, ``legacy`` (already at the
    camera's resolution), ``avskit_full_boxes.json`` or ``scaled``.
    """
    if legacy:
        return boxes, "legacy (camera pixels)"
    if tuple(image_size) == tuple(full_size):
        return boxes, "same size"
    path = scene_dir / FULL_BOXES_FILE
    if path.exists():
        data = read_json(path)
        try:
            stored = data["boxes"]
            sizes_ok = list(data["camera_size"]) == list(full_size) and list(data["image_size"]) == list(image_size)
            full = [np.array(stored.get(nm, []), dtype=np.int64).reshape(-1, 6) for nm in names]
        except (KeyError, TypeError, ValueError, AttributeError):
            raise DatasetError(f"{path}: expected camera_size, image_size and boxes per image name") from None
        if sizes_ok and all(np.array_equal(full_to_image_boxes(f, full_size, image_size), b)
                            for f, b in zip(full, boxes)):
            return full, FULL_BOXES_FILE
        note = f"scaled ({FULL_BOXES_FILE} ignored: it disagrees with annotations.json)"
    else:
        note = "scaled"
    return [image_to_full_boxes(b, image_size, full_size) for b in boxes], note


def build_map(frames: AVDFrames, poses: np.ndarray, camera: Camera, fmp, vis_kw: dict):
    """Floor map (:func:`avskit.scene.floor_map.floor_map_from_depth`), candidate locations and L."""
    from avskit.scene.floor_map import candidate_locations, floor_map_from_depth
    from avskit.scene.visibility import compute_visibility

    depths = (frames.depth(i) for i in range(len(poses)))
    grid = floor_map_from_depth(depths, poses, camera, fmp)
    locations = np.asarray(candidate_locations(grid), dtype=np.float64).reshape(-1, 2)
    if locations.shape[0] == 0:
        raise DatasetError(f"scene {frames.scene_dir.name!r}: the floor map has no candidate cell")
    L = np.asarray(compute_visibility(grid, poses, locations, **vis_kw), dtype=bool)
    return grid, locations, L


def _distances(next_pose: np.ndarray, goals: np.ndarray) -> np.ndarray:
    from avskit.scene.pose_graph import distances_to

    return distances_to(next_pose, goals)


def _target_ids(scene_dir: Path, gt_boxes, present, id_of) -> list[int]:
    annotated = sorted({int(v) for b in gt_boxes for v in b[:, 4]} - {0})
    aos = scene_dir / "AVDB" / "instances_for_AOS.txt"
    if aos.exists():
        ids = []
        for no, line in enumerate(aos.read_text(encoding="utf-8").splitlines(), 1):
            tok = line.split()
            if not tok:
                continue
            if not tok[0].isdigit():
                raise DatasetError(f"{aos}: line {no} must start with an instance id, got {line!r}")
            ids.append(int(tok[0]))
        return sorted(set(ids))
    if present is not None:
        ids = {id_of[nm] for nm in present} - {0}
        return [i for i in annotated if i in ids]
    return annotated


def _avdb_names(scene_dir: Path, fname: str, index: dict[str, int]) -> dict[str, list[int]] | None:
    path = scene_dir / "AVDB" / fname
    if not path.exists():
        return None
    data = read_json(path)
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected an object keyed by instance id")
    out = {}
    for tid, imgs in data.items():
        if not isinstance(imgs, list):
            raise DatasetError(f"{path}: instance {tid}: expected a list of image names")
        for img in imgs:
            if img not in index:
                raise DatasetError(f"{path}: instance {tid}: image {img!r} is not an image of the scene")
        out[str(tid)] = [index[img] for img in imgs]
    return out


def _avdb_object_positions(scene_dir: Path, st: _Structs, order, pos_mm, fsign, mount, p):
    """object_locations.json → {id: avskit (x, y, z)} (module docstring: units)."""
    path = scene_dir / "AVDB" / "object_locations.json"
    if not path.exists():
        return None
    data = read_json(path)
    units = p.avdb_units
    to_mm = {"mm": 1.0, "m": 1000.0, "raw": st.scale}
    if units == "auto":
        units = "mm"
        ip_path = scene_dir / "AVDB" / "image_positions.json"
        if ip_path.exists():
            ip = read_json(ip_path)
            by_name = {nm: i for i, nm in enumerate(st.names)}
            pairs = [(np.asarray(v, float), st.world_pos[by_name[k]]) for k, v in list(ip.items())[:200] if k in by_name]
            if pairs:
                a = np.array([q for q, _ in pairs])
                w = np.array([r for _, r in pairs])
                err = {u: float(np.median(np.abs(a - w * st.scale / to_mm[u]))) for u in to_mm}
                units = min(err, key=err.get)
    f = to_mm[units]
    cam_y = float(np.mean(pos_mm[:, 1]))
    out = {}
    for tid, xyz in data.items():
        try:
            X, Y, Z = (float(v) * f for v in xyz)
        except (TypeError, ValueError):
            raise DatasetError(f"{path}: instance {tid}: expected [x, y, z]") from None
        mh = float(mount) if mount is not None else 0.0
        z_up = mh - (Y - cam_y) / 1000.0 if fsign > 0 else mh + (Y - cam_y) / 1000.0
        out[int(tid)] = np.array([X / 1000.0, fsign * Z / 1000.0, z_up])
    return out


def _fuse_position(frames: AVDFrames, poses, gt_boxes, tid: int, p: AVDLoadParams):
    from avskit.scene.localisation import localise_in_frame

    views = [(i, b) for i, bb in enumerate(gt_boxes) for b in bb if b[4] == tid]
    good = [(i, b) for i, b in views if b[5] <= p.fuse_max_difficulty] or views
    pts = []
    for i, b in good:
        q = localise_in_frame(frames.depth(i), frames.full_camera, poses[i], b[:4])
        if q is not None:
            pts.append(q)
    if not pts:
        return None
    return np.median(np.array(pts), axis=0)


def destination_rule(gt_boxes, tid: int, camera: Camera, L: np.ndarray, loc: int, poses: np.ndarray,
                     p: AVDLoadParams) -> np.ndarray:
    """Destination poses when AVDB gives none (module docstring)."""
    best: dict[int, int] = {}
    central: list[int] = []
    half = p.dest_center_fraction * camera.width / 2.0
    for i, bb in enumerate(gt_boxes):
        for b in bb:
            if b[4] != tid:
                continue
            best[i] = min(best.get(i, 99), int(b[5]))
            if b[5] <= p.dest_max_difficulty and abs((b[0] + b[2]) / 2.0 - camera.width / 2.0) <= half:
                central.append(i)
    if central:
        return np.array(sorted(set(central)), dtype=np.int64)
    if best:
        m = min(best.values())
        return np.array(sorted(i for i, d in best.items() if d == m), dtype=np.int64)
    seeing = np.flatnonzero(L[:, loc])
    if seeing.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.sort(seeing[np.argsort(np.hypot(*(poses[seeing, :2] - poses[seeing, :2].mean(0)).T))[:3]])


def start_rule(dist: np.ndarray, gt_boxes, tid: int, p: AVDLoadParams) -> np.ndarray:
    """Start poses when AVDB gives none: one per path length in ``start_lengths`` (module docstring)."""
    rng = np.random.default_rng(p.start_seed + tid)
    sees = np.array([bool(len(b)) and bool((b[:, 4] == tid).any()) for b in gt_boxes])
    ok = (dist > 0) & ~sees
    avail = sorted(set(dist[ok].tolist()))
    chosen: list[int] = []
    for ell in p.start_lengths:
        if not avail:
            break
        d = min(avail, key=lambda a: (abs(a - ell), a))
        cand = np.flatnonzero(ok & (dist == d))
        cand = np.setdiff1d(cand, chosen)
        if cand.size == 0:
            continue
        chosen.append(int(rng.choice(cand)))
    return np.array(chosen, dtype=np.int64)


# --------------------------------------------------------------------------- the source
@dataclass(frozen=True)
class AVDOptions(AVDLoadParams):
    """``root``: the dataset root (one folder per scan plus instance_id_map.txt); the rest
    are the loader's parameters (:class:`AVDLoadParams`)."""

    root: str = ""


class AVDSource(SceneSource):
    """Scene folders of an AVD-format dataset root (the real AVD or written synthetic scenes)."""

    name = "avd"
    summary = "Active Vision Dataset scene folders under a dataset root (-o root=DIR)"
    Options = AVDOptions

    def _root(self) -> Path:
        if not self.options.root:
            raise DatasetError("avd: no dataset root given (-o root=DIR / --dataset-root DIR)")
        root = Path(self.options.root).expanduser()
        if not root.is_dir():
            raise DatasetError(f"avd: dataset root {root} does not exist")
        return root

    def scene_names(self) -> list[str]:
        root = self._root()
        return sorted(d.name for d in root.iterdir() if d.is_dir() and (d / "annotations.json").exists())

    def list_scenes(self) -> list[dict]:
        """The scene folders under ``root`` ([] when no root is set); DatasetError for a root without scenes."""
        if not self.options.root:
            return []
        root = self._root()
        names = self.scene_names()
        if not names:
            raise DatasetError(f"avd: dataset root {root} has no scene folders (a folder with annotations.json)")
        out = []
        for nm in names:
            d = root / nm
            meta = {}
            if (d / META_FILE).exists():
                try:
                    meta = json.loads((d / META_FILE).read_text())
                except (OSError, ValueError):
                    meta = {}
            rgb = d / "jpg_rgb"
            n = sum(1 for e in os.scandir(rgb) if e.name.endswith(".jpg")) if rgb.is_dir() else 0
            k = None
            cache = d / CACHE_FILE
            if cache.exists():
                try:
                    with np.load(cache) as z:
                        k = int(z["k"])
                except Exception:
                    k = None
            aos = d / "AVDB" / "instances_for_AOS.txt"
            targets = (sum(1 for ln in aos.read_text().splitlines() if ln.strip()) if aos.exists() else None)
            out.append({"name": nm, "difficulty": meta.get("difficulty") or AVD_DIFFICULTY.get(nm),
                        "n": n, "k": k, "targets": targets, "cached": k is not None, "source": "avd",
                        "path": str(d)})
        return out

    def has_scene(self, name: str) -> bool:
        if not self.options.root:
            return False
        return (Path(self.options.root).expanduser() / name / "annotations.json").exists()

    def load(self, name: str) -> Scene:
        root = self._root()
        if not self.has_scene(name):
            known = self.scene_names()
            import difflib

            close = difflib.get_close_matches(name, known, n=3)
            hint = f" Did you mean {', '.join(close)}?" if close else ""
            raise DatasetError(f"avd: unknown scene {name!r} under {root}; known scenes: "
                               f"{', '.join(known) or '(none)'}.{hint}")
        kw = {f.name: getattr(self.options, f.name) for f in fields(AVDLoadParams)}
        return load_scene_folder(root / name, **kw)


__all__ = ["AVDSource", "AVDOptions", "AVDLoadParams", "AVDFrames", "load_scene_folder", "read_json",
           "read_annotations", "read_image_structs", "read_instance_id_map", "read_cameras_txt",
           "depth_name", "destination_rule", "FULL_BOXES_FILE", "start_rule", "estimate_mount_height", "CACHE_FILE",
           "META_FILE", "MAT_FIELDS", "ANNOTATION_KEYS"]
