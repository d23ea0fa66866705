"""``avskit scenes``: list, generate and draw scenes.

Scenes come from the registry's scene sources (``synthetic`` built-ins; ``avd`` folders
under ``--dataset-root``); a path to an AVD-format scene folder also works wherever a
scene name is asked for. Imports stay light: the work happens inside the commands.
"""
from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Optional

import typer

from ..errors import AvskitError, DatasetError

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_show_locals=False,
                  rich_markup_mode=None, help="List, generate and draw scenes.")


def _source(name: str, options: dict | None = None):
    from ..registry import get_registry

    return get_registry().create("scene_source", name, options or {})


def resolve_scene(scene: str, dataset_root: Optional[Path] = None):
    """A Scene from a name (``avd`` under ``dataset_root`` first, then ``synthetic``) or a folder path."""
    p = Path(scene).expanduser()
    if (p / "annotations.json").exists():
        from avskit_scenes.avd import load_scene_folder

        return load_scene_folder(p)
    known: list[str] = []
    if dataset_root is not None:
        avd = _source("avd", {"root": str(dataset_root)})
        if avd.has_scene(scene):
            return avd.load(scene)
        known += avd.scene_names()
    syn = _source("synthetic")
    if syn.has_scene(scene):
        return syn.load(scene)
    known += [r["name"] for r in syn.list_scenes()]
    hint = "" if dataset_root is not None else " (AVD scenes need --dataset-root)"
    raise DatasetError(f"unknown scene {scene!r}; known scenes: {', '.join(known) or '(none)'}{hint}")


def _cell(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


@app.command("list")
def list_scenes(
    dataset_root: Optional[Path] = typer.Option(None, "--dataset-root", help="AVD dataset root (one folder per scene)."),
    as_json: bool = typer.Option(False, "--json", help="One JSON list on stdout instead of a table."),
) -> None:
    """Table of scenes: name, difficulty, poses n, locations k, targets, cached."""
    rows = []
    for r in _source("synthetic").list_scenes():
        rows.append({"source": "synthetic", **r})
    if dataset_root is not None:
        for r in _source("avd", {"root": str(dataset_root)}).list_scenes():
            rows.append({**r, "source": "avd"})
    if as_json:
        typer.echo(json.dumps(rows, default=str))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title="scenes")
    for col in ("source", "name", "difficulty", "n", "k", "targets", "cached"):
        table.add_column(col, justify="right" if col in ("n", "k", "targets") else "left")
    for r in rows:
        t = r.get("targets")
        table.add_row(r["source"], r["name"], _cell(r.get("difficulty")), _cell(r.get("n")), _cell(r.get("k")),
                      _cell(len(t) if isinstance(t, (list, dict)) else t), _cell(r.get("cached")))
    Console(width=120).print(table)


def _resolution(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"\s*(\d+)\s*[xX×]\s*(\d+)\s*", text)
    if not m or int(m.group(1)) <= 0 or int(m.group(2)) <= 0:
        raise AvskitError(f"--resolution must be WIDTHxHEIGHT, e.g. 320x180; got {text!r}")
    return int(m.group(1)), int(m.group(2))


@app.command("generate")
def generate(
    difficulty: str = typer.Option("easy", "--difficulty", help="easy, medium or hard."),
    seed: int = typer.Option(0, "--seed", help="Generator seed."),
    out: Path = typer.Option(..., "--out", help="Dataset root: the scene is written to OUT/NAME."),
    resolution: str = typer.Option("320x180", "--resolution", help="Stored image size WxH (boxes stay at 1920×1080)."),
    name: Optional[str] = typer.Option(None, "--name", help="Scene folder name (default DIFFICULTY-SEED)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace an existing scene folder."),
) -> None:
    """Generate a synthetic scene and write it as an AVD-format scene folder."""
    size = _resolution(resolution)
    if difficulty not in ("easy", "medium", "hard"):
        raise AvskitError(f"unknown difficulty {difficulty!r}; known: easy, medium, hard")
    scene_name = name or f"{difficulty}-{seed}"
    if not re.fullmatch(r"[A-Za-z0-9_.\-]+", scene_name) or scene_name.startswith("."):
        raise AvskitError(f"--name must be a plain folder name, got {scene_name!r}")
    target = Path(out).expanduser() / scene_name
    if target.exists() and not overwrite:
        raise AvskitError(f"{target} exists (use --overwrite to replace it)")
    from ..fileio import check_output

    check_output(target, folder=True)  # before generating
    from rich.console import Console

    err = Console(stderr=True)
    import copy

    # a shallow copy: the source memoises its scenes, and other callers must keep the name
    scene = copy.copy(_source("synthetic").load(f"{difficulty}-{seed}"))
    scene.name = scene_name
    from avskit_scenes.avd_writer import write_scene

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("[bold]writing"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=err, disable=not err.is_terminal) as prog:
        task = prog.add_task("images", total=scene.n)
        path = write_scene(scene, target, image_size=size, overwrite=overwrite, workers=2,
                           progress=lambda done, total: prog.update(task, completed=done))
    typer.echo(f"wrote {path} ({scene.n} images at {size[0]}x{size[1]}, {len(scene.targets)} targets)")


@app.command("show")
def show(
    scene: str = typer.Argument(..., help="Scene name (synthetic or AVD with --dataset-root) or a scene folder."),
    out: Path = typer.Option(..., "--out", help="PNG to write."),
    dataset_root: Optional[Path] = typer.Option(None, "--dataset-root", help="AVD dataset root."),
    frame: Optional[str] = typer.Option(None, "--frame", help="Draw this frame (image name or pose index) instead of the map."),
    target: Optional[str] = typer.Option(None, "--target", help="Target (id or name) whose destinations are drawn."),
    start: Optional[int] = typer.Option(None, "--start", help="Start pose drawn with its heading."),
) -> None:
    """Draw the top-down map (like the paper's Fig. 4) or, with --frame, one RGB-D frame with GT boxes."""
    from ..fileio import check_output
    from avskit_scenes.show import draw_frame, draw_map

    check_output(out)
    sc = resolve_scene(scene, dataset_root)
    if frame is not None:
        path = draw_frame(sc, frame, out)
    else:
        tid = sc.target(target).instance_id if target is not None else None
        path = draw_map(sc, out, start=start, target=tid)
    typer.echo(f"wrote {path}")
