"""The plugin registry: loads the entry-point group ``mrta`` through pluggy.

Loading, in this order:

1. the **default plugins** (``DEFAULT_PLUGINS``: the ``collective-transport`` problem and the
   ``matchers``, so that the default matcher ``hungarian`` is always there) whatever
   ``MRTA_LOAD_PLUGINS`` says, like llm's default plugins;
2. the other **built-in** plugins (entry points of the ``mrta`` distribution itself);
3. **third-party** plugins, in entry-point name order.

``MRTA_LOAD_PLUGINS`` chooses what loads beyond the defaults: unset loads every installed
plugin; a comma-separated list of entry-point names loads only those (a name that matches no
entry point gives a warning); an empty value loads none.

Only ``@hookimpl``-decorated functions are hooks (an undecorated ``register_incentives`` in a
plugin module registers nothing) and they are fired through the plugin manager
(``pm.subset_hook_caller``: one plugin at a time, so that each component is credited to its
plugin and package). A plugin registers all or nothing: if any of its hooks raises, none of its
components is kept and it is listed in ``Registry.failed``.

Name clashes: a built-in always wins over a third party (which gets a warning); two third
parties registering the same name of one kind make that name unusable (``get`` raises an error
naming both packages) unless the user chooses one, with ``MRTA_LOAD_PLUGINS`` or with
``MRTA_PREFER=NAME=PACKAGE[,NAME=PACKAGE...]``.
"""

from __future__ import annotations

import contextlib
import inspect
import os
import types
import typing
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import pluggy

from mrta import hookspecs

GROUP = "mrta"
KINDS = ("problem", "incentive", "matcher", "policy", "learned")
_HOOKS = {
    "problem": "register_problems",
    "incentive": "register_incentives",
    "matcher": "register_matchers",
    "policy": "register_policies",
    "learned": "register_learned",
}
#: The distribution whose entry points are the built-ins.
BUILTIN_PACKAGE = "mrta"
#: Entry points always loaded (the core's defaults depend on them).
DEFAULT_PLUGINS = ("collective-transport", "matchers")


class PluginError(ValueError):
    """A plugin failed or broke the rules: names the plugin, its package and, for a decision,
    the robot and the time. The original exception is its ``__cause__``."""


@dataclass(frozen=True)
class Entry:
    """One registered component."""

    name: str
    kind: str
    factory: Callable[..., Any]
    plugin: str  # the entry-point (plugin module) name
    package: str  # the distribution that provides it
    version: str

    @property
    def builtin(self) -> bool:
        """True for a component of mrta's own distribution."""
        return self.package == BUILTIN_PACKAGE

    @property
    def label(self) -> str:
        """``"incentive 'bigmrta' (mrta 0.1.0)"``: how errors name the component."""
        origin = f"{self.package} {self.version}".strip() or self.plugin
        return f"{self.kind} {self.name!r} ({origin})"

    def option_names(self) -> frozenset[str] | None:
        """The keyword options its factory takes; None when it takes any (``**kwargs``)."""
        params = _parameters(self.factory)
        return None if params is None else frozenset(params)

    def provenance(self) -> dict[str, str]:
        """``{"kind", "name", "plugin", "package", "version"}``: what traces and rows record."""
        return {
            "kind": self.kind,
            "name": self.name,
            "plugin": self.plugin,
            "package": self.package,
            "version": self.version,
        }


class Registry:
    """Components by kind and name, loaded from plugins."""

    def __init__(self, prefer: Mapping[str, str] | None = None) -> None:
        self.manager = pluggy.PluginManager(GROUP)
        self.manager.add_hookspecs(hookspecs)
        self.entries: dict[str, dict[str, Entry]] = {kind: {} for kind in KINDS}
        #: plugin name -> why it failed to load or register.
        self.failed: dict[str, str] = {}
        #: (kind, name) -> the clashing third-party entries, when no choice was made.
        self.clashes: dict[tuple[str, str], list[Entry]] = {}
        #: component name -> the package the user prefers for it (MRTA_PREFER).
        self.prefer = dict(prefer or {})

    def add_plugin(
        self, module: Any, plugin: str, package: str = "", version: str = ""
    ) -> list[Entry]:
        """Register a plugin module (or object with ``@hookimpl`` functions), all or nothing.

        Returns the components it registered. Raises ValueError (and registers nothing) when
        a hook raises, registers a bad name, or implements a hook that does not exist.
        """
        try:
            self.manager.register(module, name=plugin)
        except ValueError as exc:  # a name already in use, or the same object twice
            raise ValueError(f"plugin {plugin!r}: {exc}") from None
        except pluggy.PluginValidationError as exc:
            raise ValueError(f"plugin {plugin!r}: {exc}") from None
        staged: list[Entry] = []
        try:
            self._check_hooks(module, plugin)
            others = [p for p in self.manager.get_plugins() if p is not module]
            for kind, hook in _HOOKS.items():
                caller = self.manager.subset_hook_caller(hook, remove_plugins=others)

                def register(name: str, factory: Callable[..., Any], _kind: str = kind) -> None:
                    if not isinstance(name, str) or not name:
                        raise ValueError(
                            f"plugin {plugin!r}: component name {name!r} must be a non-empty string"
                        )
                    if not callable(factory):
                        raise ValueError(
                            f"plugin {plugin!r}: {_kind} {name!r}: factory {factory!r} is not "
                            "callable"
                        )
                    if any(e.kind == _kind and e.name == name for e in staged):
                        raise ValueError(f"plugin {plugin!r} registers {_kind} {name!r} twice")
                    staged.append(Entry(name, _kind, factory, plugin, package, version))

                caller(register=register)
        except Exception as exc:
            self.manager.unregister(module, name=plugin)
            if isinstance(exc, ValueError) and str(exc).startswith(f"plugin {plugin!r}"):
                raise
            raise ValueError(
                f"plugin {plugin!r} failed while registering: {type(exc).__name__}: {exc}"
            ) from exc
        for entry in staged:
            self._keep(entry)
        return staged

    def _check_hooks(self, module: Any, plugin: str) -> None:
        """A ``@hookimpl`` whose hook (or ``specname``) is not an mrta hook is an error."""
        for impl in self.manager.get_hookcallers(module) or []:
            if impl.spec is None:
                raise ValueError(
                    f"plugin {plugin!r}: @hookimpl {impl.name!r} is not an mrta hook; the hooks "
                    f"are {', '.join(_HOOKS.values())}"
                )

    def _keep(self, entry: Entry) -> None:
        """Add ``entry`` under the clash rules of the module docstring."""
        table = self.entries[entry.kind]
        key = (entry.kind, entry.name)
        old = table.get(entry.name)
        if key in self.clashes:
            self.clashes[key].append(entry)
            return
        if old is None:
            table[entry.name] = entry
            return
        preferred = self.prefer.get(entry.name)
        if preferred is not None and preferred in (old.package, entry.package):
            if entry.package == preferred and old.package != preferred:
                table[entry.name] = entry
            return
        if old.builtin or entry.builtin:
            keep, drop = (old, entry) if old.builtin else (entry, old)
            table[entry.name] = keep
            warnings.warn(
                f"mrta: {entry.kind} {entry.name!r} of package {drop.package or drop.plugin!r} "
                f"is ignored: the built-in of the same name wins",
                RuntimeWarning,
                stacklevel=3,
            )
            return
        if old.plugin == entry.plugin:
            raise ValueError(f"plugin {entry.plugin!r} registers {entry.kind} {entry.name!r} twice")
        del table[entry.name]
        self.clashes[key] = [old, entry]

    def get(self, kind: str, name: str) -> Entry:
        """The component ``name`` of ``kind``; ValueError saying what is available otherwise."""
        if kind not in self.entries:
            raise ValueError(f"kind {kind!r} is unknown; kinds: {', '.join(KINDS)}")
        entry = self.entries[kind].get(name)
        if entry is not None:
            return entry
        raise ValueError(self.missing(kind, name))

    def missing(self, kind: str, name: str) -> str:
        """Why ``name`` of ``kind`` is not available, with what is (one line)."""
        clash = self.clashes.get((kind, name))
        if clash is not None:
            packages = " and ".join(repr(e.package or e.plugin) for e in clash)
            return (
                f"{kind} {name!r} is registered by both {packages}; choose one with "
                f"MRTA_PREFER={name}=PACKAGE or MRTA_LOAD_PLUGINS"
            )
        known = ", ".join(sorted(self.entries[kind])) or "none"
        hint = ""
        if name in self.failed:
            hint = f" (plugin failed to load: {self.failed[name]})"
        elif (selected := _selected()) is not None:
            hint = f" (MRTA_LOAD_PLUGINS={','.join(sorted(selected))!r} may leave it out)"
        return f"{kind} {name!r} is not installed{hint}; installed: {known}"

    def parse_options(self, kind: str, name: str, raw: Mapping[str, str]) -> dict[str, Any]:
        """Command-line strings -> typed option values, by the factory's signature.

        ``bool`` accepts true/false/yes/no/on/off/1/0; ``int``, ``float``, ``str``, ``Path``,
        ``Literal[...]`` and ``X | None`` ("none" or "null" gives None) are converted; an
        unannotated option is parsed as a number or a boolean when it looks like one.
        ValueError names the plugin, the option and the value.
        """
        entry = self.get(kind, name)
        params = _parameters(entry.factory)
        out: dict[str, Any] = {}
        for key, text in raw.items():
            param = _parameter(entry, params, key)
            annotation = _annotation(entry.factory, param)
            try:
                out[key] = _from_text(text, annotation)
            except ValueError as exc:
                raise ValueError(f"{kind} {name!r}: option {key}={text!r}: {exc}") from None
        return out

    def check_options(self, kind: str, name: str, options: Mapping[str, Any]) -> None:
        """ValueError naming the option when ``options`` do not fit the factory's signature."""
        entry = self.get(kind, name)
        params = _parameters(entry.factory)
        for key, value in options.items():
            param = _parameter(entry, params, key)
            annotation = _annotation(entry.factory, param)
            problem = _type_problem(value, annotation)
            if problem:
                raise ValueError(f"{kind} {name!r}: option {key}={value!r} {problem}")

    def create(self, kind: str, name: str, **options: Any) -> Any:
        """Build the component ``name`` of ``kind`` with ``options`` (checked first)."""
        entry = self.get(kind, name)
        self.check_options(kind, name, options)
        try:
            obj = entry.factory(**options)
        except ValueError as exc:  # the plugin's own check of an option value
            if str(exc).startswith(f"{kind} {name!r}"):
                raise
            raise ValueError(f"{kind} {name!r}: {exc}") from exc
        except Exception as exc:
            raise PluginError(
                f"{entry.label}: building it raised {type(exc).__name__}: {exc}"
            ) from exc
        if not getattr(obj, "name", ""):
            with contextlib.suppress(AttributeError):
                obj.name = name
        return obj

    def all(self) -> list[Entry]:
        """Every registered component, sorted by kind then name."""
        return [self.entries[k][n] for k in KINDS for n in sorted(self.entries[k])]


# ---- option signatures ---------------------------------------------------------------------
def _parameters(factory: Callable[..., Any]) -> dict[str, inspect.Parameter] | None:
    """The keyword parameters of ``factory``; None when it takes ``**kwargs`` (anything)."""
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):
        return None
    params = {}
    for p in signature.parameters.values():
        if p.kind is p.VAR_KEYWORD:
            return None
        if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
            params[p.name] = p
    return params


def _parameter(
    entry: Entry, params: dict[str, inspect.Parameter] | None, key: str
) -> inspect.Parameter | None:
    if params is None:
        return None
    if key not in params:
        known = ", ".join(params) or "none"
        raise ValueError(f"{entry.kind} {entry.name!r}: unknown option {key!r}; options: {known}")
    return params[key]


def _annotation(factory: Callable[..., Any], param: inspect.Parameter | None) -> Any:
    """The resolved annotation of ``param`` (string annotations evaluated), or Any."""
    if param is None or param.annotation is inspect.Parameter.empty:
        return Any
    annotation = param.annotation
    if isinstance(annotation, str):
        target = factory.__init__ if inspect.isclass(factory) else factory
        try:
            return typing.get_type_hints(target).get(param.name, Any)
        except Exception:
            pass
        try:  # one unresolvable annotation must not hide the others
            return eval(annotation, dict(getattr(target, "__globals__", {})))
        except Exception:
            return Any
    return annotation


def _alternatives(annotation: Any) -> tuple[Any, ...]:
    origin = typing.get_origin(annotation)
    if origin is typing.Union or origin is types.UnionType:
        return typing.get_args(annotation)
    return (annotation,)


_TRUE = {"true", "yes", "on", "1"}
_FALSE = {"false", "no", "off", "0"}


def _from_text(text: str, annotation: Any) -> Any:
    """Convert a command-line string by ``annotation`` (see ``Registry.parse_options``)."""
    if not isinstance(text, str):
        return text
    options = _alternatives(annotation)
    lowered = text.strip().lower()
    if type(None) in options and lowered in ("none", "null"):
        return None
    errors = []
    for option in options:
        if option is type(None):
            continue
        try:
            return _convert(text, lowered, option)
        except ValueError as exc:
            errors.append(str(exc))
    raise ValueError(" or ".join(errors) or "cannot be parsed")


def _convert(text: str, lowered: str, option: Any) -> Any:
    if option is Any:
        for cast in (int, float):
            try:
                return cast(text)
            except ValueError:
                pass
        if lowered in _TRUE | _FALSE:
            return lowered in _TRUE
        return text
    if typing.get_origin(option) is typing.Literal:
        for allowed in typing.get_args(option):
            if str(allowed) == text or (isinstance(allowed, str) and allowed.lower() == lowered):
                return allowed
        raise ValueError(f"must be one of {', '.join(map(repr, typing.get_args(option)))}")
    if option is bool:
        if lowered in _TRUE:
            return True
        if lowered in _FALSE:
            return False
        raise ValueError("must be true or false")
    if option is int:
        try:
            return int(text)
        except ValueError:
            raise ValueError("must be an integer") from None
    if option is float:
        try:
            return float(text)
        except ValueError:
            raise ValueError("must be a number") from None
    if option in (str, Path) or (inspect.isclass(option) and issubclass(option, os.PathLike)):
        return text if option is str else Path(text)
    return text  # a type we cannot build from text: the factory checks it


def _type_problem(value: Any, annotation: Any) -> str:
    """'' when ``value`` fits ``annotation`` (loosely), else what is wrong."""
    for option in _alternatives(annotation):
        if option is Any or option is typing.Any:
            return ""
        if option is type(None):
            if value is None:
                return ""
            continue
        if typing.get_origin(option) is typing.Literal:
            if value in typing.get_args(option):
                return ""
            continue
        if option is bool:
            if isinstance(value, bool):
                return ""
            continue
        if option is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return ""
            if _is_numpy_integer(value):
                return ""
            continue
        if option is float:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return ""
            if _is_numpy_number(value):
                return ""
            continue
        if option is str:
            if isinstance(value, str):
                return ""
            continue
        return ""  # a type this check does not know: the factory checks it
    expected = " | ".join(_type_name(o) for o in _alternatives(annotation))
    return f"must be {expected}, not {type(value).__name__}"


def _is_numpy_integer(value: Any) -> bool:
    import numpy as np

    return isinstance(value, np.integer)


def _is_numpy_number(value: Any) -> bool:
    import numpy as np

    return isinstance(value, (np.integer, np.floating))


def _type_name(option: Any) -> str:
    if option is type(None):
        return "None"
    if typing.get_origin(option) is typing.Literal:
        return "one of " + ", ".join(map(repr, typing.get_args(option)))
    return getattr(option, "__name__", str(option))


# ---- loading ---------------------------------------------------------------------------------
def _selected() -> set[str] | None:
    value = os.environ.get("MRTA_LOAD_PLUGINS")
    if value is None:
        return None
    return {name.strip() for name in value.split(",") if name.strip()}


def _preferences() -> dict[str, str]:
    """``MRTA_PREFER=NAME=PACKAGE,...`` -> {name: package}; ValueError naming a bad item."""
    value = os.environ.get("MRTA_PREFER", "")
    out = {}
    for item in filter(None, (part.strip() for part in value.split(","))):
        name, sep, package = item.partition("=")
        if not sep or not name.strip() or not package.strip():
            raise ValueError(f"MRTA_PREFER: {item!r} must be NAME=PACKAGE")
        out[name.strip()] = package.strip()
    return out


def load_registry() -> Registry:
    """A fresh registry from the installed entry points (see the module docstring)."""
    registry = Registry(prefer=_preferences())
    selected = _selected()
    points = list(metadata.entry_points(group=GROUP))

    def order(ep: metadata.EntryPoint) -> tuple[int, str]:
        package = ep.dist.name if ep.dist is not None else ""
        if ep.name in DEFAULT_PLUGINS and package == BUILTIN_PACKAGE:
            return (0, ep.name)
        return (1 if package == BUILTIN_PACKAGE else 2, ep.name)

    if selected is not None:
        unknown = selected - {ep.name for ep in points}
        if unknown:
            warnings.warn(
                f"mrta: MRTA_LOAD_PLUGINS names {', '.join(sorted(unknown))!s}, which match no "
                f"installed plugin; installed: {', '.join(sorted({ep.name for ep in points}))}",
                RuntimeWarning,
                stacklevel=2,
            )
    for ep in sorted(points, key=order):
        package = ep.dist.name if ep.dist is not None else ""
        version = ep.dist.version if ep.dist is not None else ""
        default = ep.name in DEFAULT_PLUGINS and package == BUILTIN_PACKAGE
        if selected is not None and ep.name not in selected and not default:
            continue
        try:
            module = ep.load()
            registry.add_plugin(module, ep.name, package, version)
        except Exception as exc:  # any failure of a plugin is reported, not fatal
            registry.failed[ep.name] = f"{type(exc).__name__}: {exc}"
            warnings.warn(
                f"mrta: plugin {ep.name!r} ({ep.value}) failed to load: {type(exc).__name__}: "
                f"{exc}",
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


def create(kind: str, name: str, **options: Any) -> Any:
    """Build a registered component: ``create("incentive", "bigmrta")``."""
    return registry().create(kind, name, **options)
