"""``avskit score PATHS.json``: score an AVDB submission (any system's) with the benchmark
scorer's rules, and avskit's SPL (:mod:`avskit.formats.avdb`)."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Optional

import typer

from avskit.results.metrics import format_mean_se


def register(app: typer.Typer) -> None:
    """Add ``score`` to the main app."""

    @app.command("score", short_help="Score an AVDB submission (SR, APL, SPL).")
    def score_cmd(
        paths: Path = typer.Argument(..., metavar="SUBMISSION.json", help="Submission JSON: {scene: {target id: {start image: [action ids]}}}."),
        dataset_root: Optional[Path] = typer.Option(None, "--dataset-root",
                                                    help="Dataset root holding the scene folders (annotations.json, "
                                                         "AVDB/). Without it, scene names are avskit's built-in scenes."),
        scenes: Optional[str] = typer.Option(None, "--scenes", help="Comma list of scenes to score (default: every "
                                                                     "scene of the submission)."),
        partial: bool = typer.Option(False, "--partial", help="Score only the submitted (target, start) pairs instead "
                                                              "of failing on a missing one."),
        as_json: bool = typer.Option(False, "--json", help="Print the rows as JSON on stdout."),
    ) -> None:
        """Replay each path over annotations.json; success = it ends in a destination image.

        SR over all benchmark (target, start) pairs, APL over successes, the AVDB scorer's
        mean shortest/length over successes (nearest and closest destination) and avskit's
        SPL; per scene, the mean over scenes and pooled (the official scorer's figures).
        """
        from avskit.evaluation.submissions import load_scenes_for_scoring
        from avskit.formats.avdb import load_submission
        from avskit.results.score import score_submission, score_table

        sub = load_submission(paths)
        names = [s.strip() for s in scenes.split(",") if s.strip()] if scenes else list(sub)
        report = score_submission(sub, load_scenes_for_scoring(names, dataset_root), partial=partial)
        rows = score_table(report)
        if report.ignored:
            typer.echo(f"note: {report.ignored} path(s) start from images the benchmark does not evaluate "
                       "(not in AVDB/shortest_path_lengths.json): ignored, as the official scorer does", err=True)
        if report.missing:
            n = sum(len(v) for v in report.missing.values())
            typer.echo(f"note: --partial: {n} benchmark start(s) of {len(report.missing)} target(s) have no path "
                       "and are not counted", err=True)
        if as_json:
            clean = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in rows]
            sys.stdout.write(json.dumps({"rows": clean, "ignored": report.ignored,
                                         "missing": sum(len(v) for v in report.missing.values())}) + "\n")
            return
        from rich.console import Console
        from rich.table import Table

        t = Table(title=f"AVDB scoring of {paths.name}")
        for col in ("scene", "N", "SR", "APL", "SPL (avskit)", "L/len nearest", "L/len closest"):
            t.add_column(col, justify="left" if col == "scene" else "right")
        for r in rows:
            t.add_row(r["scene"], str(r["n"]), format_mean_se(r["sr"], r["sr_se"], 3), format_mean_se(r["apl"], r["apl_se"], 2),
                      format_mean_se(r["spl"], r["spl_se"], 3), format_mean_se(r["avdb_nearest"], digits=3), format_mean_se(r["avdb_closest"], digits=3),
                      end_section=r["scene"] == "Average")
        Console(width=120).print(t)
        p = rows[-1]
        typer.echo(f"official scorer (pooled): success rate {p['sr']:.4f}, average path length {p['apl']:.4f}, "
                   f"mean shortest/length {p['avdb_nearest']:.4f} (closest: {p['avdb_closest']:.4f})")
