"""On-disk cache of TDID detections, shared by every process (eval workers, methods, runs).

TDID's output for one frame and one target is a deterministic function of the frame, the
target's views, the weights and the post-processing settings, and a benchmark asks for
the same (frame, target) again and again: five methods run the same episodes, and the
episodes of one target overlap. So each result is computed once and kept in an SQLite
file per (scene, checkpoint, settings) under ``<cache>/detections/tdid/``. SQLite does
the locking between processes; a row is the exact float arrays that
:func:`avskit_detectors.tdid.core.detect_boxes` returned, so a cached and a computed
detection are bit-identical, and results do not depend on the cache or on which worker
filled it.

Keys: the scene's fingerprint (:func:`scene_fingerprint`: name, sizes, image names and
the bytes of two frames, so a regenerated scene gets new rows), the checkpoint's SHA-256
and the settings (network config, ``min_score``, ``nms_iou``, ``max_detections``, the
torch version). A damaged cache file is moved aside and rebuilt, never trusted.
"""
from __future__ import annotations

import hashlib
import json
import sqlite3
from collections import OrderedDict
from pathlib import Path

import numpy as np

#: bump when the stored layout or what is stored changes
CACHE_VERSION = 1

_FINGERPRINTS: dict[int, tuple[object, str]] = {}

#: per process, per cache file: the rows already read or written (read-only arrays).
#: Every method's detector asks for the same (frame, target) again; a dict lookup is much
#: cheaper than an SQLite query. Bounded: the oldest rows are dropped first.
_ROWS: dict[Path, OrderedDict] = {}
ROWS_PER_FILE = 1 << 18


def scene_fingerprint(scene) -> str:
    """A short hash of what TDID sees of a scene (memoised per Scene object)."""
    hit = _FINGERPRINTS.get(id(scene))
    if hit is not None and hit[0] is scene:
        return hit[1]
    h = hashlib.sha256()
    h.update(json.dumps([scene.name, scene.n, scene.k, scene.source]).encode())
    h.update("\n".join(scene.image_names or []).encode())
    if scene.frames is not None:
        for pose in sorted({0, scene.n - 1}):
            h.update(np.ascontiguousarray(scene.frames.bgr(pose)).tobytes())
    fp = h.hexdigest()[:20]
    _FINGERPRINTS[id(scene)] = (scene, fp)
    return fp


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class DetectionCache:
    """``get``/``put`` of (boxes, scores, frame shape) by (scene, pose, target) for one model
    and its settings."""

    def __init__(self, root: str | Path, model_key: str) -> None:
        self.root = Path(root)
        self.model_key = model_key
        self._conns: dict[str, sqlite3.Connection] = {}
        self.hits = self.misses = 0

    def _conn(self, scene) -> tuple[sqlite3.Connection, OrderedDict]:
        """The scene's SQLite connection and the process's rows of that file."""
        fp = scene_fingerprint(scene)
        hit = self._conns.get(fp)
        if hit is not None:
            return hit
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / f"{scene.name}-{fp}-{self.model_key}.sqlite"
        try:
            con = self._open(path)
        except sqlite3.DatabaseError:
            path.replace(path.with_suffix(".damaged"))  # never trust a damaged cache: rebuild
            _ROWS.pop(path, None)
            con = self._open(path)
        hit = self._conns[fp] = (con, _ROWS.setdefault(path, OrderedDict()))
        return hit

    @staticmethod
    def _open(path: Path) -> sqlite3.Connection:
        con = sqlite3.connect(path, timeout=60.0, isolation_level=None)
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("PRAGMA synchronous=OFF")  # a cache: losing the last rows on a crash is fine
        con.execute("CREATE TABLE IF NOT EXISTS det (pose INTEGER, target INTEGER, n INTEGER, "
                    "boxes BLOB, scores BLOB, bdtype TEXT, sdtype TEXT, height INTEGER, width INTEGER, "
                    "PRIMARY KEY (pose, target))")
        con.execute("SELECT count(*) FROM det").fetchone()  # raises DatabaseError if damaged
        return con

    def get(self, scene, pose: int, target: int):
        """(boxes, scores, frame shape) or None; the arrays are read-only."""
        key = (int(pose), int(target))
        try:
            con, rows = self._conn(scene)
        except sqlite3.DatabaseError:
            self.misses += 1
            return None
        value = rows.get(key)
        if value is not None:
            self.hits += 1
            return value
        try:
            row = con.execute(
                "SELECT n, boxes, scores, bdtype, sdtype, height, width FROM det WHERE pose=? AND target=?",
                key).fetchone()
        except sqlite3.DatabaseError:
            row = None
        if row is None:
            self.misses += 1
            return None
        self.hits += 1
        n, b, s, bdt, sdt, h, w = row
        return self._remember(rows, key, np.frombuffer(b, dtype=bdt).reshape(n, 4), np.frombuffer(s, dtype=sdt),
                              (h, w))

    def put(self, scene, pose: int, target: int, boxes: np.ndarray, scores: np.ndarray,
            shape: tuple[int, int]) -> None:
        """Keep one result; ``shape`` = (height, width) of the frame the boxes are in."""
        boxes = np.ascontiguousarray(boxes).reshape(-1, 4)
        scores = np.ascontiguousarray(scores).reshape(-1)
        try:
            con, rows = self._conn(scene)
            con.execute(
                "INSERT OR IGNORE INTO det VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (int(pose), int(target), len(scores), boxes.tobytes(), scores.tobytes(),
                 boxes.dtype.str, scores.dtype.str, int(shape[0]), int(shape[1])))
        except sqlite3.OperationalError:
            return  # read-only or full cache folder: the detection is still returned, just not kept
        # what a later get() returns is what SQLite would give back: the same bytes
        self._remember(rows, (int(pose), int(target)), boxes.copy(), scores.copy(), (int(shape[0]), int(shape[1])))

    @staticmethod
    def _remember(rows: OrderedDict, key, boxes: np.ndarray, scores: np.ndarray, shape) -> tuple:
        boxes.flags.writeable = False
        scores.flags.writeable = False
        value = rows[key] = (boxes, scores, shape)
        if len(rows) > ROWS_PER_FILE:
            rows.popitem(last=False)
        return value

    def __getstate__(self):  # connections do not cross processes
        d = dict(self.__dict__)
        d["_conns"] = {}
        return d
