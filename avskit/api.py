"""The public Python API: scenes and components by name, episodes, metrics.

The CLI is a thin layer over these functions::

    import avskit
    scene = avskit.load_scene("easy")
    comps = avskit.build_components("pomp-be-pd", detector="gt")
    rec = avskit.run_episode(scene, target=scene.targets[next(iter(scene.targets))],
                             start=0, components=comps, seed=1)
    print(avskit.summarise([rec]))
"""
from __future__ import annotations

from typing import Any

from .episode import Components
from .errors import AvskitError
from .methods import DEFAULT_METHOD, MethodSpec, resolve_method
from .registry import get_registry
from .scene import Scene


def load_scene(name: str, dataset_root: str | None = None, source: str | None = None) -> Scene:
    """A scene by name: from ``dataset_root`` (the ``avd`` source) if given, else from the
    first scene source that knows the name (``synthetic`` built-ins first)."""
    reg = get_registry()
    if dataset_root is not None:
        return reg.create("scene_source", source or "avd", {"root": str(dataset_root)}).load(name)
    if source is not None:
        return reg.create("scene_source", source).load(name)
    known: list[str] = []
    for src_name in sorted(reg.names("scene_source"), key=lambda s: (s != "synthetic", s)):
        entry = reg.get("scene_source", src_name)
        try:
            src = entry.cls(entry.cls.Options())
        except (TypeError, AvskitError):
            continue  # needs options (e.g. a dataset root)
        if src.has_scene(name):
            return src.load(name)
        try:
            known += [s["name"] for s in src.list_scenes()]
        except AvskitError:
            continue  # e.g. a source whose default root does not exist
    raise AvskitError(f"unknown scene {name!r}; known scenes: {', '.join(known) or '(none)'}"
                      " (AVD scenes need --dataset-root)")


def build_components(method: str | MethodSpec = DEFAULT_METHOD, *, detector: str = "gt",
                     belief: str | None = None, termination: str | None = None,
                     docking: str | None = None, planner: str | None = None,
                     options: dict[str, dict[str, Any]] | None = None) -> tuple[MethodSpec, Components]:
    """Instantiate a method's components; any part overrides the preset's.

    ``options`` maps a slot (``planner``, ``belief``, ``termination``, ``docking``,
    ``detector``) to that component's options.
    """
    spec = resolve_method(method) if isinstance(method, str) else method
    spec = spec.with_overrides(belief=belief, termination=termination, docking=docking, planner=planner)
    reg = get_registry()
    opts = options or {}
    comps = Components(
        planner=reg.create("planner", spec.planner, opts.get("planner")),
        belief=reg.create("belief", spec.belief, opts.get("belief")),
        termination=reg.create("termination", spec.termination, opts.get("termination")),
        docking=reg.create("docking", spec.docking, opts.get("docking")),
        detector=reg.create("detector", detector, opts.get("detector")),
    )
    return spec, comps
