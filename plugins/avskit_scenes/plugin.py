"""Entry point of the built-in scene sources."""
from avskit.hookspecs import hookimpl


@hookimpl
def register_scene_sources(register):
    from .avd import AVDSource
    from .synthetic import SyntheticSource

    register(SyntheticSource)
    register(AVDSource)
