"""The AVDB benchmark's submission format, both ways: write avskit's episodes as one, and
score one from any system with the benchmark scorer's rules (plus avskit's SPL).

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
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Mapping

from .errors import AvskitError, DatasetError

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


def _read_json(path: Path):
    from .fileio import read_json

    return read_json(path, "AVD file")


def read_avdb_scene(scene_dir: str | Path) -> AVDBScene:
    """The files the official scorer reads: ``annotations.json`` and ``AVDB/destination_images.json``,
    ``AVDB/shortest_path_lengths.json``; DatasetError naming a missing or malformed one."""
    d = Path(scene_dir)
    ann = _read_json(d / "annotations.json")
    dest = _read_json(d / "AVDB" / "destination_images.json")
    spl = _read_json(d / "AVDB" / "shortest_path_lengths.json")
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


# --------------------------------------------------------------------------- scoring
@dataclass(frozen=True)
class PathScore:
    """One evaluated (scene, target, start) pair."""

    scene: str
    target: str
    start: str
    success: bool
    length: int
    nearest: int  # L0: shortest path to the nearest destination
    closest: int  # L1: the scorer's second figure
    final: str


@dataclass
class ScoreReport:
    """Every scored pair, and what was left out."""

    paths: list[PathScore]
    ignored: int = 0  # paths from starts the benchmark does not list
    missing: dict = field(default_factory=dict)  # (scene, target) → missing starts (partial only)


def load_submission(path: str | Path) -> dict:
    """A submission file, checked for its shape; SubmissionError naming the file otherwise."""
    from .fileio import read_json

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


def score_submission(submission: Mapping, scenes: Mapping[str, AVDBScene], *, partial: bool = False) -> ScoreReport:
    """Replay every evaluated pair of ``scenes`` (module docstring); SubmissionError when the
    submission names an unknown target or image, or (unless ``partial``) lacks a pair."""
    report = ScoreReport([])
    for sname, sc in scenes.items():
        if sname not in submission:
            raise SubmissionError(f"the submission has no paths for scene {sname!r} "
                                  f"(it has: {', '.join(sorted(submission))})")
        sub = submission[sname]
        for tid, starts in sub.items():
            if str(tid) not in sc.destinations or str(tid) not in sc.shortest:
                raise SubmissionError(f"scene {sname!r}: target {tid} is not a benchmark target of the scene "
                                      f"(AVDB/destination_images.json has {', '.join(sorted(sc.destinations, key=_num))})")
            for start in starts:
                if start not in sc.pointers:
                    raise SubmissionError(f"scene {sname!r}, target {tid}: start {start!r} is not an image of the "
                                          "scene (annotations.json)")
        for tid in sorted(sc.shortest, key=_num):
            evaluated = sc.shortest[tid]
            given = sub.get(tid, {})
            lacking = [s for s in evaluated if s not in given]
            if lacking and not partial:
                raise SubmissionError(f"scene {sname!r}, target {tid}: no path for {len(lacking)} of the "
                                      f"{len(evaluated)} benchmark starts (first: {lacking[0]}); score the submitted "
                                      "starts only with --partial")
            if lacking:
                report.missing[(sname, tid)] = lacking
            report.ignored += sum(1 for s in given if s not in evaluated)
            for start, (l0, l1) in evaluated.items():
                if start not in given:
                    continue
                acts = given[start]
                final = replay(sc, start, acts)
                report.paths.append(PathScore(sname, tid, start, final in sc.destinations[tid], len(acts),
                                              l0, l1, final))
    return report


def _num(t: str):
    return (0, int(t), "") if str(t).isdigit() else (1, 0, str(t))


def summary(paths: list[PathScore]):
    """SR / APL / SPL (with standard errors) and the scorer's nearest-destination ratio, as
    :func:`avskit.metrics.summarise` computes them for ``summary.md``."""
    from .metrics import summarise

    return summarise({"success": p.success, "path_length": p.length, "shortest_path_length": p.nearest,
                      "error_type": None} for p in paths)


def closest_ratio(paths: list[PathScore]) -> float:
    """The scorer's third figure with ``closest_dests=True``: mean L1 / len(path) over successes."""
    r = [p.closest / p.length if p.length else 1.0 for p in paths if p.success]
    return sum(r) / len(r) if r else math.nan


def score_table(report: ScoreReport) -> list[dict]:
    """One row per scene, then ``Average`` (mean over scenes, summary.md's convention) and
    ``All (pooled)`` (the official scorer's figures)."""
    from .metrics import macro_average

    rows = []
    per = {}
    for sname in dict.fromkeys(p.scene for p in report.paths):
        ps = [p for p in report.paths if p.scene == sname]
        per[sname] = summary(ps)
        rows.append(_row(sname, per[sname], ps))
    if len(per) > 1:
        avg = macro_average(list(per.values()))
        rows.append(_row("Average", avg, None))
    rows.append(_row("All (pooled)", summary(report.paths), report.paths))
    return rows


def _row(name: str, s, paths) -> dict:
    return {"scene": name, "n": s.n, "sr": s.sr, "sr_se": s.sr_se, "apl": s.apl, "apl_se": s.apl_se,
            "spl": s.spl, "spl_se": s.spl_se, "avdb_nearest": s.avdb_spl,
            "avdb_closest": closest_ratio(paths) if paths is not None else math.nan}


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
    from .fileio import atomic_write

    written = []
    for method, sub in submission_from_records(records, names_of).items():
        path = submission_path(out_dir, method)
        with atomic_write(path) as tmp:
            tmp.write_text(json.dumps(sub, sort_keys=True) + "\n", encoding="utf-8")
        written.append(path)
    return written


def write_results_submissions(out_dir: str | Path, records: list[Mapping], run_info: Mapping | None = None) -> list[Path]:
    """The ``submission_<method>.json`` files of an eval results folder (``avskit eval`` /
    ``avskit report``): scene image names from the run's dataset root (``run.json``) or the
    built-in scenes. Submission files of methods no longer in ``records`` are removed, so the
    folder never mixes runs."""
    root = ((run_info or {}).get("config") or {}).get("dataset_root")
    written = write_submissions(out_dir, records, scene_image_names(root))
    for old in Path(out_dir).glob(f"{SUBMISSION_PREFIX}*.json"):
        if old not in written:
            old.unlink(missing_ok=True)
    return written


def scene_image_names(dataset_root: str | Path | None = None) -> Callable[[str], list[str]]:
    """``names_of(scene)`` for :func:`write_submissions`: a folder under ``dataset_root`` gives
    its sorted ``annotations.json`` keys (the AVD loader's pose order, read without building
    the scene), any other name the loaded scene's ``image_names``."""
    def names_of(scene: str) -> list[str]:
        if dataset_root is not None:
            ann = Path(dataset_root) / scene / "annotations.json"
            if ann.exists():
                data = _read_json(ann)
                if not isinstance(data, dict):
                    raise DatasetError(f"{ann}: expected an object keyed by image name")
                return sorted(data)
        from .api import load_scene

        return image_names(load_scene(scene, None))
    return names_of


def load_scenes_for_scoring(names: Iterable[str], dataset_root: str | Path | None) -> dict[str, AVDBScene]:
    """Scorer views of the named scenes: folders under ``dataset_root`` read as the official
    scorer reads them; other names (built-in scenes) loaded and converted."""
    out = {}
    for nm in names:
        d = Path(dataset_root) / nm if dataset_root is not None else None
        if d is not None and (d / "annotations.json").exists():
            out[nm] = read_avdb_scene(d)
            continue
        from .api import load_scene

        try:
            scene = load_scene(nm, None)
        except AvskitError as exc:
            where = f"under {dataset_root}" if dataset_root is not None else "(AVD scenes need --dataset-root)"
            raise SubmissionError(f"scene {nm!r} of the submission is not a scene folder {where} "
                                  f"nor a built-in scene: {exc}") from None
        out[nm] = avdb_scene_from(scene)
    return out


__all__ = ["ACTION_IDS", "AVDBScene", "PathScore", "ScoreReport", "SubmissionError", "read_avdb_scene",
           "avdb_scene_from", "replay", "load_submission", "score_submission", "summary", "closest_ratio",
           "score_table", "submission_from_records", "write_submissions", "submission_path",
           "scene_image_names", "load_scenes_for_scoring", "image_names", "write_results_submissions"]
