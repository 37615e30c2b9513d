"""The import layers of docs/design.md: imports point down, the core never imports mrta_plugins.

Every file of the core package ``mrta`` is parsed with ``ast`` (nothing is imported), and every
import it makes of mrta or mrta_plugins is checked: ``import`` and ``from ... import``
statements anywhere (in functions and ``TYPE_CHECKING`` blocks too, relative ones resolved), and
dynamic imports by a literal name (``importlib.import_module``, ``__import__``,
``importlib.resources.files``, ``importlib.util.find_spec``; an f-string counts by its literal
start). A known violation is one ``xfail(strict=True)`` pair in KNOWN, with the reason; when it
is fixed, the strict xfail fails until its entry is removed.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "mrta"

#: The layers, top to bottom (docs/design.md, "Layers"): a module imports modules of its own
#: layer or of layers below it, never above.
LAYERS: list[tuple[str, tuple[str, ...]]] = [
    ("faces", ("mrta.cli", "mrta.commands", "mrta.bench", "mrta.analysis", "mrta.episode_plot")),
    ("learning", ("mrta.rl",)),
    ("env", ("mrta.env",)),
    ("play", ("mrta.allocator", "mrta.simulate", "mrta.exact")),
    ("checkers", ("mrta.testing",)),
    ("registry", ("mrta.plugins",)),
    ("rules", ("mrta.problems",)),
    ("contracts", ("mrta.interfaces", "mrta.hookspecs")),
    (
        "data",
        (
            "mrta.scenario",
            "mrta.files",
            "mrta.memory",
            "mrta.progress",
            "mrta.features",
            "mrta.bigraph",
            "mrta.instances",
        ),
    ),
]
#: mrta.nn, the network blocks shared by learned plugins, stands apart: it imports only the
#: data and contracts layers (the state Protocols it types against) and itself, and only
#: mrta.rl (and plugins) import it.
NN = "mrta.nn"
NN_IMPORTS = ("data", "contracts")
NN_IMPORTERS = ("mrta.rl", NN)
#: The package root re-exports the public API; it is not a layer: it may import anything, and
#: only the faces may import it (everything else imports the module that defines a name).
PACKAGE = "mrta"

#: Known violations: (importer, imported) -> why, for the lead to fix.
KNOWN: dict[tuple[str, str], str] = {}

RANK = {prefix: rank for rank, (_, prefixes) in enumerate(LAYERS) for prefix in prefixes}
LAYER_NAME = {prefix: name for name, prefixes in LAYERS for prefix in prefixes}
DYNAMIC = {"import_module", "__import__", "files", "find_spec"}


def _module(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


MODULES = {_module(p): p for p in sorted(CORE.rglob("*.py"))}


def _prefix(module: str) -> str | None:
    """The table entry ``module`` falls under (the longest matching prefix)."""
    best = None
    for prefix in [*RANK, NN]:
        if (module == prefix or module.startswith(prefix + ".")) and (
            best is None or len(prefix) > len(best)
        ):
            best = prefix
    return best


def _literal_start(node: ast.AST) -> str | None:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value.rstrip(".")  # also the literal start of an f-string, seen alone
    if isinstance(node, ast.JoinedStr) and node.values:
        first = node.values[0]
        if isinstance(first, ast.Constant) and isinstance(first.value, str):
            return first.value.rstrip(".")
    return None


def _imports(module: str, path: Path) -> set[str]:
    """The mrta / mrta_plugins modules that ``module`` imports."""
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = package.split(".")
                parent = parent[: len(parent) - node.level + 1]
                base = ".".join([*parent, base] if base else parent)
            for alias in node.names:  # `from mrta import plugins` imports mrta.plugins
                sub = f"{base}.{alias.name}"
                names.append(sub if sub in MODULES else base)
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name in DYNAMIC:  # every literal name in the argument (`a or f"mrta..."`)
                names = [t for part in ast.walk(node.args[0]) if (t := _literal_start(part))]
        found.update(
            n for n in names if n.split(".")[0] in (PACKAGE, "mrta_plugins") and n != module
        )
    return found


EDGES = sorted({(m, i) for m, p in MODULES.items() for i in _imports(m, p)} | set(KNOWN))


def _broken_rule(importer: str, imported: str) -> str | None:
    """Why ``importer`` may not import ``imported`` (None: it may)."""
    if imported.split(".")[0] == "mrta_plugins":
        return "the core never imports mrta_plugins (the built-ins come in through entry points)"
    if importer == PACKAGE:
        return None
    source = _prefix(importer)
    if imported == PACKAGE:
        if source is not None and LAYER_NAME.get(source) == "faces":
            return None
        return "only the faces import the package root; import the defining module instead"
    target = _prefix(imported)
    if target is None:
        return f"{imported} is in no layer of the table"
    if target == NN:
        if _prefix(importer) in NN_IMPORTERS:
            return None
        return "mrta.nn is imported only by mrta.rl (and plugins)"
    if source == NN:
        if LAYER_NAME[target] in NN_IMPORTS:
            return None
        return f"mrta.nn imports only the {' and '.join(NN_IMPORTS)} layers"
    if source is None:
        return f"{importer} is in no layer of the table"
    if RANK[target] > RANK[source] or LAYER_NAME[target] == LAYER_NAME[source]:
        return None
    return (
        f"{LAYER_NAME[source]} ({importer}) may not import {LAYER_NAME[target]}: imports point down"
    )


def _param(edge: tuple[str, str]):
    marks = []
    if edge in KNOWN:
        marks.append(pytest.mark.xfail(strict=True, reason=KNOWN[edge]))
    return pytest.param(*edge, id=f"{edge[0]}->{edge[1]}", marks=marks)


def test_every_core_module_has_a_layer():
    missing = [m for m in MODULES if m != PACKAGE and _prefix(m) is None]
    assert not missing, f"add these modules to the table of docs/design.md and LAYERS: {missing}"


def test_the_parser_sees_every_kind_of_import(tmp_path):
    """The checker itself can fail: it finds plain, relative, lazy and dynamic imports."""
    source = tmp_path / "mrta" / "scenario.py"
    source.parent.mkdir()
    source.write_text(
        "import importlib\n"
        "from . import allocator\n"
        "def f():\n"
        "    import mrta.rl.train\n"
        "    importlib.import_module('mrta_plugins.bigmrta')\n"
        "    return importlib.resources.files(None or f'mrta_plugins.{f}')\n"
    )
    found = _imports("mrta.scenario", source)
    assert found == {"mrta.allocator", "mrta.rl.train", "mrta_plugins.bigmrta", "mrta_plugins"}
    assert _broken_rule("mrta.scenario", "mrta.allocator") is not None
    assert "mrta_plugins" in (_broken_rule("mrta.scenario", "mrta_plugins") or "")
    assert _broken_rule("mrta.allocator", "mrta.scenario") is None
    assert _broken_rule("mrta.env", "mrta.nn.gcaps") is not None
    assert _broken_rule("mrta.rl.train", "mrta.nn.gcaps") is None


@pytest.mark.parametrize(("importer", "imported"), [_param(e) for e in EDGES])
def test_imports_point_down(importer, imported):
    if (importer, imported) in KNOWN and imported not in _imports(importer, MODULES[importer]):
        return  # fixed: the strict xfail fails, so that its KNOWN entry gets removed
    assert _broken_rule(importer, imported) is None, _broken_rule(importer, imported)
