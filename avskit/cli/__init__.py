"""The ``avskit`` command line (Typer + rich): a thin layer over :mod:`avskit.api`.

User errors (:class:`avskit.errors.AvskitError`) print one line on stderr and exit 2;
Ctrl-C exits 130; anything else is a bug (exit 3, with a traceback).
"""
from __future__ import annotations

import sys

import click
import typer
from typer.core import TyperGroup

from ..errors import AvskitError, ExitCode


class AvskitGroup(TyperGroup):
    """Top-level group that turns user errors from any subcommand into one line."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except AvskitError as exc:
            typer.echo(f"error: {exc}", err=True)
            ctx.exit(int(ExitCode.USAGE))
        except KeyboardInterrupt:
            typer.echo("interrupted", err=True)
            ctx.exit(130)


app = typer.Typer(cls=AvskitGroup, no_args_is_help=True, add_completion=False,
                  pretty_exceptions_show_locals=False, rich_markup_mode=None,
                  help="Active Visual Search with POMCP: run POMP-BE-PD and its ablations, "
                       "evaluate, and plug in your own components.")

from . import search as _search  # noqa: E402

_search.register(app)

try:  # sub-apps written in their own modules
    from .scenes import app as _scenes_app  # noqa: E402

    app.add_typer(_scenes_app, name="scenes", help="List, generate and draw scenes.")
except ImportError:  # pragma: no cover - during development only
    pass
try:
    from .detectors import app as _detectors_app  # noqa: E402

    app.add_typer(_detectors_app, name="detectors", help="Train and calibrate detectors.")
except ImportError:  # pragma: no cover
    pass
try:
    from . import eval as _eval  # noqa: E402

    _eval.register(app)
except ImportError:  # pragma: no cover
    pass
from . import score as _score  # noqa: E402

_score.register(app)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
