"""``avskit search``: run episodes of one method on one scene and print SR / APL / SPL."""
from __future__ import annotations

import json
import sys
from typing import List, Optional

import typer

from avskit.episode.plan import collect_options
from avskit.cli.common import OPT_HELP, plural, MAP_HELP, MAP_OPT_HELP
from avskit.errors import AvskitError, ComponentError


#: episodes a default search runs: enough for an SR with a standard error of about 0.1
DEFAULT_EPISODES = 20
#: below this many episodes the printed SR comes with a warning
MIN_EPISODES_FOR_SR = 20


def register(app: typer.Typer) -> None:
    """Add ``search`` to the main app."""
    app.command("search", short_help="Run episodes of one method on one scene.")(search)


def _episode_list(scene, target: Optional[str], start: Optional[str], episodes: int, seed: int):
    """(target, start) pairs: the ones :func:`avskit.episode.plan.episode_pairs` gives for
    this scene, seed and count (the pairs ``eval --max-episodes`` runs), of one target if
    given; with ``start`` given, that start for each target."""
    from avskit.episode.plan import episode_pairs

    targets = [scene.target(target)] if target is not None else list(scene.targets.values())
    if not targets:
        raise AvskitError(f"scene {scene.name!r} has no targets")
    if start is not None:
        s = _pose_index(scene, start)
        return [(t, s) for t in targets][:episodes]
    pairs = episode_pairs(scene, seed, episodes, target=None if target is None else targets[0].instance_id)
    if not pairs and target is not None:  # a target with no AVDB start: any pose it is reachable from
        import numpy as np

        starts = _fallback_starts(scene, targets[0])
        pick = np.random.default_rng([int(seed) & 0xFFFFFFFF, 7919]).permutation(len(starts))[:episodes]
        pairs = [(targets[0].instance_id, int(starts[i])) for i in sorted(pick.tolist())]
    if not pairs:
        raise AvskitError(f"scene {scene.name!r}: no start pose from which a target is reachable")
    return [(scene.targets[tid], s) for tid, s in pairs]


def _fallback_starts(scene, t):
    import numpy as np

    d = scene.distances_to(t.destinations)
    return np.flatnonzero(d > 0)


def _pose_index(scene, start: str) -> int:
    if start.isdigit():
        i = int(start)
        if not 0 <= i < scene.n:
            raise AvskitError(f"start pose {i} out of range 0..{scene.n - 1}")
        return i
    if scene.image_names and start in scene.image_names:
        return scene.image_names.index(start)
    raise AvskitError(f"start {start!r} is neither a pose index nor an image name of scene {scene.name!r}")


def search(
    scene: str = typer.Option("easy", help="Scene name (built-in synthetic, or an AVD scene with --dataset-root)."),
    dataset_root: Optional[str] = typer.Option(None, help="AVD dataset root (folder of scene folders)."),
    target: Optional[str] = typer.Option(None, help="Target instance id or name (default: sampled per episode)."),
    start: Optional[str] = typer.Option(None, help="Start pose index or image name (default: sampled AVDB-style start)."),
    method: str = typer.Option("pomp-be-pd", help="Preset (pomp, pomp-be, pomp-pd, pomp-be-pd, random, pomp-da-pd, avskit-pd, frontier, pomp-be-pd-literal) or mix belief+termination+docking."),
    belief: Optional[str] = typer.Option(None, help="Belief updater (overrides the preset)."),
    detector: str = typer.Option("gt", help="Detector."),
    termination: Optional[str] = typer.Option(None, help="Termination rule (overrides the preset)."),
    docking: Optional[str] = typer.Option(None, help="Docking strategy (overrides the preset)."),
    planner: Optional[str] = typer.Option(None, help="Planner (overrides the preset)."),
    sims: Optional[int] = typer.Option(None, help="POMCP simulations per move (default 1024)."),
    seed: int = typer.Option(0, min=-(2**63), max=2**63 - 1, help="Global seed; each episode's seed derives from it, the scene, target and start."),
    episodes: Optional[int] = typer.Option(None, min=1, max=1_000_000, help=f"Number of episodes (random target/start pairs; "
                                           f"default {DEFAULT_EPISODES}, or 1 with both --target and --start)."),
    max_moves: int = typer.Option(200, min=1, max=1_000_000, help="Move limit per episode (exploration + docking)."),
    calibration: Optional[str] = typer.Option(None, help="Detector calibration JSON with per-class F1 (for --termination prob)."),
    json_out: bool = typer.Option(False, "--json", help="One JSON object per episode on stdout."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="One line per episode: target, start, outcome, "
                                                               "moves and exit reason (on stderr with --json)."),
    planner_opt: List[str] = typer.Option([], "--planner-opt", help="Planner option NAME=VALUE (repeatable)."),
    belief_opt: List[str] = typer.Option([], "--belief-opt", help="Belief option NAME=VALUE (repeatable)."),
    termination_opt: List[str] = typer.Option([], "--termination-opt", help="Termination option NAME=VALUE."),
    docking_opt: List[str] = typer.Option([], "--docking-opt", help="Docking option NAME=VALUE."),
    detector_opt: List[str] = typer.Option([], "--detector-opt", help="Detector option NAME=VALUE (e.g. checkpoint=ckpt.pt)."),
    opt: List[str] = typer.Option([], "--opt", "-o", help=OPT_HELP),
    map_mode: str = typer.Option("known", "--map", help=MAP_HELP),
    map_opt: List[str] = typer.Option([], "--map-opt", help=MAP_OPT_HELP),
) -> None:
    """Run episodes of one method on one scene and print SR / APL / SPL."""
    from avskit.api import build_components, load_scene
    from avskit.episode.checks import call
    from avskit.episode.plan import provenance
    from avskit.episode.mapping import check_components, check_map_mode, check_scene, map_params

    mparams = map_params(map_opt, check_map_mode(map_mode))

    flags = {}
    if sims is not None:
        flags["--sims"] = ("planner", "n_sims", sims)
    if calibration is not None:
        flags["--calibration"] = ("termination", "calibration", calibration)
    opts, labels = collect_options(opt, {"planner": planner_opt, "belief": belief_opt, "termination": termination_opt,
                                           "docking": docking_opt, "detector": detector_opt}, flags)
    from avskit.evaluation.plan import check_input_files

    check_input_files(opts, detector)  # a bad calibration file: one line now, not inside the first episode
    spec, comps = build_components(method, detector=detector, belief=belief, termination=termination,
                                   docking=docking, planner=planner, options=opts, labels=labels)
    sc = load_scene(scene, dataset_root)
    call("detector", comps.detector, "prepare", sc)  # a detector that cannot run here: one line now
    if episodes is None:  # one fixed (target, start) pair is one episode: its seed is fixed too
        episodes = 1 if target is not None and start is not None else DEFAULT_EPISODES
    check_components(comps, map_mode, spec.label)  # and --map: before any episode
    check_scene(sc, map_mode)
    pairs = _episode_list(sc, target, start, episodes, seed)
    prov = provenance(spec, detector, comps)
    if len(pairs) < episodes:
        typer.echo(f"scene {sc.name} has {len(pairs)} {plural(len(pairs), 'episode')} (target, start) here; "
                   "each runs once", err=True)
    records: list = []
    try:
        _run_pairs(records, sc, pairs, comps, spec.label, seed, prov, json_out=json_out, verbose=verbose,
                   max_moves=max_moves, map_mode=map_mode, map_params=mparams)
    finally:  # the episodes finished before a component error (or Ctrl-C) are still summarised
        if records:
            _summarise(spec.label, sc.name, detector, records, len(pairs), json_out)


def _run_pairs(records: list, sc, pairs, comps, label: str, seed: int, prov: dict, *, json_out: bool,
               verbose: bool, **episode_kw) -> None:
    """Run the episodes in order, appending each record to ``records`` as it ends; progress
    with a running SR, a heartbeat inside long episodes, ``--json`` and ``-v`` lines."""
    from avskit.episode.runner import episode_seed, run_episode
    from avskit.runtime.progress import Progress, RunningSR

    sr = RunningSR()
    with Progress("episodes", len(pairs), extra=sr.text, unit="ep/s") as progress:
        for i, (t, s) in enumerate(pairs):
            es = episode_seed(seed, sc.name, t.instance_id, s)
            heartbeat = _heartbeat(progress, i + 1, t)  # a long episode is not a silent one
            try:
                rec = run_episode(sc, t, s, comps, seed=es, method=label, on_step=heartbeat, **episode_kw)
            except ComponentError as exc:
                raise exc.at(f"episode {i + 1} of {len(pairs)} (scene {sc.name}, target {t.instance_id}, "
                             f"start {s}, seed {es})") from exc
            records.append(rec)
            if json_out:
                sys.stdout.write(json.dumps({**rec.to_json(), "provenance": prov}, sort_keys=True) + "\n")
                sys.stdout.flush()
            if verbose:
                typer.echo(episode_line(i + 1, len(pairs), rec, sc), err=json_out)
            sr.add(rec.success)
            progress.advance()


def _summarise(label: str, scene_name: str, detector: str, records: list, planned: int, json_out: bool) -> None:
    """The summary table, and a warning when its SR rests on too few episodes."""
    from rich.console import Console

    from avskit.results.metrics import summarise

    summary = summarise(records)
    _print_summary(label, scene_name, detector, summary, Console(stderr=json_out), partial=len(records) < planned)
    if summary.n < MIN_EPISODES_FOR_SR:
        typer.echo(f"warning: this SR rests on {summary.n} {plural(summary.n, 'episode')}, too few to "
                   f"compare methods by (use --episodes {MIN_EPISODES_FOR_SR} or more)", err=True)


def _heartbeat(progress, i: int, target):
    """``on_step`` of episode ``i``: the moves so far, as the progress's note."""
    def on_step(step: dict) -> None:
        progress.note(f"episode {i} (target {target.name}): {step['moves']} moves")

    return on_step


def episode_line(i: int, total: int, rec, scene) -> str:
    """``episode 3/20: target 5 (mug), start 112 (000110000010101.jpg): success, 17 moves
    (12 exploring, 5 docking; shortest 9), exit: termination``."""
    start = f"start {rec.start}"
    if scene.image_names and 0 <= rec.start < len(scene.image_names):
        start += f" ({scene.image_names[rec.start]})"
    outcome = "success" if rec.success else f"failure ({rec.error_type or 'other'})"
    return (f"episode {i}/{total}: target {rec.target} ({rec.target_name}), {start}: {outcome}, "
            f"{rec.path_length} {plural(rec.path_length, 'move')} ({rec.exploration_length} exploring, "
            f"{rec.docking_length} docking; shortest {rec.shortest_path_length}), "
            f"exit: {rec.exit_reason.replace('_', ' ')}")


def _print_summary(label, scene_name, detector, s, console, partial: bool = False) -> None:
    from rich.table import Table

    from avskit.results.metrics import format_mean_se as fmt

    done = f"{s.n} {plural(s.n, 'episode')}" + (" finished before the error" if partial else "")
    table = Table(title=f"{label} on {scene_name} (detector {detector}, {done})")
    for col in ("SR ↑", "APL ↓", "SPL ↑", "errors (loc/dock/other)"):
        table.add_column(col, justify="right")
    e = s.errors
    table.add_row(fmt(s.sr, s.sr_se), fmt(s.apl, s.apl_se, 1), fmt(s.spl, s.spl_se),
                  f"{e['localisation']}/{e['docking']}/{e['other']}")
    console.print(table)
