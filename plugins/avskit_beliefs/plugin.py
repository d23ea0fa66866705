"""Entry point of the built-in belief updaters: ``standard`` and ``explore``."""
from avskit.hookspecs import hookimpl


@hookimpl
def register_belief_updaters(register):
    from .explore import ExplorationBelief
    from .standard import StandardBelief

    register(StandardBelief)
    register(ExplorationBelief)
