"""``avskit eval``, ``avskit report`` and ``avskit viz`` (thin layers over
:mod:`avskit.evaluation`, :mod:`avskit.results`, :mod:`avskit.plots`, :mod:`avskit.viz`).

Importing this module is cheap: the heavy modules are imported inside the commands.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import List, Optional

import typer

from ..errors import AvskitError, ExitCode

DEFAULT_METHODS = "pomp,pomp-be,pomp-pd,pomp-be-pd,random"


def _fail(exc: AvskitError) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(int(ExitCode.USAGE))


def _slot_options(pairs: List[str]) -> dict:
    """``-o planner.n_sims=256`` → ``{"planner": {"n_sims": "256"}}``."""
    from ..registry import parse_option_pairs

    out: dict = {}
    for k, v in parse_option_pairs(pairs).items():
        slot, _, name = k.partition(".")
        if slot not in ("planner", "belief", "termination", "docking", "detector") or not name:
            raise AvskitError(f"option {k!r} must be SLOT.NAME=VALUE with SLOT one of planner, belief, "
                              "termination, docking, detector")
        out.setdefault(slot, {})[name] = v
    return out


def _fmt_time(s: float) -> str:
    m, sec = divmod(int(round(s)), 60)
    h, m = divmod(m, 60)
    return f"{h}h{m:02d}m{sec:02d}s" if h else (f"{m}m{sec:02d}s" if m else f"{s:.1f}s")


def _print_overall(table, stream=sys.stderr) -> None:
    from ..results import _fmt

    rows = {r.level: r for r in table.rows if r.level in ("overall",)}
    overall = rows.get("overall")
    if overall is None:
        return
    print("Average over scenes:  method  SR  APL  SPL", file=stream)
    for m in table.methods:
        c = overall.cells.get(m)
        if c is not None:
            print(f"  {m:<24} SR {_fmt(c.sr, c.sr_se, 2):<14} APL {_fmt(c.apl, c.apl_se, 1):<14} "
                  f"SPL {_fmt(c.spl, c.spl_se, 2)}", file=stream)


def register(app: typer.Typer) -> None:
    """Add ``eval``, ``report`` and ``viz`` to the main app."""

    @app.command("eval")
    def eval_cmd(
        out: Path = typer.Option(..., "--out", help="Output directory (episodes.jsonl, run.json, summary.md/.csv)."),
        scenes: str = typer.Option("benchmark", "--scenes",
                                   help="Comma list of scenes and groups. A name is one scene, as in avskit search: "
                                        "easy, medium, hard, hard-3 (quick synthetic scenes), syn_easy_1 ... (the "
                                        "benchmark scenes), Home_005_2 ... (AVD scans, need --dataset-root). Groups: "
                                        "benchmark (all 8 benchmark scenes), benchmark:easy|medium|hard (those of one "
                                        "difficulty)."),
        methods: str = typer.Option(DEFAULT_METHODS, "--methods",
                                    help="Comma list of presets (pomp, pomp-be, pomp-pd, pomp-be-pd, random) or "
                                         "mixes belief+termination+docking[+planner]."),
        detector: str = typer.Option("gt", "--detector", help="Detector for every method (gt, sim, ...)."),
        detector_opt: List[str] = typer.Option([], "--detector-opt", help="Detector option NAME=VALUE (repeatable)."),
        opt: List[str] = typer.Option([], "--opt", "-o",
                                      help="Component option SLOT.NAME=VALUE, e.g. -o planner.ucb_c=500 "
                                           "(repeatable; applied to the methods whose component has it)."),
        sims: Optional[int] = typer.Option(None, "--sims", help="POMCP simulations per move (planner n_sims; "
                                                                 "default: the planner's, 2^10)."),
        max_episodes: Optional[int] = typer.Option(None, "--max-episodes", min=1,
                                                   help="At most N (target, start) episodes per scene, drawn "
                                                        "deterministically from the seed."),
        max_moves: int = typer.Option(200, "--max-moves", min=1, help="Move limit per episode (AVD protocol: 200)."),
        seed: int = typer.Option(0, "--seed", help="Global seed; each episode's seed derives from it."),
        workers: Optional[int] = typer.Option(None, "--workers", "-j", min=1,
                                              help="Worker processes (default: all cores; 1 = in this process)."),
        ray: Optional[str] = typer.Option(None, "--ray", metavar="ADDRESS",
                                          help="Run on Ray: a cluster address, auto, or local (start one here). "
                                               "Needs pip install \"avskit[ray]\"."),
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
        policy: List[str] = typer.Option([], "--policy", metavar="[LABEL=]MODULE:FACTORY",
                                         help="Also evaluate a policy written against the avskit.gym env, as one "
                                              "more row (MODULE may be a FILE.py; repeatable; --methods '' for "
                                              "policies only). Needs pip install \"avskit[gym]\"."),
    ) -> None:
        """Evaluate methods on scenes with the AVDB protocol (every target × its start poses)."""
        from ..evaluation import (EpisodeFailed, EvalConfig, EvalInterrupted, WorkerCrashed,
                                  resolve_scene_names, run_eval)
        from ..registry import parse_option_pairs

        try:
            root = str(dataset_root) if dataset_root else None
            slot_opts = _slot_options(opt)
            det_opts = {**slot_opts.pop("detector", {}), **parse_option_pairs(detector_opt)}
            config = EvalConfig(
                scenes=resolve_scene_names(scenes, root),
                methods=[m.strip() for m in methods.split(",") if m.strip()],
                detector=detector, detector_options=det_opts, component_options=slot_opts,
                sims=sims, seed=seed, max_moves=max_moves, max_episodes=max_episodes,
                dataset_root=root, plugins=tuple(plugin), policies=tuple(policy))
            result = run_eval(config, out, workers=workers, ray_address=ray, resume=resume,
                              overwrite=overwrite, progress=progress, command=["avskit"] + sys.argv[1:])
        except EvalInterrupted as exc:  # the summary of what is on disk, then one line
            _report_after_interrupt(out)
            typer.echo(str(exc) + ("; summary written" if (out / "summary.md").exists() else ""), err=True)
            raise typer.Exit(130)
        except WorkerCrashed as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(int(ExitCode.INTERNAL))
        except EpisodeFailed as exc:  # a component bug: its traceback, then exit 3
            if exc.worker_traceback.startswith("ComponentError:"):  # checked at the boundary: one line, exit 4
                typer.echo(f"error: {exc}; the episodes finished before it are saved (--resume continues)", err=True)
                raise typer.Exit(int(ExitCode.COMPONENT))
            typer.echo(exc.worker_traceback.rstrip(), err=True)
            typer.echo(f"error: {exc}; the episodes finished before it are saved (--resume continues)", err=True)
            raise typer.Exit(int(ExitCode.INTERNAL))
        except AvskitError as exc:
            _fail(exc)
            return
        except KeyboardInterrupt:  # outside run_eval's own handling (e.g. while it releases its lock)
            _report_after_interrupt(out)
            from ..evaluation import load_run_info

            runs = load_run_info(out)[0].get("runs") or [{}]
            finished = runs[-1].get("status") == "finished"
            typer.echo((f"interrupted after the last episode: all episodes are saved in {out}" if finished
                        else f"interrupted; rerun with --resume to finish {out}")
                       + ("; summary written" if (out / "summary.md").exists() else ""), err=True)
            raise typer.Exit(130)
        except OSError as exc:  # a full disk or an unwritable folder met outside the results store
            _fail_os(exc)
        try:  # from here on every episode is saved: a Ctrl-C still gets the summary
            typer.echo(f"done: {result.done} episodes in {_fmt_time(result.run_s)} "
                       f"({result.episodes_per_s:.2f} episodes/s); wall time {_fmt_time(result.wall_s)} "
                       f"including {_fmt_time(result.setup_s)} setup (scenes, components)"
                       + (f"; {result.skipped} were already done" if result.skipped else ""), err=True)
            _report(out, plots, as_json, result.records)
        except KeyboardInterrupt:
            _report_after_interrupt(out)
            typer.echo(f"interrupted while writing the report; all episodes are saved in {out}"
                       + ("; summary written (avskit report rebuilds the figures)"
                          if (out / "summary.md").exists() else ""), err=True)
            raise typer.Exit(130)
        except AvskitError as exc:
            _fail(exc)
        except OSError as exc:
            _fail_os(exc)

    @app.command("report")
    def report_cmd(
        outdir: Path = typer.Argument(..., help="An eval output directory (with episodes.jsonl)."),
        plots: bool = typer.Option(True, "--plots/--no-plots", help="Rebuild the figures too."),
        as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON on stdout."),
    ) -> None:
        """Rebuild summary.md / summary.csv (and the figures) from OUTDIR/episodes.jsonl."""
        try:
            if not (outdir / "episodes.jsonl").exists():
                raise AvskitError(f"{outdir} has no episodes.jsonl (run avskit eval --out {outdir} first)")
            _report(outdir, plots, as_json, None)
        except AvskitError as exc:
            _fail(exc)
        except OSError as exc:
            _fail_os(exc)

    @app.command("viz")
    def viz_cmd(
        scene: str = typer.Option(..., "--scene", help="Scene name."),
        target: str = typer.Option(..., "--target", help="Target instance id or name."),
        out: Path = typer.Option(..., "--out", help="Directory for step_NNN.png, episode.gif, episode.json."),
        start: Optional[int] = typer.Option(None, "--start", help="Start pose index (default: the target's "
                                                                  "first AVDB start)."),
        method: str = typer.Option("pomp-be-pd", "--method", help="Preset or mix."),
        detector: str = typer.Option("gt", "--detector"),
        detector_opt: List[str] = typer.Option([], "--detector-opt", help="Detector option NAME=VALUE."),
        opt: List[str] = typer.Option([], "--opt", "-o", help="Component option SLOT.NAME=VALUE."),
        sims: Optional[int] = typer.Option(None, "--sims", help="POMCP simulations per move."),
        seed: int = typer.Option(0, "--seed", help="Global seed (the episode is the one avskit eval --seed runs)."),
        max_moves: int = typer.Option(200, "--max-moves", min=1),
        every: int = typer.Option(1, "--every", min=1, help="Draw every N-th step (the last is always drawn)."),
        gif: bool = typer.Option(True, "--gif/--no-gif", help="Also write episode.gif."),
        fps: float = typer.Option(4.0, "--fps", help="GIF frames per second."),
        dataset_root: Optional[Path] = typer.Option(None, "--dataset-root"),
        plugin: List[str] = typer.Option([], "--plugin", help="Extra plugin module to load."),
    ) -> None:
        """Draw one episode step by step on the floor map (PNG frames + animated GIF)."""
        try:
            from ..api import load_scene
            from ..episode import episode_seed
            from ..evaluation import EvalConfig, _register_plugins, plan_methods
            from ..registry import parse_option_pairs
            from ..fileio import check_output
            from ..viz import visualise_episode

            check_output(out, folder=True)  # before the episode runs
            _register_plugins(plugin)
            slot_opts = _slot_options(opt)
            det_opts = {**slot_opts.pop("detector", {}), **parse_option_pairs(detector_opt)}
            sc = load_scene(scene, str(dataset_root) if dataset_root else None)
            tgt = sc.target(target)
            if start is None:
                if len(tgt.starts) == 0:
                    raise AvskitError(f"target {tgt.name} has no AVDB start pose; give --start")
                start = int(tgt.starts[0])
            plan = plan_methods(EvalConfig(scenes=[scene], methods=[method], detector=detector,
                                           detector_options=det_opts, component_options=slot_opts,
                                           sims=sims, seed=seed))[0]
            es = episode_seed(seed, sc.name, tgt.instance_id, start)
            res = visualise_episode(sc, tgt, start, plan.build(), method=plan.label, seed=es, out=out,
                                    max_moves=max_moves, every=every, gif=gif, fps=fps)
        except AvskitError as exc:
            _fail(exc)
            return
        except OSError as exc:  # --out not writable
            _fail_os(exc)
            return
        r = res.record
        typer.echo(f"{'success' if r.success else 'failure (' + str(r.error_type) + ')'} in {r.path_length} moves "
                   f"(shortest {r.shortest_path_length}); {len(res.frames)} frames in {out}"
                   + (f", {res.gif.name}" if res.gif else ""), err=True)


def _fail_os(exc: OSError) -> None:
    """A file-system error the user can fix (permissions, full disk, a file in the way): one line."""
    import errno

    if exc.errno not in (errno.EACCES, errno.EPERM, errno.ENOSPC, errno.EROFS, errno.ENOTDIR, errno.EEXIST,
                         errno.EISDIR, errno.EDQUOT, errno.ENOENT):
        raise exc
    where = f" {exc.filename}" if exc.filename else ""
    typer.echo(f"error: cannot write{where}: {exc.strerror or exc}", err=True)
    raise typer.Exit(int(ExitCode.USAGE))


def _load_for_report(out: Path, quiet: bool = False) -> tuple[list, dict]:
    """Records of ``out`` (each episode once, only this run's configuration) and run.json;
    says on stderr what was skipped and why, and when run.json is unusable."""
    from ..evaluation import config_ids, load_run_info, read_episodes

    info, problem = load_run_info(out)
    if problem and not quiet:
        typer.echo(f"warning: {problem}; the summary is written without the recorded configuration", err=True)
    ef = read_episodes(out / "episodes.jsonl", config_ids=config_ids(info.get("config") or {}))
    if ef.n_skipped and not quiet:
        typer.echo(f"warning: {ef.describe_skipped()}; {len(ef.records)} episodes counted", err=True)
    return ef.records, info


def _report_after_interrupt(out: Path) -> None:
    """After Ctrl-C: summary.md/.csv of the episodes on disk (no figures), quietly and
    without being interrupted again; never raises."""
    from ..evaluation import interrupts_deferred
    from ..results import write_summary

    try:
        with interrupts_deferred(reraise=False):
            records, info = _load_for_report(out, quiet=True)
            if records:
                write_summary(out, records, info)
    except Exception:  # the interrupt message matters more than the summary
        pass


def _report(out: Path, plots: bool, as_json: bool, records) -> None:
    from ..results import write_summary

    if records is None:
        records, info = _load_for_report(out)
    else:  # just written by eval: already one per key
        from ..evaluation import load_run_info

        info = load_run_info(out)[0]
    if not records:
        typer.echo(f"no finished episodes in {out}", err=True)
        return
    table = write_summary(out, records, info)
    written = [out / "summary.md", out / "summary.csv"]
    try:  # the AVDB scorer's input, one file per method (avskit score reads it)
        from ..avdb import write_results_submissions

        written += write_results_submissions(out, records, info)
    except AvskitError as exc:
        typer.echo(f"warning: no AVDB submission files: {exc}", err=True)
    if plots:
        from ..plots import write_figures

        written += write_figures(out, records, info)
    _print_overall(table)
    typer.echo("wrote " + ", ".join(str(p) for p in written), err=True)
    if as_json:
        rows = [{"level": r.level, "difficulty": r.difficulty, "scene": r.scene,
                 "methods": {m: {k: v for k, v in c.__dict__.items()} for m, c in r.cells.items()}}
                for r in table.rows]
        typer.echo(json.dumps(_no_nan({"rows": rows, "errors": table.errors})))


def _no_nan(o):
    """NaN (no value, e.g. APL without successes) → null, so that stdout is strict JSON."""
    if isinstance(o, float):
        return None if o != o else o
    if isinstance(o, dict):
        return {k: _no_nan(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_no_nan(v) for v in o]
    return o


def _standalone_app() -> typer.Typer:
    app = typer.Typer(add_completion=False, pretty_exceptions_show_locals=False, rich_markup_mode=None)
    register(app)
    return app


if __name__ == "__main__":  # python -m avskit.cli.eval eval ... (without the main CLI)
    _standalone_app()()
