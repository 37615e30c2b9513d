"""Plugins: entry points, MRTA_LOAD_PLUGINS, failing plugins and a downstream plugin."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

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
    assert plugins.load_registry().all() == []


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


def test_downstream_plugin_installs_lists_and_runs(tmp_path):
    """pip-installs examples/custom_incentive into this environment, then uninstalls it."""
    example = ROOT / "examples" / "custom_incentive"
    pip = [
        sys.executable,
        "-m",
        "pip",
        "install",
        "--quiet",
        "--no-deps",
        "--no-build-isolation",
        str(example),
    ]
    subprocess.run(pip, check=True, capture_output=True)
    try:
        listed = json.loads(_cli("plugins", "--json").stdout)
        row = next(r for r in listed if r["name"] == "nearest")
        assert (row["kind"], row["package"], row["version"]) == (
            "incentive",
            "mrta-nearest-incentive",
            "0.1.0",
        )
        out = _cli("run", "--allocator", "nearest", "--tasks", "30", "--robots", "4", "--json")
        assert out.returncode == 0, out.stderr
        result = json.loads(out.stdout)
        assert result["allocator"] == "nearest" and 0 < result["completion_rate"] <= 1
    finally:
        subprocess.run(
            [
                sys.executable,
                "-m",
                "pip",
                "uninstall",
                "--yes",
                "--quiet",
                "mrta-nearest-incentive",
            ],
            check=False,
            capture_output=True,
        )
