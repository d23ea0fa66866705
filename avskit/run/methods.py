"""Method presets (the paper's rows) and component mixes like ``explore+prob+visual``.

docs/design.md §3: ``pomp`` = standard + detection + visual, ``pomp-be`` = explore + detection +
visual, ``pomp-pd`` = standard + prob + prob, ``pomp-be-pd`` = explore + prob + prob, all
with the ``pomcp`` planner; ``random`` is the random-walk baseline (the ``random``
planner, stopping at the first detection and docking like POMP).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from avskit.errors import AvskitError
from avskit.interfaces import PRESET_SLOTS


@dataclass(frozen=True)
class MethodSpec:
    """Which component fills each slot of a method; ``label`` names it in result tables."""

    label: str
    belief: str = "explore"
    termination: str = "prob"
    docking: str = "prob"
    planner: str = "pomcp"

    def with_overrides(self, **slots: str | None) -> "MethodSpec":
        """Replace the named slots; the label becomes a component mix when anything changed."""
        changes = {k: v for k, v in slots.items() if v is not None and getattr(self, k) != v}
        if not changes:
            return self
        spec = replace(self, **changes)
        return replace(spec, label=spec.mix_label())

    def mix_label(self) -> str:
        base = f"{self.belief}+{self.termination}+{self.docking}"
        return base if self.planner == "pomcp" else f"{base}+{self.planner}"


PRESETS: dict[str, MethodSpec] = {
    "pomp": MethodSpec("pomp", "standard", "detection", "visual"),
    "pomp-be": MethodSpec("pomp-be", "explore", "detection", "visual"),
    "pomp-pd": MethodSpec("pomp-pd", "standard", "prob", "prob"),
    "pomp-be-pd": MethodSpec("pomp-be-pd", "explore", "prob", "prob"),
    "random": MethodSpec("random", "standard", "detection", "visual", "random"),
}
DEFAULT_METHOD = "pomp-be-pd"


def resolve_method(name: str) -> MethodSpec:
    """A preset name, or a mix ``belief+termination+docking[+planner]``."""
    if name in PRESETS:
        return PRESETS[name]
    names = name.split("+")
    if len(names) in (len(PRESET_SLOTS) - 1, len(PRESET_SLOTS)) and all(names):
        spec = MethodSpec(name, *names)
        return replace(spec, label=spec.mix_label())
    raise AvskitError(f"unknown method {name!r}; presets: {', '.join(PRESETS)}; "
                      "or a mix belief+termination+docking[+planner], e.g. explore+prob+visual")
