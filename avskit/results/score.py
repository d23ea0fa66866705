"""Score an AVDB submission with the benchmark scorer's rules, plus avskit's SPL.

The rules are listed in :mod:`avskit.formats.avdb`'s docstring.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

from avskit.formats.avdb import AVDBScene, SubmissionError, replay
from avskit.results.metrics import macro_average, summarise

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
    :func:`avskit.results.metrics.summarise` computes them for ``summary.md``."""
    return summarise({"success": p.success, "path_length": p.length, "shortest_path_length": p.nearest,
                      "error_type": None} for p in paths)


def closest_ratio(paths: list[PathScore]) -> float:
    """The scorer's third figure with ``closest_dests=True``: mean L1 / len(path) over successes."""
    r = [p.closest / p.length if p.length else 1.0 for p in paths if p.success]
    return sum(r) / len(r) if r else math.nan


def score_table(report: ScoreReport) -> list[dict]:
    """One row per scene, then ``Average`` (mean over scenes, summary.md's convention) and
    ``All (pooled)`` (the official scorer's figures)."""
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
