"""The frames of a written AVD scene: rendered (or copied) and stored as JPEG + depth PNG.

:func:`write_frames` stores ``jpg_rgb/<name>`` and ``high_res_depth/<depth name>`` for every
pose of a Scene: rendered from ``scene.meta["layout"]`` (:func:`avskit_scenes.synthetic.render.render`)
at the written size, else copied from ``scene.frames`` (resized when the size differs: RGB
by area, depth by nearest neighbour). A scene with a layout and at least
:data:`POOL_MIN_IMAGES` poses may be rendered in a spawn process pool (one numba thread per
worker); when the pool cannot run, it is rendered in-process.

A scene of the ``camera`` world (``scene.meta["world"]``) is developed by the camera model
(:func:`avskit_scenes.synthetic.camera_world.camera_frame`) and its JPEG bytes stored as
they are, so the in-memory frames (:class:`~avskit_scenes.synthetic.camera_world.CameraFrames`,
which decode the same bytes) equal the written ones.

Each file is written under a ``.part`` name and renamed, so a frame whose two files exist is
complete: :func:`write_frames` skips those (a killed write resumes where it stopped, in the
folder :func:`partial_folder` names).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from avskit.errors import DatasetError
from avskit.scene import Scene

from avskit_scenes.avd.files import depth_name

Progress = Callable[[int, int], None]


def frame_function(scene: Scene, image_size: tuple[int, int]):
    """pose → (bgr, depth_mm) at ``image_size``: rendered from the layout (and developed by the camera
    model in the camera world: the decoded JPEG), else the scene's frames resized."""
    layout = scene.meta.get("layout")
    W, H = image_size
    if layout is not None and scene.meta.get("world", "v1") == "camera":
        from avskit_scenes.synthetic.camera_model import decode_jpeg
        from avskit_scenes.synthetic.camera_world import camera_frame

        def frame(i: int):
            jpeg, depth, _ = camera_frame(layout, scene.camera, scene.poses[i], i, (W, H))
            return decode_jpeg(jpeg), depth
        return frame
    if layout is not None:
        from avskit_scenes.synthetic.render import render

        def frame(i: int):
            bgr, depth, _ = render(layout, scene.camera, scene.poses[i], (W, H))
            return bgr, depth
        return frame
    if scene.frames is None:
        raise DatasetError(f"scene {scene.name!r} has neither a layout nor frames: nothing to write as images")
    import cv2

    def frame(i: int):
        bgr, depth = np.asarray(scene.frames.bgr(i)), np.asarray(scene.frames.depth(i))
        if (bgr.shape[1], bgr.shape[0]) != (W, H):
            bgr = cv2.resize(bgr, (W, H), interpolation=cv2.INTER_AREA)
        if (depth.shape[1], depth.shape[0]) != (W, H):
            depth = cv2.resize(depth, (W, H), interpolation=cv2.INTER_NEAREST)
        return bgr, depth.astype(np.uint16)
    return frame


#: scenes with fewer poses are rendered in-process (a pool's start-up would dominate)
POOL_MIN_IMAGES = 300
_CHUNK = 40


def _write_bytes(path: Path, data: bytes) -> None:
    """``data`` to ``path`` through a ``.part`` file and a rename: the file is complete or absent."""
    import os

    part = path.with_name(path.name + ".part")
    try:
        part.write_bytes(data)
        os.replace(part, path)
    except OSError as exc:
        raise DatasetError(f"cannot write {path}: {exc.strerror or exc}") from None


def _encode(img: np.ndarray, ext: str, opts) -> bytes:
    import cv2

    ok, buf = cv2.imencode(ext, img, opts)
    if not ok:
        raise DatasetError(f"cannot encode a {ext} image")
    return buf.tobytes()


def store_frame(folder: Path, name: str, bgr: np.ndarray | None, depth: np.ndarray, jpg_opts,
                jpeg: bytes | None = None) -> None:
    """Write one frame: ``jpg_rgb/<name>`` (``bgr`` encoded with ``jpg_opts``, or the bytes ``jpeg``)
    and its uint16 depth PNG ``high_res_depth/<depth name>`` (depth first: the JPEG marks it complete)."""
    import cv2

    png = _encode(np.asarray(depth, dtype=np.uint16), ".png", [cv2.IMWRITE_PNG_COMPRESSION, 1])
    _write_bytes(folder / "high_res_depth" / depth_name(name), png)
    _write_bytes(folder / "jpg_rgb" / name, jpeg if jpeg is not None else _encode(bgr, ".jpg", jpg_opts))


def frame_done(folder: Path, name: str) -> bool:
    """Whether both files of a frame are there (each is renamed into place only once complete)."""
    return (folder / "jpg_rgb" / name).is_file() and (folder / "high_res_depth" / depth_name(name)).is_file()


def render_and_store(layout, camera, pose, index: int, size, folder: Path, name: str, jpg_opts, world: str) -> None:
    """Render pose ``index`` of a layout at ``size`` (through the camera model in the camera world) and store it."""
    if world == "camera":
        from avskit_scenes.synthetic.camera_world import camera_frame

        jpeg, depth, _ = camera_frame(layout, camera, np.asarray(pose), index, size)
        store_frame(folder, name, None, depth, jpg_opts, jpeg=jpeg)
        return
    from avskit_scenes.synthetic.render import render

    bgr, depth, _ = render(layout, camera, np.asarray(pose), size)
    store_frame(folder, name, bgr, depth, jpg_opts)


_W: dict = {}


def _worker_init(layout, camera, size, folder, jpg_opts, world="v1") -> None:
    try:
        import numba

        numba.set_num_threads(1)  # the pool provides the parallelism
    except Exception:  # pragma: no cover - numba missing or threading layer fixed
        pass
    _W.update(layout=layout, camera=camera, size=size, folder=Path(folder), jpg=jpg_opts, world=world)


def _worker_render(chunk: list[tuple[int, str, tuple[float, float, float]]]) -> int:
    for i, name, pose in chunk:
        render_and_store(_W["layout"], _W["camera"], pose, i, _W["size"], _W["folder"], name, _W["jpg"], _W["world"])
    return len(chunk)


def _render_with_pool(layout, scene: Scene, names, folder: Path, size, jpg_opts, workers: int, progress,
                      todo: list[int]) -> bool:
    """Render and store every frame in a spawn process pool, chunk by chunk.

    False when the pool cannot run (e.g. a ``__main__`` that spawn cannot re-import, or a
    worker killed): the caller then renders in-process.
    """
    import multiprocessing as mp
    import warnings
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    try:
        return _pool_run(layout, scene, names, folder, size, jpg_opts, workers, progress, todo,
                         mp, ProcessPoolExecutor, as_completed)
    except (BrokenProcessPool, OSError) as exc:
        warnings.warn(f"avd_writer: process pool failed ({type(exc).__name__}: {exc}); rendering in-process",
                      RuntimeWarning, stacklevel=4)
        return False


def _pool_run(layout, scene, names, folder, size, jpg_opts, workers, progress, todo, mp, ProcessPoolExecutor,
              as_completed) -> bool:
    items = [(i, names[i], tuple(float(v) for v in scene.poses[i])) for i in todo]
    chunk = max(1, round(_CHUNK * 320 * 180 / (size[0] * size[1])))  # ~constant work per chunk: progress at 1080p
    chunks = [items[k:k + chunk] for k in range(0, len(items), chunk)]
    done = scene.n - len(todo)
    world = scene.meta.get("world", "v1")
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                             initargs=(layout, scene.camera, size, str(folder), jpg_opts, world)) as pool:
        futures = [pool.submit(_worker_render, c) for c in chunks]
        try:
            for f in as_completed(futures):
                done += f.result()
                if progress is not None:
                    progress(done, scene.n)
        except BaseException:
            for f in futures:
                f.cancel()
            raise
    return True


def write_frames(scene: Scene, names: list[str], folder: Path, frame, size: tuple[int, int], jpeg_quality: int,
                 workers: int, progress: Progress | None) -> None:
    """Store every frame of ``scene`` under ``folder`` (module docstring) that is not there yet;
    ``frame`` is :func:`frame_function`'s; ``progress(done, total)`` as frames are stored."""
    import cv2

    (folder / "jpg_rgb").mkdir(exist_ok=True)
    (folder / "high_res_depth").mkdir(exist_ok=True)
    total = scene.n
    jpg_opts = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
    layout = scene.meta.get("layout")
    todo = [i for i in range(total) if not frame_done(folder, names[i])]
    if progress is not None and len(todo) < total:
        progress(total - len(todo), total)  # resumed: those are done
    pooled = False
    if layout is not None and workers > 1 and len(todo) >= POOL_MIN_IMAGES:
        pooled = _render_with_pool(layout, scene, names, folder, size, jpg_opts, workers, progress, todo)
        todo = [i for i in todo if not frame_done(folder, names[i])] if not pooled else []
    done = total - len(todo)
    world = scene.meta.get("world", "v1")
    for i in todo:
        if layout is not None:
            render_and_store(layout, scene.camera, scene.poses[i], i, size, folder, names[i], jpg_opts, world)
        else:
            bgr, depth = frame(i)
            store_frame(folder, names[i], bgr, depth, jpg_opts)
        done += 1
        if progress is not None:
            progress(done, total)


def partial_folder(scene: Scene, root: Path, dir_name: str, size: tuple[int, int], jpeg_quality: int) -> Path | None:
    """The resumable work folder ``root/.<dir_name>.partial-<fingerprint>`` of a scene with a layout
    (None without one: its frames cannot be told apart from another scene's).

    The fingerprint hashes what the stored frames depend on (scene name, size, JPEG quality,
    world, the renderer's and camera model's sources, layout, poses), so a folder left by a
    killed write of the same scene is reused and its complete frames kept; a partial folder of
    other settings for the same ``dir_name`` is removed, and so is whatever a killed write left
    besides complete frames.
    """
    import hashlib
    import json
    import shutil

    layout = scene.meta.get("layout")
    if layout is None:
        return None
    from avskit_scenes.synthetic import render as renderer
    from avskit_scenes.synthetic.camera_world import world_key
    from avskit_scenes.synthetic.layout import layout_to_dict

    world = scene.meta.get("world", "v1")
    spec = [scene.name, [int(v) for v in size], int(jpeg_quality), world, world_key(world), layout_to_dict(layout)]
    h = hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode())
    for m in ("render.py", "_raycast.py"):  # the renderer's sources
        h.update((Path(renderer.__file__).parent / m).read_bytes())
    h.update(np.ascontiguousarray(scene.poses, dtype=np.float64).tobytes())
    path = root / f".{dir_name}.partial-{h.hexdigest()[:12]}"
    for other in root.glob(f".{dir_name}.partial-*"):
        if other != path:
            shutil.rmtree(other, ignore_errors=True)
    path.mkdir(exist_ok=True)
    for p in path.iterdir():  # keep only complete frames
        if p.name not in ("jpg_rgb", "high_res_depth"):
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink()
        else:
            for q in p.glob("*.part"):
                q.unlink()
    return path
