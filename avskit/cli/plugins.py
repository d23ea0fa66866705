"""``avskit plugins [NAME]``: the components and plugins this installation has.

Without a name: one short table of every component (kind, name, provider, status, one
line) and one of the plugin entry points. With a component's name: its options (type,
default, help) and where it comes from. ``--json`` gives everything for machines.
"""
from __future__ import annotations

import difflib
import importlib.util
import json
from typing import Optional

import typer

from avskit.errors import AvskitError
from avskit.runtime.fileio import to_jsonable

STATUS_WORDS = {"loaded": "ok", "empty": "registered nothing", "blocked": "blocked", "not selected": "not loaded",
                "failed": "failed"}


def register(app: typer.Typer) -> None:
    """Add ``plugins`` to the main app."""
    app.command("plugins", short_help="List components and plugins; NAME: one's options.")(plugins)


def plugins(
    name: Optional[str] = typer.Argument(None, help="A component's name: show its options and provenance."),
    json_out: bool = typer.Option(False, "--json", help="Machine-readable: every component with its options, "
                                                       "every plugin entry point."),
) -> None:
    """List the components by kind and the plugins that provide them; NAME shows one
    component's options."""
    rows = component_rows() + failure_rows()
    if name is not None:
        rows = [r for r in rows if name in (r["name"], r.get("qualified"))]
        if not rows:
            known = sorted({r["name"] for r in component_rows()})
            close = difflib.get_close_matches(name, known, n=1)
            raise AvskitError(f"no component named {name!r}; known: {', '.join(known)}"
                              + (f". Did you mean {close[0]}?" if close else ""))
    plugin_list = plugin_rows() if name is None else []
    if json_out:
        typer.echo(json.dumps(rows + plugin_list, indent=2))
        return
    from rich.console import Console

    console = Console()
    if name is None:
        print_components(console, rows)
        print_plugins(console, plugin_list)
        console.print("Options of a component: avskit plugins NAME (e.g. avskit plugins pomcp).")
    else:
        for r in rows:
            print_component(console, r)


def component_rows() -> list[dict]:
    """Every registered component: kind, name, provider, status, summary and options."""
    from avskit.registry import KIND_LABELS, get_registry, option_infos

    reg = get_registry()
    rows = []
    for kind in KIND_LABELS:
        for e in reg.all_entries(kind):
            others = [o for o in reg.by_name[kind][e.name] if o is not e]
            status = "ok"
            missing = missing_modules(e.cls)
            if missing:
                status = f"needs {', '.join(missing)}: {getattr(e.cls, 'install_hint', '') or 'not installed'}"
            if others:
                status = (f"ambiguous: {e.name!r} is also registered by "
                          f"{', '.join(f'{o.plugin} ({o.distribution})' for o in others)}; "
                          f"select this one as {reg.qualified_name(e)}")
            rows.append({"kind": KIND_LABELS[kind], "name": e.name, "qualified": reg.qualified_name(e),
                         "plugin": e.plugin, "distribution": e.distribution, "version": e.version,
                         "status": status, "summary": getattr(e.cls, "summary", ""),
                         "options": [{"name": o.name, "type": o.type, "default": to_jsonable(o.default),
                                      "range": o.range, "help": o.help} for o in option_infos(e.cls)]})
    return rows


def failure_rows() -> list[dict]:
    """Components whose registration failed."""
    from avskit.registry import KIND_LABELS, get_registry

    return [{"kind": KIND_LABELS.get(f.kind, "?") if f.kind else "?", "name": f.name or "-", "plugin": f.plugin,
             "distribution": f.distribution, "version": "", "status": f"failed: {f.error}", "summary": "",
             "options": []} for f in get_registry().failures]


def plugin_rows() -> list[dict]:
    """Every discovered entry point, with what it registered or why it registered nothing."""
    from avskit.registry import get_registry

    rows = []
    for p in get_registry().plugins.values():
        status = STATUS_WORDS.get(p.status, p.status)
        if p.note:
            status = f"{status}: {p.note.strip()}"
        what = ", ".join(p.components) or "no components"
        if "register_commands" in p.hooks:
            what += "; CLI commands"
        rows.append({"kind": "plugin", "name": p.plugin, "plugin": p.plugin, "distribution": p.distribution,
                     "version": p.version, "status": status, "entry_point": f"{p.entry_point} = {p.target}",
                     "summary": f"registers {what}" if p.status == "loaded" else "", "options": []})
    return rows


def print_components(console, rows: list[dict]) -> None:
    from rich.table import Table

    table = Table(title="avskit components", expand=True)
    cells = [(r["kind"], r["name"], r["distribution"], r["status"]) for r in rows]
    for i, col in enumerate(("kind", "name", "provided by", "status")):
        width = max([len(col)] + [len(c[i]) for c in cells])
        table.add_column(col, no_wrap=True, min_width=min(width, 24))
    table.add_column("summary", no_wrap=True, overflow="ellipsis", ratio=1)  # one line per component
    for r in rows:
        table.add_row(r["kind"], r["name"], r["distribution"], styled(r["status"]), escape(r["summary"]))
    console.print(table)


def print_plugins(console, rows: list[dict]) -> None:
    from rich.table import Table

    if not rows:
        return
    table = Table(title="plugins (entry points in the 'avskit' group, and in-process ones)")
    for col in ("plugin", "distribution", "version"):
        table.add_column(col, no_wrap=True)
    table.add_column("status", no_wrap=True, overflow="ellipsis")
    for r in rows:
        table.add_row(r["name"], r["distribution"], r["version"], styled(r["status"]))
    console.print(table)


def print_component(console, r: dict) -> None:
    """One component: provenance, status, then its options."""
    from rich.table import Table

    console.print(f"[bold]{r['kind']} {escape(r['name'])}[/bold]: {escape(r['summary'])}")
    console.print(f"  provided by {escape(r['plugin'])} ({escape(r['distribution'])} {escape(r['version'])}); "
                  f"status {styled(r['status'])}")
    if not r["options"]:
        console.print("  no options")
        return
    slot = {"scene source": "", "detector": "detector"}.get(r["kind"], r["kind"])
    title = f"options (--{slot}-opt NAME=VALUE or -o {slot}.NAME=VALUE)" if slot else "options"
    table = Table(title=title)
    for col in ("option", "type", "default", "range", "help"):
        table.add_column(col, overflow="fold")
    for o in r["options"]:
        table.add_row(o["name"], escape(o["type"]), escape(repr(o["default"])), escape(o["range"]), escape(o["help"]))
    console.print(table)


def styled(status: str) -> str:
    if status == "ok":
        return "[green]ok[/green]"
    colour = "yellow" if status.startswith(("ambiguous", "blocked", "not loaded", "registered nothing",
                                            "needs")) else "red"
    return f"[{colour}]{escape(status)}[/{colour}]"


def missing_modules(cls) -> list[str]:
    """The modules in ``cls.requires`` that cannot be imported here (checked without importing)."""
    out = []
    for mod in getattr(cls, "requires", ()) or ():
        try:
            found = importlib.util.find_spec(mod) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            out.append(mod)
    return out


def escape(text) -> str:
    from rich.markup import escape as rich_escape

    return rich_escape(str(text))
