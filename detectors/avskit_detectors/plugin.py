"""Entry point of the built-in detectors (``gt``, ``sim``, ``template``, ``tdid``, ``precomputed``).

Only the detector classes are imported here; OpenCV and torch are imported when a
detector is created or run, so listing plugins stays instant. ``avskit detectors train tdid``
and ``avskit detectors export``
come from here too (:mod:`.cli`).
"""
from avskit.hookspecs import hookimpl


@hookimpl
def register_detectors(register):
    from .gt import GTDetector
    from .precomputed import PrecomputedDetector
    from .sim import SimDetector
    from .tdid import TDIDDetector
    from .template import TemplateDetector

    register(GTDetector)
    register(SimDetector)
    register(TemplateDetector)
    register(TDIDDetector)
    register(PrecomputedDetector)


@hookimpl
def register_commands(cli):
    from .cli import register

    register(cli)
