"""The results store: ``episodes.jsonl`` (read, repaired, appended) and ``run.json``.

Each line is written with a single ``os.write`` on an ``O_APPEND`` descriptor the moment
its episode finishes, so a killed run loses at most the episodes in flight; a torn last
line (killed mid-write, or a full disk) is detected and cut off on resume.
"""
from __future__ import annotations

import json
import os
import time
from pathlib import Path

from ..errors import AvskitError

EPISODES_FILE = "episodes.jsonl"
RUN_FILE = "run.json"
#: files ``--overwrite`` removes (never anything else in the directory)
OUTPUT_FILES = (EPISODES_FILE, RUN_FILE, "summary.md", "summary.csv",
                "fig_success_by_path_length.png", "fig_errors.png")


def record_key(d: dict) -> tuple[str, str, int, int]:
    return (str(d["method"]), str(d["scene"]), int(d["target"]), int(d["start"]))



def read_jsonl(path: Path, repair: bool = False) -> tuple[list[dict], int]:
    """Parse ``episodes.jsonl``; return (records, dropped lines).

    A torn last line (no newline or unparseable) is dropped; with ``repair`` the file is
    cut back to the last complete line (or rewritten without any bad line).
    """
    path = Path(path)
    if not path.exists():
        return [], 0
    data = path.read_bytes()
    records: list[dict] = []
    good_end = 0
    bad = 0
    bad_inside = False
    pos = 0
    while pos < len(data):
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        chunk = data[pos:end]
        ok = False
        if nl >= 0 and chunk.strip():
            try:
                d = json.loads(chunk)
                record_key(d)
                records.append(d)
                ok = True
            except (ValueError, KeyError, TypeError):
                pass
        elif nl >= 0:  # blank line: harmless
            ok = True
        if ok:
            if bad:
                bad_inside = True
            good_end = end
        else:
            bad += 1
        pos = end
    if repair and bad:
        if bad_inside:
            tmp = path.with_suffix(".jsonl.tmp")
            tmp.write_bytes(b"".join((json.dumps(r, separators=(",", ":")) + "\n").encode() for r in records))
            os.replace(tmp, path)
        else:
            with open(path, "r+b") as f:
                f.truncate(good_end)
    return records, bad


class JsonlWriter:
    """Appends one complete line per ``write`` with a single ``os.write`` (O_APPEND)."""

    def __init__(self, path: Path, fsync_every: float = 2.0) -> None:
        self.path = Path(path)
        self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        self.fsync_every = fsync_every
        self._last_sync = time.monotonic()

    def write(self, line: str) -> None:
        data = (line + "\n").encode()
        n = os.write(self.fd, data)
        while n < len(data):  # short write (rare): finish the line
            n += os.write(self.fd, data[n:])
        now = time.monotonic()
        if now - self._last_sync >= self.fsync_every:
            os.fsync(self.fd)
            self._last_sync = now

    def close(self) -> None:
        if self.fd >= 0:
            try:
                os.fsync(self.fd)
            finally:
                os.close(self.fd)
                self.fd = -1


def _json_default(o):
    import numpy as np

    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.bool_):
        return bool(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


_FAST_FIELDS: tuple[str, ...] | None = None
_FAST_OK: bool | None = None


def _record_dict(record) -> dict:
    """``record.to_json()`` without ``dataclasses.asdict``'s deep copy (≈10× faster).

    Used only after checking, once per process, that it gives exactly ``to_json()``'s
    dict for a real record; otherwise ``to_json()`` is used.
    """
    global _FAST_FIELDS, _FAST_OK
    if _FAST_OK is False:
        return record.to_json()
    if _FAST_FIELDS is None:
        import dataclasses

        _FAST_FIELDS = tuple(f.name for f in dataclasses.fields(record))
    d = {k: getattr(record, k) for k in _FAST_FIELDS}
    d["path_length"] = record.path_length
    if _FAST_OK is None:
        ref = record.to_json()
        _FAST_OK = list(ref.items()) == list(d.items())
        return ref
    return d


def record_line(record) -> str:
    """The JSONL line of one EpisodeRecord: ``to_json()`` as compact JSON (deterministic:
    no timing, fixed key order)."""
    return json.dumps(_record_dict(record), separators=(",", ":"), default=_json_default)


def _write_json_atomic(path: Path, obj: dict) -> None:
    from ..fileio import atomic_write

    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, default=_json_default) + "\n")


def prepare_output(out: Path, resume: bool, overwrite: bool, check_only: bool = False) -> None:
    """Refuse to clobber an existing result unless ``resume`` or ``overwrite``; with
    ``overwrite`` remove our files (only those, never the directory)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise AvskitError(f"--out {out} exists and is not a directory")
    ep = out / EPISODES_FILE
    existing = ep.exists() and ep.stat().st_size > 0  # a run.json alone holds no results
    if existing and not resume and not overwrite:
        raise AvskitError(f"{out} already holds results; use --resume to continue them or "
                          "--overwrite to replace them")
    if check_only:
        return
    if existing and overwrite and not resume:
        for name in OUTPUT_FILES:
            (out / name).unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
