"""The results store: ``episodes.jsonl`` (read, repaired, appended) and ``run.json``.

Each line is written with a single ``os.write`` on an ``O_APPEND`` descriptor the moment
its episode finishes, so a killed run loses at most the episodes in flight; a torn last
line (killed mid-write, or a full disk) is detected and cut off on resume.
"""
from __future__ import annotations

import json
import os
import socket
import sys
import time
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from avskit.errors import AvskitError
from avskit.runtime.fileio import atomic_write, check_output, json_default, remove_stale_temps

EPISODES_FILE = "episodes.jsonl"
RUN_FILE = "run.json"
#: files ``--overwrite`` removes (never anything else in the directory)
OUTPUT_FILES = (EPISODES_FILE, RUN_FILE, "summary.md", "summary.csv", "paired.csv",
                "fig_success_by_path_length.png", "fig_errors.png")
#: the AVDB submission files (``submission_<method>.json``) ``--overwrite`` also removes
SUBMISSION_GLOB = "submission_*.json"


class ResultsError(AvskitError):
    """A results folder that cannot be used as it is: in use, unwritable, full, or with
    records or a run.json that do not belong to this run."""


def record_key(d: dict) -> tuple[str, str, int, int]:
    return (str(d["method"]), str(d["scene"]), int(d["target"]), int(d["start"]))


#: the fields every episode record must have (type checked) for report and resume to use it
RECORD_FIELDS: dict[str, type | tuple[type, ...]] = {
    "method": str, "scene": str, "target": int, "start": int, "success": bool,
    "path_length": int, "shortest_path_length": int, "error_type": (str, type(None)),
}
#: fields of RECORD_FIELDS that count (never negative); optional fields that are index lists
COUNT_FIELDS, INDEX_LIST_FIELDS = ("target", "start", "path_length", "shortest_path_length"), ("actions", "poses")
#: the record field naming the configuration it was produced with (:func:`avskit.evaluation.config.config_id`)
CONFIG_FIELD = "config_id"


def check_record(d) -> str | None:
    """Why ``d`` is not a usable episode record (a short phrase), or None if it is."""
    if not isinstance(d, dict):
        return "not a JSON object"
    for name, typ in RECORD_FIELDS.items():
        if name not in d:
            return f"no {name!r}"
        v = d[name]
        if not isinstance(v, typ) or (typ is int and isinstance(v, bool)):
            return f"{name!r} is not {_type_name(typ)}"
    if CONFIG_FIELD in d and not isinstance(d[CONFIG_FIELD], str):
        return f"{CONFIG_FIELD!r} is not a string"
    for name in COUNT_FIELDS:
        if not 0 <= d[name] < 1 << 53:  # a float's exact range: metrics divide by them
            return f"{name!r} is negative" if d[name] < 0 else f"{name!r} is out of range"
    for name in (n for n in INDEX_LIST_FIELDS if n in d):  # optional, but a list of indices where present
        if not isinstance(d[name], list) or not all(type(x) is int and x >= 0 for x in d[name]):
            return f"{name!r} is not a list of indices"
    return None


def _type_name(typ) -> str:
    names = {str: "a string", int: "an integer", bool: "true/false"}
    if isinstance(typ, tuple):
        return " or ".join("null" if t is type(None) else names.get(t, t.__name__) for t in typ)
    return names.get(typ, typ.__name__)


@dataclass
class EpisodesFile:
    """What :func:`read_episodes` found: one record per key, and every line it skipped."""

    path: Path
    records: list[dict] = field(default_factory=list)
    #: reason → 1-based line numbers of the lines skipped for it
    skipped: dict[str, list[int]] = field(default_factory=dict)
    #: the file ends in an incomplete line (a kill mid-write, or a full disk)
    torn_end: bool = False
    #: byte offset after the last complete line (where a torn end is cut)
    good_end: int = 0

    @property
    def n_skipped(self) -> int:
        return sum(len(v) for v in self.skipped.values())

    def count(self, reason: str) -> int:
        return len(self.skipped.get(reason, ()))

    def describe_skipped(self) -> str:
        """``"3 line(s) skipped: 1 duplicate episode (line 7), 2 not JSON (lines 9, 12)"``."""
        parts = []
        for reason, lines in self.skipped.items():
            where = ", ".join(str(n) for n in lines[:3]) + (", ..." if len(lines) > 3 else "")
            parts.append(f"{len(lines)} {reason} (line{'s' if len(lines) > 1 else ''} {where})")
        return f"{self.n_skipped} line(s) of {self.path} skipped: " + "; ".join(parts)


#: skip reasons (also the words the messages use)
TORN, NOT_JSON, DUPLICATE, FOREIGN, NO_ID = ("incomplete last line", "not JSON", "duplicate episode",
                                             "from another configuration", "record(s) without a config_id")
NOT_PLANNED = "record(s) of an episode not in the run's plan"


@dataclass(frozen=True)
class RunPlan:
    """The episodes a results folder may hold: methods, scenes and (target, start) pairs per
    scene (``None``: not recorded, so not checked). Built from run.json by :func:`run_plan`."""

    methods: frozenset | None = None
    scenes: frozenset | None = None
    pairs: dict | None = None  # scene → frozenset of (target, start)

    def why_not(self, d: dict) -> str | None:
        """None if the record ``d`` belongs to the plan, else what does not."""
        if self.methods is not None and d["method"] not in self.methods:
            return f"method {d['method']!r}"
        if self.scenes is not None and d["scene"] not in self.scenes:
            return f"scene {d['scene']!r}"
        pairs = (self.pairs or {}).get(d["scene"])
        if pairs is not None and (d["target"], d["start"]) not in pairs:
            return f"target {d['target']}, start {d['start']}"
        return None


def run_plan(run_info: dict) -> RunPlan:
    """The :class:`RunPlan` recorded in run.json (its ``config`` and ``plan``)."""
    config = run_info.get("config") if isinstance(run_info.get("config"), dict) else {}
    methods = config.get("methods")
    scenes = config.get("scenes")
    plan = run_info.get("plan")
    pairs = None
    if isinstance(plan, dict):
        pairs = {sc: frozenset((int(t), int(st)) for t, st in v) for sc, v in plan.items() if isinstance(v, list)}
    return RunPlan(frozenset(methods) if isinstance(methods, dict) else None,
                   frozenset(scenes) if isinstance(scenes, dict) else None, pairs)


def read_episodes(path: Path, config_ids: dict[str, str] | None = None,
                  plan: RunPlan | None = None) -> EpisodesFile:
    """Read ``episodes.jsonl`` line by line, keeping each episode key once.

    Skipped (and counted by reason): an incomplete last line, lines that are not JSON
    (binary junk included), records missing a field of :data:`RECORD_FIELDS`, a second
    record for a key already read; with ``config_ids`` (method → the
    :func:`~avskit.evaluation.config.config_id` its records carry) records without a
    ``config_id``, of a method not in it, or made with another configuration; with
    ``plan``, records of an episode the run did not plan.
    """
    path = Path(path)
    out = EpisodesFile(path)
    if not path.exists():
        return out
    data = path.read_bytes()
    seen: set[tuple] = set()
    pos = 0
    lineno = 0
    while pos < len(data):
        lineno += 1
        nl = data.find(b"\n", pos)
        end = len(data) if nl < 0 else nl + 1
        chunk = data[pos:end]
        pos = end
        if nl < 0:
            out.skipped.setdefault(TORN, []).append(lineno)
            out.torn_end = True
            break
        out.good_end = end
        if not chunk.strip():
            continue
        try:
            d = json.loads(chunk)
        except ValueError:  # UnicodeDecodeError included
            out.skipped.setdefault(NOT_JSON, []).append(lineno)
            continue
        why = check_record(d)
        if why is not None:
            out.skipped.setdefault(f"record(s) with {why}" if why.startswith("no ") else f"record(s) where {why}",
                                   []).append(lineno)
            continue
        if config_ids:
            if CONFIG_FIELD not in d:
                out.skipped.setdefault(NO_ID, []).append(lineno)
                continue
            if d[CONFIG_FIELD] != config_ids.get(d["method"], d[CONFIG_FIELD]):
                out.skipped.setdefault(FOREIGN, []).append(lineno)
                continue
        if plan is not None and plan.why_not(d) is not None:
            out.skipped.setdefault(NOT_PLANNED, []).append(lineno)
            continue
        key = record_key(d)
        if key in seen:
            out.skipped.setdefault(DUPLICATE, []).append(lineno)
            continue
        seen.add(key)
        out.records.append(d)
    return out


def read_jsonl(path: Path, repair: bool = False) -> tuple[list[dict], int]:
    """Parse ``episodes.jsonl``; return (records, skipped lines) (:func:`read_episodes`).

    With ``repair`` a torn last line is cut off; any other skipped line is moved out of the
    file into ``episodes.jsonl.removed`` (kept for inspection, never read back).
    """
    ef = read_episodes(path)
    if repair:
        repair_episodes(ef)
    return ef.records, ef.n_skipped


def repair_episodes(ef: EpisodesFile) -> None:
    """Make the file hold exactly ``ef.records``: cut a torn end; rewrite it (atomically)
    when lines inside were skipped, appending those lines to ``<file>.removed``."""
    path = ef.path
    if not ef.n_skipped:
        return
    if ef.n_skipped == ef.count(TORN):
        with open(path, "r+b") as f:
            f.truncate(ef.good_end)
        return
    data = path.read_bytes().split(b"\n")
    bad = sorted(n for reason, lines in ef.skipped.items() if reason != TORN for n in lines)
    with open(path.with_name(path.name + ".removed"), "ab") as f:
        f.write(b"".join(data[n - 1] + b"\n" for n in bad))
    with atomic_write(path) as tmp:
        tmp.write_bytes(b"".join((json.dumps(r, separators=(",", ":")) + "\n").encode() for r in ef.records))


class JsonlWriter:
    """Appends one complete line per ``write`` with a single ``os.write`` (O_APPEND).

    A write that fails part-way (a full disk) is cut back off the file, so that it never
    ends in a torn line, and raised as a one-line :class:`ResultsError`.
    """

    def __init__(self, path: Path, fsync_every: float = 2.0) -> None:
        self.path = Path(path)
        try:
            self.fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        except OSError as exc:
            raise ResultsError(f"cannot write {self.path}: {exc.strerror}") from None
        self.fsync_every = fsync_every
        self._last_sync = time.monotonic()

    def write(self, line: str) -> None:
        data = (line + "\n").encode()
        size = os.fstat(self.fd).st_size
        try:
            n = os.write(self.fd, data)
            while n < len(data):  # short write (rare): finish the line
                n += os.write(self.fd, data[n:])
            now = time.monotonic()
            if now - self._last_sync >= self.fsync_every:
                os.fsync(self.fd)
                self._last_sync = now
        except OSError as exc:
            try:
                os.ftruncate(self.fd, size)
            except OSError:
                pass
            raise ResultsError(f"cannot write {self.path}: {exc.strerror}; the episodes before this "
                               "one are saved, free space (or fix the folder) and rerun with --resume") from None

    def close(self) -> None:
        if self.fd >= 0:
            try:
                os.fsync(self.fd)
            except OSError:
                pass
            finally:
                os.close(self.fd)
                self.fd = -1


_FAST_FIELDS, _FAST_OK = None, None  # the record's field names; whether the fast path is exact


def _record_dict(record) -> dict:
    """``record.to_json()`` without ``dataclasses.asdict``'s deep copy (≈10× faster), its
    ``OPTIONAL`` fields left out when None. Used only after checking, once per process,
    that it gives exactly ``to_json()``'s dict for a real record; otherwise ``to_json()``."""
    global _FAST_FIELDS, _FAST_OK
    if _FAST_OK is False:
        return record.to_json()
    if _FAST_FIELDS is None:
        import dataclasses

        _FAST_FIELDS = tuple(f.name for f in dataclasses.fields(record))
    d = {k: getattr(record, k) for k in _FAST_FIELDS}
    for k in getattr(record, "OPTIONAL", ()):
        if d[k] is None:
            del d[k]
    d["path_length"] = record.path_length
    if _FAST_OK is None:
        ref = record.to_json()
        _FAST_OK = list(ref.items()) == list(d.items())
        return ref
    return d


def record_line(record) -> str:
    """The JSONL line of one EpisodeRecord: ``to_json()`` as compact JSON (deterministic:
    no timing, fixed key order)."""
    return json.dumps(_record_dict(record), separators=(",", ":"), default=json_default)


def write_json_atomic(path: Path, obj: dict) -> None:
    with atomic_write(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, default=json_default) + "\n")


def _os_reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def check_writable(out: Path) -> None:
    """Refuse, before any work, an ``out`` that cannot be written: a file, under a file, or
    a folder (or an existing results file in it) without write permission."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ResultsError(f"--out {out} exists and is not a directory")
    for parent in out.parents:  # the first existing ancestor must be a writable folder
        if parent.exists():
            if not parent.is_dir():
                raise ResultsError(f"--out {out} cannot be created: {parent} is a file, not a folder")
            break
    try:
        check_output(out, folder=True)  # a real probe file: permission bits miss /sys, read-only mounts
    except AvskitError as exc:
        raise ResultsError(f"--out {out} is not writable: {exc}") from None
    for name in (EPISODES_FILE, RUN_FILE):
        if (out / name).exists() and not os.access(out / name, os.W_OK):
            raise ResultsError(f"--out {out} is not writable (no write permission on {out / name})")


def prepare_output(out: Path, resume: bool, overwrite: bool, check_only: bool = False) -> None:
    """Refuse to clobber an existing result unless ``resume`` or ``overwrite``; with
    ``overwrite`` remove our files (only those, never the directory). ``check_only``
    refuses without changing anything (and checks that ``out`` is writable)."""
    out = Path(out)
    if resume and overwrite:  # before: resume won without a word
        raise ResultsError(f"--resume and --overwrite cannot be used together (continue or replace {out}?)")
    check_writable(out)
    ep = out / EPISODES_FILE
    existing = ep.exists() and ep.stat().st_size > 0  # a run.json alone holds no results
    if existing and not resume and not overwrite:
        raise ResultsError(f"{out} already holds results; use --resume to continue them or "
                           "--overwrite to replace them")
    if check_only:
        return
    remove_stale_temps(out, (*OUTPUT_FILES, SUBMISSION_GLOB))  # of a killed atomic write; we hold the lock
    if existing and overwrite and not resume:
        for f in [out / name for name in OUTPUT_FILES] + list(out.glob(SUBMISSION_GLOB)):  # one per method
            f.unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)


# --------------------------------------------------------------------------- run.json
def load_run_info(out: Path) -> tuple[dict, str | None]:
    """``(run.json content, None)``, or ``({}, why it cannot be used)``; ``({}, None)`` if absent.

    A usable run.json is a JSON object whose ``config`` (if present) is an object and whose
    ``runs`` (if present) is a list of objects.
    """
    p = Path(out) / RUN_FILE
    if not p.exists():
        return {}, None
    try:
        info = json.loads(p.read_bytes())
    except ValueError as exc:  # truncated, garbled, binary
        return {}, f"{p} is not valid JSON ({str(exc).split(':')[0]})"
    except OSError as exc:
        return {}, f"{p} cannot be read ({_os_reason(exc)})"
    if not isinstance(info, dict):
        return {}, f"{p} is not a JSON object"
    for key in ("config", "plan", "config_ids"):  # a list or a number there was a traceback later
        if not isinstance(info.get(key, {}), dict):
            return {}, f"{p}: {key!r} is not an object"
    runs = info.get("runs", [])
    if not isinstance(runs, list) or not all(isinstance(r, dict) for r in runs):
        return {}, f"{p}: 'runs' is not a list of objects"
    return info, None


# --------------------------------------------------------------------------- one writer
LOCK_FILE = ".avskit.lock"
#: who holds the lock (pid, host, start time, command), for the second writer's message
HOLDER_FILE = ".avskit.lock.holder"


@contextmanager
def writer_lock(out: Path, command: list[str] | None = None, what: str = "avskit eval") -> Iterator[bool]:
    """Hold the exclusive writer lock of results folder ``out`` (created if needed).

    Yields whether this call created ``out``. A second writer fails at once with a
    :class:`ResultsError` naming the holder. The lock is an OS file lock (``filelock``), so
    a killed holder releases it; on a network file system without ``flock`` support two
    writers are not excluded. Readers (``avskit report``) take no lock. ``what`` names the
    command in the second writer's message (``avskit detectors export`` uses it too). The
    lock file is removed while still held, so a finished writer leaves none behind.
    """
    from filelock import FileLock, Timeout

    out = Path(out)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        lock = FileLock(str(out / LOCK_FILE), timeout=0)
        lock.acquire()
    except Timeout:
        try:
            holder = json.loads((out / HOLDER_FILE).read_text())
            who = (f"pid {holder.get('pid')} on {holder.get('host')}, started {holder.get('started_utc')}: "
                   f"{' '.join(holder.get('command') or [])}")
        except (OSError, ValueError, AttributeError):
            who = "holder unknown"
        raise ResultsError(f"{out} is being written by another {what} ({who}); wait for it to finish "
                           "or use another --out") from None
    except OSError as exc:
        if created:
            try:
                out.rmdir()
            except OSError:
                pass
        raise ResultsError(f"cannot write to --out {out}: {_os_reason(exc)}") from None
    try:
        try:
            (out / HOLDER_FILE).write_text(json.dumps({
                "pid": os.getpid(), "host": socket.gethostname(),
                "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                "command": command if command is not None else sys.argv}))
        except OSError as exc:
            raise ResultsError(f"cannot write to --out {out}: {_os_reason(exc)}") from None
        yield created
    finally:
        (out / HOLDER_FILE).unlink(missing_ok=True)
        # removed while held: a finished folder has no lock file (filelock retries an unlinked one)
        with suppress(OSError):
            (out / LOCK_FILE).unlink(missing_ok=True)
        lock.release()
