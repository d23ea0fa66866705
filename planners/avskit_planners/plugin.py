"""Entry point of the built-in planners: ``pomcp`` and ``random``."""
from avskit.hookspecs import hookimpl


@hookimpl
def register_planners(register):
    from .pomcp import POMCPPlanner
    from .random import RandomPlanner

    register(POMCPPlanner)
    register(RandomPlanner)
