"""``avskit detectors export``: a detector's outputs over every frame and target of scenes,
in the per-image format that the ``precomputed`` detector reads (:mod:`.precomputed`).

One file per scene, ``OUT/<scene>.json``::

    {"scene": NAME, "format": "avskit-detections", "version": 1, "complete": true,
     "image_size": [W, H], "detector": {name, options}, "calibration": "calibration.json" | null,
     "frames": n, "targets": [ids], "seed": s,
     "detections": {image name: [[x0, y0, x1, y1, score, target id (, map x, map y (, location))], ...]}}

Every image of the scene is a key (``[]`` when nothing was found). Boxes are the
detector's ``Detection.box`` (camera pixels) divided by ``camera.width / W`` (and
``height / H``), the stored images' pixels; ``precomputed`` multiplies back, which gives the
same floats for integer boxes and for tdid's (float32 values; checked by the tests), and
floats within ~1e-13 px otherwise (sim's 0.1-px boxes: 806.4 comes back as 806.4000000000001). A row's class is the target the detector was asked for
(target-driven, like TDID), in the detector's order, the targets in increasing id order.
The detector's calibration file for its options (``Detector.default_calibration``), if
any, is copied to ``OUT/calibration.json`` and named in every file, so PD uses the same
detection model with ``precomputed`` as with the source detector.

Each (scene, target) resets the detector with its own rng, ``default_rng([seed,
crc32(scene), target])``, whatever the chunking and the workers.

Resumable: a scene's file is written atomically when the scene is done, and a finished
scene (a complete file made by the same detector and options) is skipped. Within a scene,
work goes in chunks of ``chunk`` frames (all targets); each finished chunk is appended to
the side file ``OUT/.<scene>.partial.jsonl`` (flushed and fsynced), so a kill loses at most
the chunks in flight; the side file is removed once the scene's file is written. Chunks
run in ``workers`` processes (spawn).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

from avskit.errors import AvskitError

FORMAT = "avskit-detections"
VERSION = 1
CALIBRATION_FILE = "calibration.json"
#: frames per chunk (one line of the side file)
DEFAULT_CHUNK = 64


def partial_path(out: Path, scene: str) -> Path:
    return out / f".{scene}.partial.jsonl"


def target_rng(seed: int, scene_name: str, target: int):
    import numpy as np

    return np.random.default_rng([int(seed) & 0xFFFFFFFF, zlib.crc32(scene_name.encode()), int(target)])


def detection_row(d, sx: float, sy: float) -> list:
    """One Detection as a per-image row in stored-image pixels (see the module docstring)."""
    x0, y0, x1, y1 = d.box
    row = [float(x0) / sx, float(y0) / sy, float(x1) / sx, float(y1) / sy, float(d.score)]
    return row  # the class and the optional point/location are added by the caller


def run_chunk(detector, scene, poses: Iterable[int], seed: int) -> dict[int, list[list]]:
    """{pose: rows} of ``detector`` over ``poses`` and every target of ``scene``."""
    from .precomputed import stored_scale

    sx, sy, _, _ = stored_scale(scene)
    poses = list(poses)
    out: dict[int, list[list]] = {p: [] for p in poses}
    for tid in sorted(scene.targets):
        target = scene.targets[tid]
        detector.reset(scene, target, target_rng(seed, scene.name, tid))
        for p in poses:
            for d in detector.detect(scene, p, target):
                row = detection_row(d, sx, sy) + [int(tid)]
                if d.point is not None:
                    row += [float(d.point[0]), float(d.point[1])]
                    if d.location is not None and int(d.location) >= 0:
                        row.append(int(d.location))
                out[p].append(row)
    return out


# --------------------------------------------------------------------------- worker side
_STATE: dict = {}


def _init_worker(detector: str, options: dict, dataset_root, threads: int) -> None:
    import signal

    from avskit.runtime.threads import limit_threads

    limit_threads(threads)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    from avskit.registry import get_registry

    _STATE.update(detector=get_registry().create("detector", detector, options), root=dataset_root, scenes={})


def _work(scene_name: str, start: int, stop: int, seed: int):
    scenes = _STATE["scenes"]
    if scene_name not in scenes:
        from avskit.api import load_scene

        scenes.clear()  # one scene at a time per worker
        scenes[scene_name] = load_scene(scene_name, _STATE["root"])
    return scene_name, start, stop, run_chunk(_STATE["detector"], scenes[scene_name], range(start, stop), seed)


# --------------------------------------------------------------------------- main side
@dataclass
class SceneJob:
    scene: object
    chunks: list[tuple[int, int]]
    done: dict[int, list]  # pose -> rows
    header: dict
    fresh: bool  # no usable side file: start one

    @property
    def name(self) -> str:
        return self.scene.name


def _header(scene, describe: dict, seed: int, chunk: int) -> dict:
    return {"scene": scene.name, "frames": scene.n, "targets": sorted(int(t) for t in scene.targets),
            "detector": describe, "seed": seed, "chunk": chunk}


def _read_partial(path: Path, header: dict) -> tuple[dict[int, list], set[tuple[int, int]]]:
    """The chunks a killed export left in the side file, if it was the same export; a torn
    last line (the kill came while writing it) is ignored."""
    done: dict[int, list] = {}
    chunks: set[tuple[int, int]] = set()
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return done, chunks
    if not lines:
        return done, chunks
    try:
        if json.loads(lines[0]) != header:
            return done, chunks  # another detector, seed or chunk size: start the scene again
    except ValueError:
        return done, chunks
    for line in lines[1:]:
        try:
            rec = json.loads(line)
            a, b, rows = int(rec["start"]), int(rec["stop"]), rec["rows"]
        except (ValueError, KeyError, TypeError):
            continue
        chunks.add((a, b))
        for k, v in rows.items():
            done[int(k)] = v
    return done, chunks


def _finished(path: Path, header: dict) -> bool:
    """Whether ``path`` is a complete export of this scene by this detector (skip it)."""
    from .precomputed import PrecomputedError

    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if not (isinstance(data, dict) and data.get("complete") and data.get("format") == FORMAT):
        return False
    same = (data.get("detector") == header["detector"] and data.get("seed") == header["seed"]
            and data.get("scene") == header["scene"] and data.get("frames") == header["frames"])
    if not same:
        raise PrecomputedError(f"{path} is an export of another detector, options or seed "
                               f"({json.dumps(data.get('detector'))}, seed {data.get('seed')}); "
                               "use another --out or remove it")
    return True


def _write_scene(out: Path, job: SceneJob, calibration: str | None) -> Path:
    from avskit.runtime.fileio import atomic_write

    from .precomputed import image_names, stored_scale

    scene = job.scene
    _, _, W, H = stored_scale(scene)
    names = image_names(scene)
    data = {"scene": scene.name, "format": FORMAT, "version": VERSION, "complete": True,
            "image_size": [W, H], "detector": job.header["detector"], "calibration": calibration,
            "frames": scene.n, "targets": job.header["targets"], "seed": job.header["seed"],
            "detections": {names[p]: job.done[p] for p in range(scene.n)}}
    path = out / f"{scene.name}.json"
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(data, separators=(",", ":")) + "\n", encoding="utf-8")
    partial_path(out, scene.name).unlink(missing_ok=True)
    return path


class _SideFile:
    """Appends finished chunks to a scene's side file, durably."""

    def __init__(self, path: Path, header: dict, fresh: bool) -> None:
        if fresh:
            path.write_text(json.dumps(header) + "\n", encoding="utf-8")
        self.f = open(path, "a", encoding="utf-8")

    def add(self, start: int, stop: int, rows: dict[int, list]) -> None:
        self.f.write(json.dumps({"start": start, "stop": stop, "rows": {str(k): v for k, v in rows.items()}},
                                separators=(",", ":")) + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


def export_detections(detector: str, options: dict, scene_names: list[str], out: str | Path, *,
                      workers: int = 1, dataset_root: str | None = None, seed: int = 0,
                      chunk: int = DEFAULT_CHUNK, progress: bool = True,
                      log: Callable[[str], None] | None = None) -> dict:
    """Export ``detector`` over ``scene_names`` into ``out`` (module docstring); returns
    ``{"written": [paths], "skipped": [scene names], "frames": computed frames, "seconds": s}``."""
    from avskit.api import load_scene
    from avskit.registry import get_registry
    from avskit.runtime.fileio import atomic_write, check_output

    say = log or (lambda m: print(m, file=sys.stderr))
    out = Path(out)
    check_output(out, folder=True)
    det = get_registry().create("detector", detector, options)  # bad name/options: before any work
    describe = det.describe()
    out.mkdir(parents=True, exist_ok=True)
    calib_src = det.default_calibration() if hasattr(det, "default_calibration") else None
    calibration = None
    if calib_src and Path(calib_src).exists():
        calibration = CALIBRATION_FILE
        dst = out / CALIBRATION_FILE
        if not dst.exists() or dst.read_bytes() != Path(calib_src).read_bytes():
            with atomic_write(dst) as tmp:
                shutil.copyfile(calib_src, tmp)

    t0 = time.perf_counter()
    jobs: list[SceneJob] = []
    skipped: list[str] = []
    for name in scene_names:
        scene = load_scene(name, dataset_root)
        header = _header(scene, describe, seed, chunk)
        if _finished(out / f"{scene.name}.json", header):
            skipped.append(scene.name)
            continue
        done, have = _read_partial(partial_path(out, scene.name), header)
        chunks = [(a, min(a + chunk, scene.n)) for a in range(0, scene.n, chunk)]
        if have:
            say(f"resume: scene {scene.name}: {len(have)} of {len(chunks)} chunks already in "
                f"{partial_path(out, scene.name).name}")
        jobs.append(SceneJob(scene, [c for c in chunks if c not in have], done, header, fresh=not have))
    if skipped:
        say(f"skipped (already exported): {', '.join(skipped)}")

    total = sum(b - a for j in jobs for a, b in j.chunks)
    written: list[Path] = []
    sides = {j.name: _SideFile(partial_path(out, j.name), j.header, j.fresh) for j in jobs if j.chunks}
    by_name = {j.name: j for j in jobs}
    remaining = {j.name: len(j.chunks) for j in jobs}
    try:
        for j in jobs:  # scenes with nothing left to compute (all chunks in the side file)
            if not j.chunks:
                written.append(_write_scene(out, j, calibration))
        with _progress(total, progress, say) as advance:
            def finish(name, a, b, rows):
                job = by_name[name]
                for k, v in rows.items():
                    job.done[int(k)] = v
                sides[name].add(a, b, rows)
                advance(b - a, name)
                remaining[name] -= 1
                if remaining[name] == 0:
                    sides.pop(name).close()
                    written.append(_write_scene(out, job, calibration))

            units = [(j.name, a, b) for j in jobs for a, b in j.chunks]
            if workers <= 1 or len(units) <= 1:
                for j in jobs:
                    for a, b in j.chunks:
                        finish(j.name, a, b, run_chunk(det, j.scene, range(a, b), seed))
            else:
                _run_pool(units, detector, options, dataset_root, seed, workers, finish)
    finally:
        for s in sides.values():
            s.close()
    return {"written": written, "skipped": skipped, "frames": total,
            "seconds": round(time.perf_counter() - t0, 3)}


def _run_pool(units, detector, options, dataset_root, seed, workers, finish) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    n_cpu = os.cpu_count() or 1
    workers = min(workers, len(units))
    threads = max(1, n_cpu // workers)
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                             initargs=(detector, dict(options), dataset_root, threads)) as pool:
        todo = list(units)
        running = set()
        try:
            while todo or running:
                while todo and len(running) < 2 * workers:  # a few queued, not all: a kill loses little
                    running.add(pool.submit(_work, *todo.pop(0), seed))
                done, running = wait(running, return_when=FIRST_COMPLETED)
                for fut in done:
                    exc = fut.exception()
                    if exc is not None:
                        if isinstance(exc, AvskitError):
                            raise exc
                        raise RuntimeError(f"export worker failed: {type(exc).__name__}: {exc}") from exc
                    finish(*fut.result())
        except BaseException:  # Ctrl-C, a failed chunk: do not wait for the queued chunks
            pool.shutdown(wait=False, cancel_futures=True)
            raise


class _progress:
    """A rich bar on a terminal, else a plain line per finished chunk (at most every 2 s)."""

    def __init__(self, total: int, enabled: bool, say) -> None:
        from avskit.cli.common import stderr_console

        self.total, self.say, self.done = total, say, 0
        self.console = stderr_console()
        self.rich = enabled and self.console.is_terminal
        self.plain = enabled and not self.rich
        self.t0 = self.last = time.perf_counter()

    def __enter__(self):
        if self.rich:
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn,
                                       TimeRemainingColumn)

            self.bar = Progress(TextColumn("[bold]export"), TextColumn("{task.description}"), BarColumn(),
                                MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                                console=self.console)
            self.bar.__enter__()
            self.task = self.bar.add_task("", total=self.total)
        return self.advance

    def advance(self, frames: int, scene: str) -> None:
        self.done += frames
        if self.rich:
            self.bar.update(self.task, advance=frames, description=scene)
        elif self.plain:
            now = time.perf_counter()
            if now - self.last >= 2.0 or self.done == self.total:
                self.last = now
                self.say(f"export: {self.done}/{self.total} frames ({100 * self.done / max(self.total, 1):.0f}%), "
                         f"scene {scene}, {now - self.t0:.0f}s")

    def __exit__(self, *exc):
        if self.rich:
            self.bar.__exit__(*exc)
        return False
