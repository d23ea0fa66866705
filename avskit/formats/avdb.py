"""The AVDB benchmark's files: a scene's scorer view (pointers, destinations, shortest
paths) and the submission format, read and written. Scoring with the benchmark scorer's
rules (plus avskit's SPL) is :mod:`avskit.results.score`.

**Submission** (the input of ``AOS_eval.py`` in ``ammirato/AVDB_evaluation``)::

    {"<scene>": {"<target id>": {"<start image name>": [action id, ...]}}}

with action ids 0 forward, 1 backward, 2 rotate_cw, 3 rotate_ccw — avskit's own action
indices (:data:`avskit.scene.ACTIONS`), so an episode's ``actions`` are its path.

**Scoring rules** (the official scorer's, rewritten from its description):

* a path is replayed from its start over ``annotations.json``'s movement pointers; an
  impossible move (``""``) stays put;
* success iff the final image is one of ``AVDB/destination_images.json[id]`` (passing
  through a destination and leaving is a failure);
* the evaluated (target, start) pairs are the inner keys of
  ``AVDB/shortest_path_lengths.json``; SR is over all of them, pooled over scenes;
* APL = mean ``len(path)`` over successes;
* the scorer's third figure = mean ``L / len(path)`` over successes, with ``L`` the first
  entry of ``shortest_path_lengths`` (path to the nearest destination, the default) or the
  second (``closest=True``); 1 for a successful empty path (the official code divides by zero);
* and avskit's SPL (the paper's): (1/N) Σ S·l/max(p, l) over all pairs, l the first entry.

Where avskit and the scorer differ: an avskit episode whose last move was impossible is a
failure (``other``), while a replay just stays put — such an episode ending on a
destination would count as a success here. avskit's planners make legal moves, so this
does not arise in ``avskit eval`` output.

A submission must have a path for every evaluated pair of the scenes it is scored on
(the official scorer crashes otherwise); ``partial=True`` scores only the submitted pairs
(e.g. a run with ``--max-episodes``). Paths from starts the benchmark does not list are
ignored, as the official scorer does, and counted.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Mapping

from avskit.errors import AvskitError, DatasetError
from avskit.runtime.fileio import read_json

#: the AVDB scorer's action ids (== avskit's action indices)
ACTION_IDS: dict[int, str] = {0: "forward", 1: "backward", 2: "rotate_cw", 3: "rotate_ccw"}
SUBMISSION_PREFIX = "submission_"


class SubmissionError(AvskitError):
    """A submission file that is malformed or does not fit the scenes it is scored on."""


@dataclass(frozen=True)
class AVDBScene:
    """What the scorer reads of one scene: pointers, destinations, shortest path lengths."""

    name: str
    pointers: Mapping[str, Mapping[str, str]]  # image → move → image or ""
    destinations: Mapping[str, frozenset]  # target id (str) → destination image names
    shortest: Mapping[str, Mapping[str, tuple[int, int]]]  # target id → start image → (L0, L1)


def read_avd_json(path: Path):
    """An AVD JSON file, or a DatasetError naming it."""
    return read_json(path, "AVD file")


def read_avdb_scene(scene_dir: str | Path) -> AVDBScene:
    """The files the official scorer reads: ``annotations.json`` and ``AVDB/destination_images.json``,
    ``AVDB/shortest_path_lengths.json``; DatasetError naming a missing or malformed one."""
    d = Path(scene_dir)
    ann = read_avd_json(d / "annotations.json")
    dest = read_avd_json(d / "AVDB" / "destination_images.json")
    spl = read_avd_json(d / "AVDB" / "shortest_path_lengths.json")
    try:
        pointers = {img: {m: str(rec.get(m) or "") for m in ACTION_IDS.values()} for img, rec in ann.items()}
        destinations = {str(t): frozenset(v) for t, v in dest.items()}
        shortest = {str(t): {s: (int(v[0]), int(v[1] if len(v) > 1 else v[0])) for s, v in starts.items()}
                    for t, starts in spl.items()}
    except (AttributeError, TypeError, ValueError, IndexError, KeyError):
        raise DatasetError(f"scene {d.name!r}: annotations.json or AVDB/*.json does not have the AVD schema") from None
    return AVDBScene(d.name, pointers, destinations, shortest)


def avdb_scene_from(scene) -> AVDBScene:
    """The same view of an in-memory :class:`avskit.scene.Scene` (e.g. a built-in synthetic
    scene): pointers from ``next_pose``, destinations and starts from its targets, L0 = L1 =
    the shortest path to the nearest destination (what the AVD writer stores)."""
    names = image_names(scene)
    col = {a: i for i, a in enumerate(scene.actions)}
    pointers = {}
    for i, nm in enumerate(names):
        pointers[nm] = {m: (names[int(scene.next_pose[i, col[m]])] if m in col and scene.next_pose[i, col[m]] >= 0
                            else "") for m in ACTION_IDS.values()}
    destinations, shortest = {}, {}
    for tid, t in scene.targets.items():
        destinations[str(tid)] = frozenset(names[int(d)] for d in t.destinations)
        shortest[str(tid)] = {names[int(s)]: (scene.shortest_path_length(t, int(s)),) * 2 for s in t.starts}
    return AVDBScene(scene.name, pointers, destinations, shortest)


def image_names(scene) -> list[str]:
    """A Scene's image names (pose index → name); SubmissionError if it has none."""
    names = getattr(scene, "image_names", None)
    if not names or len(names) != scene.n:
        raise SubmissionError(f"scene {scene.name!r} has no image names: its paths cannot be written for AVDB")
    return list(names)


def replay(scene: AVDBScene, start: str, actions: Iterable[int]) -> str:
    """The image a path ends in: pointers followed from ``start``, an impossible move stays put."""
    cur = start
    for a in actions:
        nxt = scene.pointers[cur][ACTION_IDS[a]]
        if nxt:
            cur = nxt
    return cur


def load_submission(path: str | Path) -> dict:
    """A submission file, checked for its shape; SubmissionError naming the file otherwise."""
    path = Path(path)
    data = read_json(path, "submission file", SubmissionError)
    if not isinstance(data, dict) or not data:
        raise SubmissionError(f"{path}: expected {{scene: {{target id: {{start image: [action ids]}}}}}}")
    for scene, targets in data.items():
        if not isinstance(targets, dict):
            raise SubmissionError(f"{path}: scene {scene!r}: expected {{target id: {{start image: [action ids]}}}}")
        for tid, starts in targets.items():
            if not isinstance(starts, dict):
                raise SubmissionError(f"{path}: scene {scene!r}, target {tid}: expected {{start image: [action ids]}}")
            for start, acts in starts.items():
                if not isinstance(acts, list) or any(type(a) is not int or a not in ACTION_IDS for a in acts):
                    raise SubmissionError(f"{path}: scene {scene!r}, target {tid}, start {start}: the path must be "
                                          "a list of action ids 0 (forward), 1 (backward), 2 (rotate_cw), "
                                          "3 (rotate_ccw)")
    return data


# --------------------------------------------------------------------------- writing
def submission_from_records(records: Iterable[Mapping], names_of: Callable[[str], list[str]]) -> dict[str, dict]:
    """Per method, the submission of its episode records (``scene``, ``target``, ``start``,
    ``actions``); ``names_of(scene)`` gives a scene's image names by pose index."""
    out: dict[str, dict] = {}
    cache: dict[str, list[str]] = {}
    for r in records:
        scene = r["scene"]
        if scene not in cache:
            cache[scene] = names_of(scene)
        names = cache[scene]
        start = int(r["start"])
        if not 0 <= start < len(names):
            raise SubmissionError(f"episode of scene {scene!r} starts at pose {start}, the scene has {len(names)}")
        (out.setdefault(r["method"], {}).setdefault(scene, {}).setdefault(str(r["target"]), {})
         [names[start]]) = [int(a) for a in r["actions"]]
    return out


def submission_path(out_dir: str | Path, method: str) -> Path:
    """``<out_dir>/submission_<method>.json`` (characters other than letters, digits, ``._-`` → ``_``)."""
    return Path(out_dir) / f"{SUBMISSION_PREFIX}{re.sub(r'[^A-Za-z0-9_.-]', '_', method)}.json"


def write_submissions(out_dir: str | Path, records: Iterable[Mapping],
                      names_of: Callable[[str], list[str]]) -> list[Path]:
    """Write one AVDB submission file per method into ``out_dir`` (atomically); returns the paths."""
    from avskit.runtime.fileio import atomic_write

    written = []
    for method, sub in submission_from_records(records, names_of).items():
        path = submission_path(out_dir, method)
        with atomic_write(path) as tmp:
            tmp.write_text(json.dumps(sub, sort_keys=True) + "\n", encoding="utf-8")
        written.append(path)
    return written


__all__ = ["ACTION_IDS", "AVDBScene", "SubmissionError", "read_avdb_scene", "avdb_scene_from", "replay",
           "load_submission", "submission_from_records", "write_submissions", "submission_path", "image_names",
           "read_avd_json"]
