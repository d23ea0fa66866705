"""``avskit eval``: the benchmark protocol (methods × scenes × every target and AVDB start),
a thin layer over :mod:`avskit.evaluation`; the tables, submissions and figures at its end
are :mod:`avskit.cli.report`'s.

Importing this module is cheap: the heavy modules are imported inside the command.
"""
from __future__ import annotations

import sys
from pathlib import Path
from typing import List, Optional

import typer

from avskit.episode.plan import collect_options
from avskit.cli.common import OPT_HELP, SLOT_OPT_HELP, format_duration, plural, MAP_HELP, MAP_OPT_HELP
from avskit.cli.report import report_after_interrupt, write_report
from avskit.errors import ExitCode

DEFAULT_METHODS = "pomp,pomp-be,pomp-pd,pomp-be-pd,random"
#: ``--scenes``' help: the scene names and groups
SCENES_HELP = ("Comma list of scenes and groups. A name is one scene, as in avskit search: easy, medium, hard, "
               "hard-3 (quick synthetic scenes), syn_easy_1 ... (the benchmark scenes), syn_easy_1-7 ... (a "
               "benchmark scene's settings with generator seed 7: tuning scenes), Home_005_2 ... (AVD scans, need "
               "--dataset-root). Groups: benchmark (all 8 benchmark scenes), benchmark:easy|medium|hard (those of "
               "one difficulty).")


def register(app: typer.Typer) -> None:
    """Add ``eval`` to the main app."""

    @app.command("eval", short_help="Benchmark methods on scenes (every target and start).")
    def eval_cmd(
        out: Path = typer.Option(..., "--out", help="Output directory (episodes.jsonl, run.json, summary.md/.csv)."),
        scenes: str = typer.Option("benchmark", "--scenes", help=SCENES_HELP),
        methods: str = typer.Option(DEFAULT_METHODS, "--methods",
                                    help="Comma list of presets (pomp, pomp-be, pomp-pd, pomp-be-pd, random, pomp-da-pd, avskit-pd, frontier, pomp-be-pd-literal) or "
                                         "mixes belief+termination+docking[+planner]."),
        detector: str = typer.Option("gt", "--detector", help="Detector for every method (gt, sim, ...)."),
        opt: List[str] = typer.Option([], "--opt", "-o",
                                      help=OPT_HELP + " Applied to the methods whose component has the option."),
        planner_opt: List[str] = typer.Option([], "--planner-opt", help=SLOT_OPT_HELP.format(slot="planner")),
        belief_opt: List[str] = typer.Option([], "--belief-opt", help=SLOT_OPT_HELP.format(slot="belief")),
        termination_opt: List[str] = typer.Option([], "--termination-opt", help=SLOT_OPT_HELP.format(slot="termination")),
        docking_opt: List[str] = typer.Option([], "--docking-opt", help=SLOT_OPT_HELP.format(slot="docking")),
        detector_opt: List[str] = typer.Option([], "--detector-opt", help=SLOT_OPT_HELP.format(slot="detector")),
        sims: Optional[int] = typer.Option(None, "--sims", help="POMCP simulations per move (planner n_sims; "
                                                                 "default: the planner's, 2^10)."),
        max_episodes: Optional[int] = typer.Option(None, "--max-episodes", min=1,
                                                   help="At most N (target, start) episodes per scene, drawn "
                                                        "deterministically from the seed."),
        max_moves: int = typer.Option(200, "--max-moves", min=1, max=1_000_000, help="Move limit per episode (AVD protocol: 200)."),
        seed: int = typer.Option(0, "--seed", min=-(2**63), max=2**63 - 1, help="Global seed; each episode's seed derives from it."),
        workers: Optional[int] = typer.Option(None, "--workers", "-j", min=1,
                                              help="Worker processes (default: all cores; 1 = in this process)."),
        ray: Optional[str] = typer.Option(None, "--ray", metavar="ADDRESS",
                                          help="Run on Ray: a cluster address, auto, or local (start one here). "
                                               "Needs the ray extra."),
        resume: bool = typer.Option(False, "--resume", help="Skip episodes already in OUT/episodes.jsonl."),
        overwrite: bool = typer.Option(False, "--overwrite", help="Replace existing results in OUT."),
        plots: bool = typer.Option(False, "--plots", help="Also write the figures (SR/SPL by path length, errors)."),
        dataset_root: Optional[Path] = typer.Option(None, "--dataset-root", help="AVD dataset root (real scans)."),
        plugin: List[str] = typer.Option([], "--plugin",
                                         help="Extra plugin module to load (importable name; repeatable), "
                                              "registered here and in every worker."),
        progress: bool = typer.Option(True, "--progress/--no-progress",
                                      help="Progress bar on stderr (only when it is a terminal)."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
        map_mode: str = typer.Option("known", "--map", help=MAP_HELP),
        map_opt: List[str] = typer.Option([], "--map-opt", help=MAP_OPT_HELP),
        policy: List[str] = typer.Option([], "--policy", metavar="[LABEL=]MODULE:FACTORY",
                                         help="Also evaluate a policy written against the avskit.gym env, as one "
                                              "more row (MODULE may be a FILE.py; repeatable; --methods '' for "
                                              "policies only). Needs the gym extra."),
    ) -> None:
        """Evaluate methods on scenes with the AVDB protocol (every target × its start poses)."""
        from avskit.evaluation import EvalConfig, resolve_scene_names

        root = str(dataset_root) if dataset_root else None
        slot_opts, _ = collect_options(opt, {"planner": planner_opt, "belief": belief_opt,
                                             "termination": termination_opt, "docking": docking_opt,
                                             "detector": detector_opt},
                                       {"--sims": ("planner", "n_sims", sims)} if sims is not None else {})
        config = EvalConfig(
            scenes=resolve_scene_names(scenes, root),
            methods=[m.strip() for m in methods.split(",") if m.strip()],
            detector=detector, detector_options=slot_opts.pop("detector", {}), component_options=slot_opts,
            sims=sims, seed=seed, max_moves=max_moves, max_episodes=max_episodes,
            dataset_root=root, plugins=tuple(plugin), policies=tuple(policy), map=map_mode, map_options=tuple(map_opt))
        result = run_and_explain(config, out, workers=workers, ray_address=ray, resume=resume,
                                 overwrite=overwrite, progress=progress)
        try:  # from here on every episode is saved: a Ctrl-C still gets the summary
            typer.echo(f"done: {result.done} {plural(result.done, 'episode')} in {format_duration(result.run_s)} "
                       f"({result.episodes_per_s:.2f} episodes/s); wall time {format_duration(result.wall_s)} "
                       f"including {format_duration(result.setup_s)} setup (scenes, components)"
                       + (f"; {result.skipped} were already done" if result.skipped else ""), err=True)
            write_report(out, plots, as_json, result.records)
        except KeyboardInterrupt:
            report_after_interrupt(out)
            typer.echo(f"interrupted while writing the report; all episodes are saved in {out}"
                       + ("; summary written (avskit report rebuilds the figures)"
                          if (out / "summary.md").exists() else ""), err=True)
            raise typer.Exit(130)


def run_and_explain(config, out: Path, **kwargs):
    """:func:`avskit.evaluation.run_eval`; how a run that did not finish ended, as one line
    (plus the worker's traceback for a bug) and the exit code."""
    from avskit.evaluation import EpisodeFailed, EvalInterrupted, WorkerCrashed, load_run_info, run_eval

    saved = "the episodes finished before it are saved (--resume continues)"
    try:
        return run_eval(config, out, command=["avskit"] + sys.argv[1:], **kwargs)
    except EvalInterrupted as exc:  # the summary of what is on disk, then one line
        report_after_interrupt(out)
        typer.echo(str(exc) + ("; summary written" if (out / "summary.md").exists() else ""), err=True)
        raise typer.Exit(130)
    except WorkerCrashed as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(int(ExitCode.INTERNAL))
    except EpisodeFailed as exc:
        if exc.worker_traceback.startswith("ComponentError:"):  # checked at the boundary: one line, exit 4
            typer.echo(f"error: {exc}; {saved}", err=True)
            raise typer.Exit(int(ExitCode.COMPONENT))
        typer.echo(exc.worker_traceback.rstrip(), err=True)  # a bug: its traceback, then exit 3
        typer.echo(f"error: {exc}; {saved}", err=True)
        raise typer.Exit(int(ExitCode.INTERNAL))
    except KeyboardInterrupt:  # outside run_eval's own handling (e.g. while it releases its lock)
        report_after_interrupt(out)
        runs = load_run_info(out)[0].get("runs") or [{}]
        finished = runs[-1].get("status") == "finished"
        typer.echo((f"interrupted after the last episode: all episodes are saved in {out}" if finished
                    else f"interrupted; rerun with --resume to finish {out}")
                   + ("; summary written" if (out / "summary.md").exists() else ""), err=True)
        raise typer.Exit(130)
