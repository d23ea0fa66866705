"""Entry point of the built-in scene sources, and of ``avskit scenes generate/show``."""
from avskit.hookspecs import hookimpl


@hookimpl
def register_scene_sources(register):
    from .avd import AVDSource
    from .synthetic import SyntheticSource

    register(SyntheticSource)
    register(AVDSource)


@hookimpl
def register_commands(cli):
    from .cli import register

    register(cli)
