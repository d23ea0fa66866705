"""The public Python API: scenes and components by name, episodes, metrics.

The CLI is a thin layer over these functions (this example runs as a doctest)::

    >>> import avskit
    >>> scene = avskit.load_scene("easy")
    >>> spec, comps = avskit.build_components("pomp-be-pd", detector="gt",
    ...                                       options={"planner": {"n_sims": 64}})
    >>> target = next(iter(scene.targets.values()))
    >>> start = int(target.starts[0])
    >>> rec = avskit.run_episode(scene, target, start, comps, method=spec.label,
    ...                          seed=avskit.episode_seed(0, scene.name, target.instance_id, start))
    >>> rec.method, rec.path_length == len(rec.poses) - 1
    ('pomp-be-pd', True)
    >>> avskit.summarise([rec]).n
    1

Any single component, by kind and name, with options checked like the CLI's::

    >>> det = avskit.create_component("detector", "sim", precision=0.8, recall=0.5)
    >>> det.options.precision
    0.8
    >>> avskit.create_component("belief", "explore", n_particles=10.7)
    Traceback (most recent call last):
    ...
    avskit.errors.OptionError: option explore.n_particles must be int, got 10.7 (float)
"""
from __future__ import annotations

from typing import Any, Iterable

from avskit.episode.runner import Components
from avskit.errors import AvskitError
from avskit.interfaces import SLOTS
from avskit.episode.methods import DEFAULT_METHOD, MethodSpec, resolve_method
from avskit.registry import get_registry
from avskit.scene import Scene
from avskit.scene.names import BENCHMARK_SCENES, DIFFICULTIES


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
    import difflib

    close = difflib.get_close_matches(name, known, n=3)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise AvskitError(f"unknown scene {name!r}; known scenes: {', '.join(known) or '(none)'}, and "
                      "easy-N / medium-N / hard-N (any N: a synthetic scene of that seed), syn_easy_1-N ... "
                      "(a benchmark scene's settings with seed N); AVD scenes "
                      f"(Home_005_2 ...) need --dataset-root{hint}")




def create_component(kind: str, name: str, /, **options: Any):
    """A new component of ``kind`` (``planner``, ``belief``, ``termination``, ``docking``,
    ``detector``, ``scene_source``) named ``name`` (or ``DIST:NAME`` when two plugins
    provide it), its options given as keyword arguments.

    Options are checked as on the command line: an unknown name, a wrong type (``True``
    for a float, ``10.7`` for an int) or a bad value raises
    :class:`~avskit.errors.OptionError`; an unknown component raises
    :class:`~avskit.errors.UnknownComponentError`. Strings are converted like
    ``-o NAME=VALUE``.
    """
    return get_registry().create(kind, name, options)


def build_components(method: str | MethodSpec = DEFAULT_METHOD, *, detector: str = "gt",
                     belief: str | None = None, termination: str | None = None,
                     docking: str | None = None, planner: str | None = None,
                     options: dict[str, dict[str, Any]] | None = None,
                     labels: dict[str, dict[str, str]] | None = None) -> tuple[MethodSpec, Components]:
    """Instantiate a method's components; any part overrides the preset's.

    ``options`` maps a slot (``planner``, ``belief``, ``termination``, ``docking``,
    ``detector``) to that component's options (strings or typed values, checked as in
    :func:`create_component`); an unknown slot is an error. ``labels`` maps a slot to
    {option: what the user typed}, so that errors name the CLI flag (``--sims``).
    """
    spec = resolve_method(method) if isinstance(method, str) else method
    spec = spec.with_overrides(belief=belief, termination=termination, docking=docking, planner=planner)
    reg = get_registry()
    opts = dict(options or {})
    bad = [k for k in opts if k not in SLOTS]
    if bad:
        raise AvskitError(f"unknown slot {bad[0]!r} in options; slots: {', '.join(SLOTS)}")
    labels = labels or {}
    names = {"planner": spec.planner, "belief": spec.belief, "termination": spec.termination,
             "docking": spec.docking, "detector": detector}
    for slot, preset in spec.preset_options().items():  # the preset's options, under the caller's
        opts[slot] = {**preset, **dict(opts.get(slot) or {})}
    built = {slot: reg.create(slot, names[slot], opts.get(slot), labels=labels.get(slot)) for slot in SLOTS}
    return spec, Components(**built)


#: how a benchmark group is written in ``--scenes`` (a bare name is always one scene)
GROUP_PREFIX = "benchmark:"


def resolve_scene_names(text: str | Iterable[str], dataset_root: str | None = None) -> list[str]:
    """``a,b`` → those scenes; ``benchmark`` → all 8 benchmark scenes;
    ``benchmark:easy|medium|hard`` → that difficulty's benchmark scenes (AVD scans with a
    dataset root, synthetic otherwise).

    A bare name is one scene, the same one ``avskit search --scene`` runs: ``easy`` is the
    quick synthetic scene, ``hard-3`` a quick scene with seed 3, ``syn_easy_1`` a benchmark
    scene.
    """
    items = [s.strip() for s in (text.split(",") if isinstance(text, str) else text)]
    table = BENCHMARK_SCENES["avd"] if dataset_root else synthetic_benchmark()
    out: list[str] = []
    for item in items:
        if not item:
            continue
        if item == "benchmark":
            names = [n for d in DIFFICULTIES for n in table[d]]
        elif item.startswith(GROUP_PREFIX):
            group = item[len(GROUP_PREFIX):]
            if group not in table:
                raise AvskitError(f"unknown benchmark group {item!r}; known: benchmark, "
                                  + ", ".join(GROUP_PREFIX + d for d in DIFFICULTIES))
            names = list(table[group])
        else:
            names = [item]
        out += [n for n in names if n not in out]
    if not out:
        raise AvskitError("no scenes given (--scenes a,b | benchmark | benchmark:easy|medium|hard)")
    return out


def synthetic_benchmark() -> dict[str, tuple[str, ...]]:
    """The synthetic source's own benchmark list (``benchmark: True``), else the constants."""
    try:
        listed = get_registry().create("scene_source", "synthetic").list_scenes()
        table: dict[str, list[str]] = {}
        for s in listed:
            if s.get("benchmark") and s.get("difficulty") in DIFFICULTIES:
                table.setdefault(s["difficulty"], []).append(s["name"])
        if all(table.get(d) for d in DIFFICULTIES):
            return {d: tuple(table[d]) for d in DIFFICULTIES}
    except Exception:  # no synthetic source: the documented names
        pass
    return BENCHMARK_SCENES["synthetic"]
