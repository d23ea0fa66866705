"""Entry point of the built-in docking strategies."""
from avskit.hookspecs import hookimpl


@hookimpl
def register_docking_strategies(register):
    from .prob import ProbDocking
    from .visual import VisualDocking

    register(ProbDocking)
    register(VisualDocking)
