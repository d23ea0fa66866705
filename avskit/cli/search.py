"""``avskit search`` (run episodes) and ``avskit plugins`` (list components)."""
from __future__ import annotations

import json
import sys
from typing import List, Optional

import typer

from ..errors import AvskitError


def register(app: typer.Typer) -> None:
    app.command("search")(search)
    app.command("plugins")(plugins)


def _component_options(planner_opt, belief_opt, termination_opt, docking_opt, detector_opt,
                       sims, calibration) -> dict:
    from ..registry import parse_option_pairs

    opts = {
        "planner": parse_option_pairs(planner_opt),
        "belief": parse_option_pairs(belief_opt),
        "termination": parse_option_pairs(termination_opt),
        "docking": parse_option_pairs(docking_opt),
        "detector": parse_option_pairs(detector_opt),
    }
    if sims is not None:
        opts["planner"]["n_sims"] = str(sims)
    if calibration is not None:
        opts["termination"]["calibration"] = str(calibration)
    return opts


def _episode_list(scene, target: Optional[str], start: Optional[str], episodes: int, seed: int):
    """(target, start) pairs: the given ones, else sampled from the AVDB-style starts."""
    import numpy as np

    targets = [scene.target(target)] if target is not None else list(scene.targets.values())
    if not targets:
        raise AvskitError(f"scene {scene.name!r} has no targets")
    if start is not None:
        s = _pose_index(scene, start)
        pairs = [(t, s) for t in targets]
    else:
        pairs = []
        for t in targets:
            starts = t.starts if len(t.starts) else _fallback_starts(scene, t)
            pairs += [(t, int(s)) for s in starts]
    if not pairs:
        raise AvskitError(f"scene {scene.name!r}: no start pose from which a target is reachable")
    rng = np.random.default_rng([seed, 7919])
    if episodes <= len(pairs):
        idx = rng.choice(len(pairs), episodes, replace=False)
    else:
        idx = rng.choice(len(pairs), episodes, replace=True)
    return [pairs[int(i)] for i in idx]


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
    method: str = typer.Option("pomp-be-pd", help="Preset (pomp, pomp-be, pomp-pd, pomp-be-pd, random) or mix belief+termination+docking."),
    belief: Optional[str] = typer.Option(None, help="Belief updater (overrides the preset)."),
    detector: str = typer.Option("gt", help="Detector."),
    termination: Optional[str] = typer.Option(None, help="Termination rule (overrides the preset)."),
    docking: Optional[str] = typer.Option(None, help="Docking strategy (overrides the preset)."),
    planner: Optional[str] = typer.Option(None, help="Planner (overrides the preset)."),
    sims: Optional[int] = typer.Option(None, help="POMCP simulations per move (default 1024)."),
    seed: int = typer.Option(0, help="Global seed; each episode's seed derives from it, the scene, target and start."),
    episodes: int = typer.Option(1, min=1, help="Number of episodes (random target/start pairs)."),
    max_moves: int = typer.Option(200, min=1, help="Move limit per episode (exploration + docking)."),
    calibration: Optional[str] = typer.Option(None, help="Detector calibration JSON with per-class F1 (for --termination prob)."),
    json_out: bool = typer.Option(False, "--json", help="One JSON object per episode on stdout."),
    planner_opt: List[str] = typer.Option([], "--planner-opt", help="Planner option NAME=VALUE (repeatable)."),
    belief_opt: List[str] = typer.Option([], "--belief-opt", help="Belief option NAME=VALUE (repeatable)."),
    termination_opt: List[str] = typer.Option([], "--termination-opt", help="Termination option NAME=VALUE."),
    docking_opt: List[str] = typer.Option([], "--docking-opt", help="Docking option NAME=VALUE."),
    detector_opt: List[str] = typer.Option([], "--detector-opt", help="Detector option NAME=VALUE (e.g. checkpoint=ckpt.pt)."),
) -> None:
    """Run episodes of one method on one scene and print SR / APL / SPL."""
    from rich.console import Console

    from ..api import build_components, load_scene
    from ..episode import episode_seed, run_episode
    from ..metrics import summarise
    from .progress import episode_progress

    opts = _component_options(planner_opt, belief_opt, termination_opt, docking_opt, detector_opt,
                              sims, calibration)
    from ..evaluation.plan import check_input_files

    check_input_files(opts)  # a bad calibration file: one line now, not inside the first episode
    spec, comps = build_components(method, detector=detector, belief=belief, termination=termination,
                                   docking=docking, planner=planner, options=opts)
    sc = load_scene(scene, dataset_root)
    pairs = _episode_list(sc, target, start, episodes, seed)
    err = Console(stderr=True)
    records = []
    with episode_progress(len(pairs), err) as advance:
        for t, s in pairs:
            rec = run_episode(sc, t, s, comps, seed=episode_seed(seed, sc.name, t.instance_id, s),
                              method=spec.label, max_moves=max_moves)
            records.append(rec)
            if json_out:
                sys.stdout.write(json.dumps(rec.to_json(), sort_keys=True) + "\n")
                sys.stdout.flush()
            advance(rec.success)
    _print_summary(spec.label, sc.name, detector, summarise(records), Console(stderr=json_out))


def _print_summary(label, scene_name, detector, s, console) -> None:
    from rich.table import Table

    def fmt(m, se, digits=2):
        if m != m:  # NaN
            return "–"
        return f"{m:.{digits}f}" + (f" ± {se:.{digits}f}" if se == se else "")

    table = Table(title=f"{label} on {scene_name} (detector {detector}, {s.n} episodes)")
    for col in ("SR ↑", "APL ↓", "SPL ↑", "errors (loc/dock/other)"):
        table.add_column(col, justify="right")
    e = s.errors
    table.add_row(fmt(s.sr, s.sr_se), fmt(s.apl, s.apl_se, 1), fmt(s.spl, s.spl_se),
                  f"{e['localisation']}/{e['docking']}/{e['other']}")
    console.print(table)


def plugins(json_out: bool = typer.Option(False, "--json", help="Machine-readable list.")) -> None:
    """List every component by kind, with the plugin that provides it and its status."""
    from rich.console import Console
    from rich.table import Table

    from ..registry import KIND_LABELS, get_registry

    reg = get_registry()
    rows = []
    for kind in KIND_LABELS:
        for name in reg.names(kind):
            e = reg.entries[kind][name]
            rows.append({"kind": KIND_LABELS[kind], "name": name, "plugin": e.plugin,
                         "distribution": e.distribution, "version": e.version, "status": "ok",
                         "summary": getattr(e.cls, "summary", "")})
    for f in reg.failures:
        rows.append({"kind": KIND_LABELS.get(f.kind, "?") if f.kind else "?", "name": f.name or "-",
                     "plugin": f.plugin, "distribution": f.distribution, "version": "",
                     "status": f"failed: {f.error}", "summary": ""})
    if json_out:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table(title="avskit components")
    for col in ("kind", "name", "provided by", "version", "status", "summary"):
        table.add_column(col, overflow="fold")
    for r in rows:
        status = "[green]ok[/green]" if r["status"] == "ok" else f"[red]{r['status']}[/red]"
        table.add_row(r["kind"], r["name"], f"{r['plugin']} ({r['distribution']})", r["version"], status,
                      r["summary"])
    Console().print(table)
