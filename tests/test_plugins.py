"""Plugins: entry points, MRTA_LOAD_PLUGINS, failing plugins and a downstream plugin."""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Literal

import pytest

from mrta import plugins
from mrta.hookspecs import hookimpl

ROOT = Path(__file__).resolve().parents[1]
MRTA = [sys.executable, "-m", "mrta.cli"]


def _cli(*args, env=None):
    full = dict(os.environ, **(env or {}))
    return subprocess.run([*MRTA, *args], capture_output=True, text=True, env=full, check=False)


def test_builtins_are_listed():
    names = {(e.name, e.kind) for e in plugins.load_registry().all()}
    assert {
        ("bigmrta", "incentive"),
        ("feasrnd", "policy"),
        ("hungarian", "matcher"),
        ("networkx", "matcher"),
        ("collective-transport", "problem"),
    } <= names


def test_plugins_command_lists_name_kind_package_version():
    out = _cli("plugins", "--json")
    assert out.returncode == 0, out.stderr
    rows = {r["name"]: r for r in json.loads(out.stdout)}
    assert rows["bigmrta"]["kind"] == "incentive" and rows["bigmrta"]["package"] == "mrta"
    assert rows["hungarian"]["version"]
    text = _cli("plugins").stdout
    assert text.splitlines()[0].split() == ["name", "kind", "package", "version"]


def test_load_plugins_env_var(monkeypatch):
    monkeypatch.setenv("MRTA_LOAD_PLUGINS", "feasrnd")
    reg = plugins.load_registry()
    assert set(reg.entries["policy"]) == {"feasrnd"} and not reg.entries["incentive"]
    monkeypatch.setenv("MRTA_LOAD_PLUGINS", "")
    reg = plugins.load_registry()
    # The defaults always load: the core's default problem and matcher are always there.
    assert {(e.kind, e.name) for e in reg.all()} == {
        ("problem", "collective-transport"),
        ("matcher", "hungarian"),
        ("matcher", "scipy"),
        ("matcher", "dynamic"),
        ("matcher", "networkx"),
    }
    with pytest.raises(ValueError, match="MRTA_LOAD_PLUGINS"):
        reg.get("incentive", "bigmrta")


def test_a_name_in_load_plugins_that_matches_nothing_warns(monkeypatch):
    monkeypatch.setenv("MRTA_LOAD_PLUGINS", "bigmrta,no-such-plugin")
    with pytest.warns(RuntimeWarning, match="no-such-plugin.*match no installed plugin"):
        reg = plugins.load_registry()
    assert "bigmrta" in reg.entries["incentive"]


def test_failing_plugin_warns_once_and_the_rest_works(monkeypatch):
    from importlib import metadata

    real = metadata.entry_points

    def with_broken(**kwargs):
        eps = list(real(**kwargs))
        broken = metadata.EntryPoint("broken", "mrta_no_such_module_xyz", "mrta")
        return [*eps, broken]

    monkeypatch.setattr(metadata, "entry_points", with_broken)
    with pytest.warns(RuntimeWarning, match="plugin 'broken'.*failed to load") as record:
        reg = plugins.load_registry()
    assert len([w for w in record if "broken" in str(w.message)]) == 1
    assert "bigmrta" in reg.entries["incentive"]
    with pytest.raises(ValueError, match="plugin failed to load"):
        reg.get("incentive", "broken")


def test_plugin_raising_at_import_leaves_others_usable(tmp_path, monkeypatch):
    (tmp_path / "mrta_raises_xyz.py").write_text("raise RuntimeError('boom at import')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    from importlib import metadata

    real = metadata.entry_points
    monkeypatch.setattr(
        metadata,
        "entry_points",
        lambda **kw: [*real(**kw), metadata.EntryPoint("raises", "mrta_raises_xyz", "mrta")],
    )
    with pytest.warns(RuntimeWarning, match="boom at import"):
        reg = plugins.load_registry()
    assert reg.create("policy", "feasrnd") is not None


def test_a_module_object_registers_components():
    class Mod:
        @staticmethod
        @hookimpl
        def register_matchers(register):
            register("mine", lambda: "matcher")

    reg = plugins.Registry()
    reg.add_plugin(Mod, "mine")
    assert reg.create("matcher", "mine") == "matcher"


def test_an_undecorated_function_is_not_a_hook():
    class Mod:
        @staticmethod
        def register_matchers(register):  # no @hookimpl: registers nothing
            register("sneaky", lambda: "matcher")

    reg = plugins.Registry()
    assert reg.add_plugin(Mod, "undecorated") == []
    assert "sneaky" not in reg.entries["matcher"]


def test_hookimpl_specname_is_honoured_and_unknown_hooks_refused():
    class Named:
        @staticmethod
        @hookimpl(specname="register_matchers")
        def my_matchers(register):
            register("named", lambda: "matcher")

    reg = plugins.Registry()
    reg.add_plugin(Named, "named")
    assert reg.create("matcher", "named") == "matcher"

    class Typo:
        @staticmethod
        @hookimpl
        def register_matcher(register):  # not a hook of mrta
            register("typo", lambda: "matcher")

    with pytest.raises(ValueError, match="'register_matcher' is not an mrta hook"):
        reg.add_plugin(Typo, "typo")
    assert "typo" not in reg.entries["matcher"]


def test_a_plugin_registers_all_or_nothing():
    class HalfWay:
        @staticmethod
        @hookimpl
        def register_matchers(register):
            register("first", lambda: "matcher")
            raise RuntimeError("boom half-way")

    reg = plugins.Registry()
    with pytest.raises(ValueError, match=r"plugin 'half'.*RuntimeError: boom half-way"):
        reg.add_plugin(HalfWay, "half")
    assert "first" not in reg.entries["matcher"]
    assert reg.manager.get_plugin("half") is None


def _plugin(kind_hook, name, factory):
    ns = {}

    @hookimpl(specname=kind_hook)
    def hook(register):
        register(name, factory)

    ns[kind_hook] = staticmethod(hook)
    return type("P", (), ns)


def test_builtins_win_over_third_parties_and_third_party_clashes_are_errors():
    reg = plugins.Registry()
    reg.add_plugin(_plugin("register_matchers", "m", lambda: "builtin"), "core", "mrta", "1")
    with pytest.warns(RuntimeWarning, match="'m' of package 'evil'.*built-in.*wins"):
        reg.add_plugin(_plugin("register_matchers", "m", lambda: "evil"), "aaa", "evil", "9")
    assert reg.create("matcher", "m") == "builtin"
    reg.add_plugin(_plugin("register_matchers", "x", lambda: "one"), "p1", "pkg-one", "1")
    reg.add_plugin(_plugin("register_matchers", "x", lambda: "two"), "p2", "pkg-two", "1")
    with pytest.raises(ValueError, match=r"both 'pkg-one' and 'pkg-two'.*MRTA_PREFER=x=PACKAGE"):
        reg.get("matcher", "x")
    chosen = plugins.Registry(prefer={"x": "pkg-two"})
    chosen.add_plugin(_plugin("register_matchers", "x", lambda: "one"), "p1", "pkg-one", "1")
    chosen.add_plugin(_plugin("register_matchers", "x", lambda: "two"), "p2", "pkg-two", "1")
    assert chosen.create("matcher", "x") == "two"


def test_an_entry_point_sorting_first_cannot_take_over_a_builtin(monkeypatch, tmp_path):
    (tmp_path / "mrta_takeover_xyz.py").write_text(
        "from mrta.hookspecs import hookimpl\n"
        "@hookimpl\n"
        "def register_incentives(register):\n"
        "    register('bigmrta', lambda: None)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    from importlib import metadata

    real = metadata.entry_points
    monkeypatch.setattr(
        metadata,
        "entry_points",
        lambda **kw: [metadata.EntryPoint("aaa", "mrta_takeover_xyz", "mrta"), *real(**kw)],
    )
    with pytest.warns(RuntimeWarning, match="built-in of the same name wins"):
        reg = plugins.load_registry()
    assert reg.get("incentive", "bigmrta").package == "mrta"


def test_options_are_checked_against_the_signature():
    reg = plugins.load_registry()
    with pytest.raises(ValueError, match=r"option alpha='550' must be float"):
        reg.create("incentive", "bigmrta", alpha="550")
    with pytest.raises(ValueError, match="unknown option 'colour'"):
        reg.create("incentive", "bigmrta", colour=1)
    assert reg.parse_options("incentive", "bigmrta", {"alpha": "100"}) == {"alpha": 100.0}
    with pytest.raises(ValueError, match=r"option alpha='fast': must be a number"):
        reg.parse_options("incentive", "bigmrta", {"alpha": "fast"})
    assert reg.parse_options("policy", "feasrnd", {"seed": "none"}) == {"seed": None}
    assert reg.parse_options("policy", "feasrnd", {"seed": "3"}) == {"seed": 3}


def test_bool_and_literal_options_from_text():
    def factory(sample: bool = False, mode: Literal["mean", "sample"] = "mean") -> str:
        return f"{sample}-{mode}"

    reg = plugins.Registry()
    reg.add_plugin(_plugin("register_policies", "p", factory), "p")
    assert reg.parse_options("policy", "p", {"sample": "False"}) == {"sample": False}
    assert reg.parse_options("policy", "p", {"sample": "yes", "mode": "sample"}) == {
        "sample": True,
        "mode": "sample",
    }
    with pytest.raises(ValueError, match="must be true or false"):
        reg.parse_options("policy", "p", {"sample": "maybe"})
    with pytest.raises(ValueError, match="must be one of 'mean', 'sample'"):
        reg.parse_options("policy", "p", {"mode": "max"})
    with pytest.raises(ValueError, match="must be bool"):
        reg.create("policy", "p", sample="False")


def test_a_constructor_error_names_the_plugin_and_is_not_bad_options():
    def factory():
        raise TypeError("internal bug")

    reg = plugins.Registry()
    reg.add_plugin(_plugin("register_policies", "buggy", factory), "bp", "buggy-pkg", "2.0")
    with pytest.raises(plugins.PluginError, match=r"policy 'buggy' \(buggy-pkg 2.0\).*TypeError"):
        reg.create("policy", "buggy")


def _tree_and_environment(example: Path) -> tuple[str, list[tuple[str, int]], list[str]]:
    """What the downstream-plugin test must leave as it found it: ``git status`` of examples/
    (ignored files included), the files under ``example``, this environment's packages."""
    git = ""
    if shutil.which("git") and (ROOT / ".git").exists():
        status = ["status", "--porcelain", "--ignored", "--untracked-files=all", "--", "examples/"]
        git = subprocess.run(
            ["git", "--no-optional-locks", *status],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout
    files = sorted(
        (str(p.relative_to(example)), p.stat().st_size) for p in example.rglob("*") if p.is_file()
    )
    installed = sorted(f"{d.metadata['Name']}=={d.version}" for d in metadata.distributions())
    return git, files, installed


def test_downstream_plugin_installs_lists_and_runs(tmp_path):
    """pip-installs a copy of examples/custom_incentive into a throw-away venv in tmp_path, lists
    and runs it there and runs the example's own tests (mrta's checkers): this environment, the
    user's own copy of the plugin and the tree stay exactly as they were, and tests listing
    plugins in parallel (-n 2) never see it. Nothing is downloaded."""
    example = ROOT / "examples" / "custom_incentive"
    before = _tree_and_environment(example)
    source = tmp_path / "custom_incentive"  # setuptools builds in the source tree: a copy
    shutil.copytree(
        example, source, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__")
    )
    venv = tmp_path / "venv"
    subprocess.run(
        [sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)],
        check=True,
        capture_output=True,
    )
    python = str(venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python"))
    purelib = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # --system-site-packages reaches the base interpreter's packages only; when this is itself
    # a venv, its site-packages (editable mrta, pip, setuptools) come in after the new venv's.
    Path(purelib, "_mrta_test_outer.pth").write_text(
        "import site; " + "; ".join(f"site.addsitedir({p!r})" for p in site.getsitepackages())
    )
    env = {k: v for k, v in os.environ.items() if k != "MRTA_LOAD_PLUGINS"}
    env |= {"PIP_DISABLE_PIP_VERSION_CHECK": "1", "PIP_NO_INPUT": "1"}

    def run(*args):
        return subprocess.run(
            [python, *args], cwd=tmp_path, env=env, capture_output=True, text=True, check=False
        )

    pip = ["--no-deps", "--no-build-isolation", "--no-index", "--no-cache-dir", "--quiet"]
    out = run("-m", "pip", "install", *pip, str(source))
    assert out.returncode == 0, out.stderr
    out = run("-m", "mrta.cli", "plugins", "--json")
    assert out.returncode == 0, out.stderr
    row = next(r for r in json.loads(out.stdout) if r["name"] == "nearest")
    assert (row["kind"], row["package"], row["version"]) == (
        "incentive",
        "mrta-nearest-incentive",
        "0.1.0",
    )
    out = run("-m", "mrta.cli", "run", "--allocator", "nearest", "--tasks", "30", "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["allocator"] == "nearest" and 0 < result["completion_rate"] <= 1
    out = run("-m", "pytest", "-q", "-p", "no:cacheprovider", str(source / "tests"))
    assert out.returncode == 0, out.stdout + out.stderr
    assert "3 passed" in out.stdout
    assert _tree_and_environment(example) == before
