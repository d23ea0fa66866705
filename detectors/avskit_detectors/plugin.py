"""Entry point of the built-in detectors."""
from avskit.hookspecs import hookimpl


@hookimpl
def register_detectors(register):
    from .gt import GTDetector

    register(GTDetector)
