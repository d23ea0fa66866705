"""Entry point of the built-in docking strategies."""
from avskit.hookspecs import hookimpl


@hookimpl
def register_docking_strategies(register):
    from .docking import ProbDocking, VisualDocking

    register(ProbDocking)
    register(VisualDocking)
