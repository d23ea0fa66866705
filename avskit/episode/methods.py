"""Method presets (the paper's rows) and component mixes like ``explore+prob+visual``.

docs/design.md §3: ``pomp`` = standard + detection + visual, ``pomp-be`` = explore + detection +
visual, ``pomp-pd`` = standard + prob + prob, ``pomp-be-pd`` = explore + prob + prob, all
with the ``pomcp`` planner; ``random`` is the random-walk baseline (the ``random``
planner, stopping at the first detection and docking like POMP).

``pomp-da-pd`` is avskit's extension, not the paper's (docs/method.md §2): PD and
probabilistic docking with a POMCP that simulates the calibrated detector
(``planner.observation=calibrated``), root particles drawn from PD's posterior
(``belief.particles=posterior``) and PD's look-alike model (``termination.repeats=lookalike``).
A preset's options are defaults: an option given on the command line wins.

``pomp-be-pd-literal`` is POMP-BE-PD with PD's F1 rule as the paper prints it
(``termination.model=paper``: exit at τ = c/k, no deadline), for comparison: the rule
exits at almost any first detection (docs/method.md §1), so ``pomp-be-pd`` runs the
plainest reading of the paper that works instead.

``avskit-pd`` is avskit's own PD preset, not the paper's: POMP-PD with the three additions
that won on the tuning scenes with ``sim`` but not with the shipped ``tdid`` (the
factorial of docs/reproduction.md): score weighting, ``sticky`` repeats and per-class
calibration shrunk toward the pooled one.

``frontier`` is the nearest-frontier baseline of ``--map unknown`` (Yamauchi 1997, the
``frontier`` planner) with POMP-BE-PD's termination (PD) and docking (docs/method.md §3).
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
    #: (slot, option, value) the preset sets; dropped for a slot whose component is replaced
    options: tuple[tuple[str, str, str], ...] = ()

    def with_overrides(self, **slots: str | None) -> "MethodSpec":
        """Replace the named slots; the label becomes a component mix when anything changed."""
        changes = {k: v for k, v in slots.items() if v is not None and getattr(self, k) != v}
        if not changes:
            return self
        spec = replace(self, **changes, options=tuple(o for o in self.options if o[0] not in changes))
        return replace(spec, label=spec.mix_label())

    def preset_options(self) -> dict[str, dict[str, str]]:
        """The preset's options per slot (user options are laid over them)."""
        out: dict[str, dict[str, str]] = {}
        for slot, name, value in self.options:
            out.setdefault(slot, {})[name] = value
        return out

    def mix_label(self) -> str:
        base = f"{self.belief}+{self.termination}+{self.docking}"
        return base if self.planner == "pomcp" else f"{base}+{self.planner}"


PRESETS: dict[str, MethodSpec] = {
    "pomp": MethodSpec("pomp", "standard", "detection", "visual"),
    "pomp-be": MethodSpec("pomp-be", "explore", "detection", "visual"),
    "pomp-pd": MethodSpec("pomp-pd", "standard", "prob", "prob"),
    "pomp-be-pd": MethodSpec("pomp-be-pd", "explore", "prob", "prob"),
    "random": MethodSpec("random", "standard", "detection", "visual", "random"),
    "pomp-da-pd": MethodSpec("pomp-da-pd", "standard", "prob", "prob", "pomcp",
                             (("planner", "observation", "calibrated"), ("belief", "particles", "posterior"),
                              ("termination", "repeats", "lookalike"), ("termination", "scores", "true"),
                              ("termination", "classes", "class"))),
    "avskit-pd": MethodSpec("avskit-pd", "standard", "prob", "prob", "pomcp",
                            (("termination", "scores", "true"), ("termination", "repeats", "sticky"),
                             ("termination", "classes", "shrunk"))),
    "frontier": MethodSpec("frontier", "explore", "prob", "prob", "frontier"),
    "pomp-be-pd-literal": MethodSpec("pomp-be-pd-literal", "explore", "prob", "prob", "pomcp",
                                     (("termination", "model", "paper"), ("termination", "deadline", "0"))),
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
    import difflib

    close = difflib.get_close_matches(name, list(PRESETS), n=2)
    hint = f". Did you mean {' or '.join(close)}?" if close else ""
    raise AvskitError(f"unknown method {name!r}; presets: {', '.join(PRESETS)}; "
                      f"or a mix belief+termination+docking[+planner], e.g. explore+prob+visual{hint}")
