"""``avskit search`` (run episodes) and ``avskit plugins`` (list components)."""
from __future__ import annotations

import json
import sys
from typing import List, Optional

import typer

from ..errors import AvskitError, ComponentError


def register(app: typer.Typer) -> None:
    app.command("search")(search)
    app.command("plugins")(plugins)


def _component_options(planner_opt, belief_opt, termination_opt, docking_opt, detector_opt,
                       sims, calibration) -> tuple[dict, dict]:
    """Options per slot, and per slot {option: the flag the user typed} for error messages."""
    from ..registry import parse_option_pairs

    given = {"planner": planner_opt, "belief": belief_opt, "termination": termination_opt,
             "docking": docking_opt, "detector": detector_opt}
    opts = {slot: parse_option_pairs(pairs) for slot, pairs in given.items()}
    labels = {slot: {k: f"--{slot}-opt {k}" for k in o} for slot, o in opts.items()}
    if sims is not None:
        opts["planner"]["n_sims"] = str(sims)
        labels["planner"]["n_sims"] = "--sims"
    if calibration is not None:
        opts["termination"]["calibration"] = str(calibration)
        labels["termination"]["calibration"] = "--calibration"
    return opts, labels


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

    opts, labels = _component_options(planner_opt, belief_opt, termination_opt, docking_opt, detector_opt,
                                      sims, calibration)
    from ..evaluation.plan import check_input_files

    check_input_files(opts)  # a bad calibration file: one line now, not inside the first episode
    spec, comps = build_components(method, detector=detector, belief=belief, termination=termination,
                                   docking=docking, planner=planner, options=opts, labels=labels)
    sc = load_scene(scene, dataset_root)
    pairs = _episode_list(sc, target, start, episodes, seed)
    prov = provenance(spec, detector, comps)
    err = Console(stderr=True)
    records = []
    try:
        with episode_progress(len(pairs), err) as advance:
            for i, (t, s) in enumerate(pairs):
                es = episode_seed(seed, sc.name, t.instance_id, s)
                try:
                    rec = run_episode(sc, t, s, comps, seed=es, method=spec.label, max_moves=max_moves)
                except ComponentError as exc:
                    raise exc.at(f"episode {i + 1} of {len(pairs)} (scene {sc.name}, target {t.instance_id}, "
                                 f"start {s}, seed {es})") from exc
                records.append(rec)
                if json_out:
                    sys.stdout.write(json.dumps({**rec.to_json(), "provenance": prov}, sort_keys=True) + "\n")
                    sys.stdout.flush()
                advance(rec.success)
    finally:  # the episodes finished before a component error (or Ctrl-C) are still summarised
        if records:
            _print_summary(spec.label, sc.name, detector, summarise(records), Console(stderr=json_out),
                           partial=len(records) < len(pairs))


def provenance(spec, detector: str, comps) -> dict:
    """Which components, options and distributions (with versions) produce the records."""
    import platform

    from .. import __version__
    from ..registry import get_registry

    reg = get_registry()
    out = {"avskit": __version__, "python": platform.python_version(), "method": spec.label,
           "components": {}}
    for slot, described in comps.describe().items():
        entry = reg.entry_of(getattr(comps, slot))
        out["components"][slot] = {**described, **(entry.provenance() if entry is not None else
                                                    {"plugin": None, "distribution": None, "version": None})}
    return out


def _print_summary(label, scene_name, detector, s, console, partial: bool = False) -> None:
    from rich.table import Table

    def fmt(m, se, digits=2):
        if m != m:  # NaN
            return "–"
        return f"{m:.{digits}f}" + (f" ± {se:.{digits}f}" if se == se else "")

    done = f"{s.n} episodes" + (" finished before the error" if partial else "")
    table = Table(title=f"{label} on {scene_name} (detector {detector}, {done})")
    for col in ("SR ↑", "APL ↓", "SPL ↑", "errors (loc/dock/other)"):
        table.add_column(col, justify="right")
    e = s.errors
    table.add_row(fmt(s.sr, s.sr_se), fmt(s.apl, s.apl_se, 1), fmt(s.spl, s.spl_se),
                  f"{e['localisation']}/{e['docking']}/{e['other']}")
    console.print(table)


def plugins(
    name: Optional[str] = typer.Argument(None, help="Only the components with this name (and their options)."),
    json_out: bool = typer.Option(False, "--json", help="Machine-readable list."),
) -> None:
    """List every component by kind (the plugin and distribution that provide it, its status
    and its options with type, default and help), then every discovered plugin entry point
    with what it registered or why it registered nothing."""
    from rich.console import Console
    from rich.table import Table

    from ..registry import KIND_LABELS, get_registry, option_infos

    reg = get_registry()
    rows = []
    for kind in KIND_LABELS:
        for e in reg.all_entries(kind):
            if name is not None and name not in (e.name, reg.qualified_name(e)):
                continue
            others = [o for o in reg.by_name[kind][e.name] if o is not e]
            status = "ok"
            missing = _missing_modules(e.cls)
            if missing:
                status = f"needs {', '.join(missing)}: {getattr(e.cls, 'install_hint', '') or 'not installed'}"
            if others:
                status = (f"ambiguous: {e.name!r} is also registered by "
                          f"{', '.join(f'{o.plugin} ({o.distribution})' for o in others)}; "
                          f"select this one as {reg.qualified_name(e)}")
            rows.append({"kind": KIND_LABELS[kind], "name": e.name, "qualified": reg.qualified_name(e),
                         "plugin": e.plugin, "distribution": e.distribution, "version": e.version,
                         "status": status, "summary": getattr(e.cls, "summary", ""),
                         "options": [{"name": o.name, "type": o.type, "default": _jsonable(o.default),
                                      "help": o.help} for o in option_infos(e.cls)]})
    for f in reg.failures:
        if name is not None and f.name != name:
            continue
        rows.append({"kind": KIND_LABELS.get(f.kind, "?") if f.kind else "?", "name": f.name or "-",
                     "plugin": f.plugin, "distribution": f.distribution, "version": "",
                     "status": f"failed: {f.error}", "summary": "", "options": []})
    for p in (reg.plugins.values() if name is None else ()):
        status = {"loaded": "ok", "empty": "registered nothing", "blocked": "blocked",
                  "not selected": "not loaded", "failed": "failed"}.get(p.status, p.status)
        if p.note:
            status = f"{status}: {p.note.strip()}"
        what = ", ".join(p.components) or "no components"
        if "register_commands" in p.hooks:
            what += "; CLI commands"
        rows.append({"kind": "plugin", "name": p.plugin, "plugin": p.plugin, "distribution": p.distribution,
                     "version": p.version, "status": status, "entry_point": f"{p.entry_point} = {p.target}",
                     "summary": f"registers {what}" if p.status == "loaded" else "", "options": []})
    if json_out:
        typer.echo(json.dumps(rows, indent=2))
        return
    console = Console()

    def styled(status: str) -> str:
        if status == "ok":
            return "[green]ok[/green]"
        colour = "yellow" if status.startswith(("ambiguous", "blocked", "not loaded", "registered nothing",
                                                "needs")) else "red"
        return f"[{colour}]{_escape(status)}[/{colour}]"

    table = Table(title="avskit components")
    for col in ("kind", "name", "provided by", "version", "status", "summary"):
        table.add_column(col, overflow="fold")
    for r in rows:
        if r["kind"] != "plugin":
            table.add_row(r["kind"], r["name"], f"{r['plugin']} ({r['distribution']})", r["version"],
                          styled(r["status"]), _escape(r["summary"]))
    console.print(table)
    opts = Table(title="component options (--<slot>-opt NAME=VALUE; avskit eval -o SLOT.NAME=VALUE)")
    for col in ("kind", "component", "option", "type", "default", "help"):
        opts.add_column(col, overflow="fold")
    for r in rows:
        for o in r["options"]:
            opts.add_row(r["kind"], r.get("qualified", r["name"]) if r["status"] != "ok" else r["name"],
                         o["name"], _escape(o["type"]), _escape(repr(o["default"])), _escape(o["help"]))
    if opts.rows:
        console.print(opts)
    plug = Table(title="plugins (entry points in the 'avskit' group, and in-process ones)")
    for col in ("plugin", "entry point", "distribution", "version", "status", "registers"):
        plug.add_column(col, overflow="fold")
    for r in rows:
        if r["kind"] == "plugin":
            plug.add_row(r["name"], r["entry_point"], r["distribution"], r["version"], styled(r["status"]),
                         r["summary"])
    if plug.rows:
        console.print(plug)


def _missing_modules(cls) -> list[str]:
    """The modules in ``cls.requires`` that cannot be imported here (checked without importing)."""
    import importlib.util

    out = []
    for mod in getattr(cls, "requires", ()) or ():
        try:
            found = importlib.util.find_spec(mod) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            out.append(mod)
    return out


def _escape(text: str) -> str:
    from rich.markup import escape

    return escape(str(text))


def _jsonable(v):
    if v is None or isinstance(v, (str, int, float, bool)):
        return v
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return str(v)
