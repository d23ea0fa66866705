"""``avskit scenes list``: the scenes of the registry's scene sources.

Scenes come from the registry's scene sources (``synthetic`` built-ins; ``avd`` folders
under ``--dataset-root``). ``scenes generate`` and ``scenes show`` belong to the scenes
plugin (:mod:`avskit_scenes.cli`, added through the ``register_commands`` hook): the core
imports no built-in plugin. Imports stay light: the work happens inside the commands.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer


app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_show_locals=False,
                  rich_markup_mode=None, help="List, generate and draw scenes.")


def source(name: str, options: dict | None = None):
    """A scene source from the registry."""
    from avskit.registry import get_registry

    return get_registry().create("scene_source", name, options or {})


def _cell(v) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return str(v)


@app.command("list", short_help="The scenes of every scene source.")
def list_scenes(
    dataset_root: Optional[Path] = typer.Option(None, "--dataset-root", help="AVD dataset root (one folder per scene)."),
    as_json: bool = typer.Option(False, "--json", help="One JSON list on stdout instead of a table."),
) -> None:
    """Table of scenes: name, difficulty, poses n, locations k, targets, cached."""
    rows = []
    for r in source("synthetic").list_scenes():
        rows.append({"source": "synthetic", **r})
    if dataset_root is not None:
        for r in source("avd", {"root": str(dataset_root)}).list_scenes():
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
