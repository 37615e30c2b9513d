"""The plugin registry: loads the entry-point group ``mrta`` through pluggy.

``MRTA_LOAD_PLUGINS`` chooses what loads: unset loads every installed plugin; a comma-separated
list of entry-point names loads only those; an empty value loads none. A plugin that fails to
import gives one warning naming it, and the rest works.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any

import pluggy

from mrta import hookspecs

GROUP = "mrta"
KINDS = ("problem", "incentive", "matcher", "policy")
_HOOKS = {
    "problem": "register_problems",
    "incentive": "register_incentives",
    "matcher": "register_matchers",
    "policy": "register_policies",
}


@dataclass(frozen=True)
class Entry:
    """One registered component."""

    name: str
    kind: str
    factory: Callable[..., Any]
    plugin: str  # the entry-point (plugin module) name
    package: str  # the distribution that provides it
    version: str


class Registry:
    """Components by kind and name, loaded from plugins."""

    def __init__(self) -> None:
        self.manager = pluggy.PluginManager("mrta")
        self.manager.add_hookspecs(hookspecs)
        self.entries: dict[str, dict[str, Entry]] = {kind: {} for kind in KINDS}
        self.failed: dict[str, str] = {}

    def add_plugin(self, module: Any, plugin: str, package: str = "", version: str = "") -> None:
        """Register a plugin module (or object with hookimpls) and collect its components."""
        self.manager.register(module, name=plugin)
        for kind, hook in _HOOKS.items():
            impl = getattr(module, hook, None)
            if impl is None:
                continue

            def register(name: str, factory: Callable[..., Any], _kind: str = kind) -> None:
                if not isinstance(name, str) or not name:
                    raise ValueError(
                        f"plugin {plugin!r}: component name {name!r} must be a non-empty string"
                    )
                if name in self.entries[_kind]:
                    old = self.entries[_kind][name]
                    warnings.warn(
                        f"mrta: plugin {plugin!r} registers {_kind} {name!r} already "
                        f"registered by {old.plugin!r}; keeping the first",
                        stacklevel=2,
                    )
                    return
                self.entries[_kind][name] = Entry(name, _kind, factory, plugin, package, version)

            impl(register=register)

    def get(self, kind: str, name: str) -> Entry:
        """The component ``name`` of ``kind``; ValueError listing what is available otherwise."""
        try:
            return self.entries[kind][name]
        except KeyError:
            known = ", ".join(sorted(self.entries[kind])) or "none"
            hint = f" (plugin failed to load: {self.failed[name]})" if name in self.failed else ""
            raise ValueError(
                f"{kind} {name!r} is not installed{hint}; installed: {known}"
            ) from None

    def create(self, kind: str, name: str, **options: Any) -> Any:
        """Build the component ``name`` of ``kind`` with ``options``."""
        entry = self.get(kind, name)
        try:
            obj = entry.factory(**options)
        except TypeError as exc:
            raise ValueError(f"{kind} {name!r}: bad options {sorted(options)}: {exc}") from None
        if not getattr(obj, "name", ""):
            with contextlib.suppress(AttributeError):
                obj.name = name
        return obj

    def all(self) -> list[Entry]:
        """Every registered component, sorted by kind then name."""
        return [self.entries[k][n] for k in KINDS for n in sorted(self.entries[k])]


def _selected() -> set[str] | None:
    value = os.environ.get("MRTA_LOAD_PLUGINS")
    if value is None:
        return None
    return {name.strip() for name in value.split(",") if name.strip()}


def load_registry() -> Registry:
    """A fresh registry from the installed entry points (honouring MRTA_LOAD_PLUGINS)."""
    registry = Registry()
    selected = _selected()
    for ep in sorted(metadata.entry_points(group=GROUP), key=lambda e: e.name):
        if selected is not None and ep.name not in selected:
            continue
        package = ep.dist.name if ep.dist is not None else ""
        version = ep.dist.version if ep.dist is not None else ""
        try:
            module = ep.load()
            registry.add_plugin(module, ep.name, package, version)
        except Exception as exc:
            registry.failed[ep.name] = f"{type(exc).__name__}: {exc}"
            warnings.warn(
                f"mrta: plugin {ep.name!r} ({ep.value}) failed to load: "
                f"{type(exc).__name__}: {exc}",
                RuntimeWarning,
                stacklevel=2,
            )
    return registry


_registry: Registry | None = None


def registry() -> Registry:
    """The process-wide registry, loaded on first use."""
    global _registry
    if _registry is None:
        _registry = load_registry()
    return _registry


def reload() -> Registry:
    """Reload the registry (after installing a plugin or changing MRTA_LOAD_PLUGINS)."""
    global _registry
    importlib.invalidate_caches()
    _registry = load_registry()
    return _registry


def create(kind: str, name: str, **options: Any) -> Any:
    """Build a registered component: ``create("incentive", "bigmrta")``."""
    return registry().create(kind, name, **options)
