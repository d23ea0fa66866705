"""Plugin discovery and the component registry.

Plugins are found through the ``avskit`` entry-point group (built-ins included) and
loaded lazily on the first lookup. ``AVSKIT_LOAD_PLUGINS=a,b`` loads only those entry
points (an empty value loads none); ``AVSKIT_BLOCK_PLUGINS=a,b`` skips some;
``AVSKIT_TRACE_PLUGINS=1`` prints every registration to stderr. A plugin that fails to
import or to register is recorded (name, distribution, error) and skipped.
"""
from __future__ import annotations

import dataclasses
import difflib
import importlib.metadata as md
import os
import sys
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pluggy

from . import hookspecs
from .errors import AvskitError, OptionError, UnknownComponentError
from .interfaces import COMPONENT_KINDS, Component

KIND_LABELS = {
    "scene_source": "scene source", "detector": "detector", "belief": "belief",
    "termination": "termination", "docking": "docking", "planner": "planner",
}


@dataclass(frozen=True)
class Entry:
    """A registered component class and who provided it."""

    kind: str
    name: str
    cls: type
    plugin: str
    distribution: str
    version: str


@dataclass(frozen=True)
class Failure:
    """A plugin (or one registration) that could not be loaded."""

    plugin: str
    distribution: str
    error: str
    kind: str = ""
    name: str = ""


@dataclass
class Registry:
    """Components by kind and name; build one with :func:`get_registry`."""

    pm: pluggy.PluginManager = field(default_factory=lambda: _new_manager())
    entries: dict[str, dict[str, Entry]] = field(default_factory=lambda: {k: {} for k in COMPONENT_KINDS})
    failures: list[Failure] = field(default_factory=list)
    _plugin_dist: dict[str, tuple[str, str]] = field(default_factory=dict)

    # -- loading -----------------------------------------------------------------------
    def load_entry_points(self, group: str = hookspecs.PROJECT) -> None:
        only = os.environ.get("AVSKIT_LOAD_PLUGINS")
        allowed = None if only is None else {s.strip() for s in only.split(",") if s.strip()}
        blocked = {s.strip() for s in os.environ.get("AVSKIT_BLOCK_PLUGINS", "").split(",") if s.strip()}
        for ep in sorted(md.entry_points(group=group), key=lambda e: e.name):
            dist = ep.dist.name if ep.dist is not None else "?"
            version = ep.dist.version if ep.dist is not None else "?"
            if (allowed is not None and ep.name not in allowed) or ep.name in blocked:
                continue
            if ep.name in self._plugin_dist:
                continue
            try:
                module = ep.load()
            except Exception as exc:  # a broken plugin must not break the others
                self.failures.append(Failure(ep.name, dist, f"import failed: {type(exc).__name__}: {exc}"))
                continue
            self.add_plugin(module, ep.name, dist, version)

    def add_plugin(self, plugin: Any, name: str, distribution: str = "(in-process)",
                   version: str = "") -> None:
        """Register a plugin object (module or instance with hookimpls) and collect its components."""
        try:
            self.pm.register(plugin, name=name)
            self.pm.check_pending()
        except Exception as exc:
            if self.pm.is_registered(plugin):
                self.pm.unregister(plugin)
            self.failures.append(Failure(name, distribution, f"registration failed: {exc}"))
            return
        self._plugin_dist[name] = (distribution, version)
        for hook_name, kind in hookspecs.HOOK_KINDS.items():
            for impl in getattr(self.pm.hook, hook_name).get_hookimpls():
                if impl.plugin is not plugin:
                    continue
                try:
                    impl.function(register=self._registrar(kind, name, distribution, version))
                except Exception as exc:
                    self.failures.append(Failure(name, distribution, f"{hook_name} raised "
                                                 f"{type(exc).__name__}: {exc}", kind))

    def remove_plugin(self, name: str) -> None:
        """Unregister a plugin and every component it provided (tests use this in ``finally``)."""
        plugin = self.pm.get_plugin(name)
        if plugin is not None:
            self.pm.unregister(plugin)
        self._plugin_dist.pop(name, None)
        for kind in self.entries:
            self.entries[kind] = {n: e for n, e in self.entries[kind].items() if e.plugin != name}
        self.failures = [f for f in self.failures if f.plugin != name]

    def _registrar(self, kind: str, plugin: str, dist: str, version: str):
        base = COMPONENT_KINDS[kind]

        def register(cls: type) -> None:
            cname = getattr(cls, "name", "")
            problem = None
            if not isinstance(cls, type) or not issubclass(cls, base):
                problem = f"{cls!r} is not a subclass of {base.__name__}"
            elif not cname or not isinstance(cname, str):
                problem = f"{cls.__name__} has no name"
            elif cname in self.entries[kind]:
                other = self.entries[kind][cname]
                problem = (f"duplicate {KIND_LABELS[kind]} name {cname!r} "
                           f"(already provided by {other.plugin} from {other.distribution})")
            if problem:
                self.failures.append(Failure(plugin, dist, problem, kind, str(cname)))
                return
            self.entries[kind][cname] = Entry(kind, cname, cls, plugin, dist, version)
            if os.environ.get("AVSKIT_TRACE_PLUGINS"):
                print(f"avskit: {plugin} registered {KIND_LABELS[kind]} {cname!r}", file=sys.stderr)

        return register

    # -- lookup ------------------------------------------------------------------------
    def names(self, kind: str) -> list[str]:
        return sorted(self.entries[kind])

    def get(self, kind: str, name: str) -> Entry:
        """The entry for ``name``; :class:`UnknownComponentError` listing the known names."""
        table = self.entries[kind]
        if name in table:
            return table[name]
        label = KIND_LABELS[kind]
        known = ", ".join(sorted(table)) or "(none)"
        close = difflib.get_close_matches(name, list(table), n=3)
        hint = f" Did you mean {', '.join(close)}?" if close else ""
        failed = [f for f in self.failures if f.name == name or (not f.name and f.kind in ("", kind))]
        extra = ""
        if failed:
            extra = " Plugins that failed to load: " + "; ".join(f"{f.plugin} ({f.error})" for f in failed)
        raise UnknownComponentError(f"unknown {label} {name!r}; known {label}s: {known}.{hint}{extra}")

    def create(self, kind: str, name: str, options: dict[str, Any] | None = None) -> Component:
        """Instantiate ``name`` with options given as a dict of strings or typed values."""
        entry = self.get(kind, name)
        opts = parse_options(entry.cls, options or {})
        return entry.cls(opts)


def _new_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    return pm


def _convert(value: Any, typ: Any, label: str) -> Any:
    if not isinstance(value, str):
        return value
    origin = typing.get_origin(typ)
    args = [a for a in typing.get_args(typ) if a is not type(None)]
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)) and args:
        if value.lower() in ("none", "null", ""):
            return None
        return _convert(value, args[0], label)
    try:
        if typ is bool:
            low = value.lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError(value)
        if typ is int:
            return int(value)
        if typ is float:
            return float(value)
        if typ is Path:
            return Path(value)
        if origin in (tuple, list):
            inner = args[0] if args else str
            return tuple(_convert(v, inner, label) for v in value.split(",") if v)
    except ValueError:
        raise OptionError(f"option {label}: cannot read {value!r} as {getattr(typ, '__name__', typ)}") from None
    return value


def parse_options(cls: type, values: dict[str, Any]) -> Any:
    """Build ``cls.Options`` from ``values`` (strings from ``-o NAME=VALUE`` are converted)."""
    opt_cls = getattr(cls, "Options", None)
    if opt_cls is None or not dataclasses.is_dataclass(opt_cls):
        if values:
            raise OptionError(f"{cls.name} takes no options, got {', '.join(values)}")
        return None
    hints = typing.get_type_hints(opt_cls)
    fields = {f.name: f for f in dataclasses.fields(opt_cls)}
    unknown = [k for k in values if k not in fields]
    if unknown:
        known = ", ".join(fields) or "(none)"
        raise OptionError(f"unknown option {unknown[0]!r} for {cls.name}; its options: {known}")
    kwargs = {k: _convert(v, hints.get(k, str), f"{cls.name}.{k}") for k, v in values.items()}
    try:
        return opt_cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise OptionError(f"bad options for {cls.name}: {exc}") from None


def parse_option_pairs(pairs: list[str] | None) -> dict[str, str]:
    """``["a=1", "b=x"]`` → ``{"a": "1", "b": "x"}`` (the CLI's repeatable ``-o``)."""
    out: dict[str, str] = {}
    for p in pairs or []:
        if "=" not in p:
            raise OptionError(f"option {p!r} must be NAME=VALUE")
        k, v = p.split("=", 1)
        out[k.strip()] = v.strip()
    return out


_REGISTRY: Registry | None = None


def get_registry() -> Registry:
    """The process-wide registry, loading entry points on first use."""
    global _REGISTRY
    if _REGISTRY is None:
        reg = Registry()
        reg.load_entry_points()
        _REGISTRY = reg
    return _REGISTRY


def reset_registry() -> None:
    """Forget the loaded registry (tests; after installing a plugin at run time)."""
    global _REGISTRY
    _REGISTRY = None


__all__ = ["Entry", "Failure", "Registry", "get_registry", "reset_registry", "parse_options",
           "parse_option_pairs", "AvskitError"]
