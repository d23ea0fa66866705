"""Entry point of the built-in termination rules."""
from avskit.hookspecs import hookimpl


@hookimpl
def register_termination_rules(register):
    from .detection import DetectionTermination
    from .prob import ProbTermination

    register(DetectionTermination)
    register(ProbTermination)
