"""benchmarks/decision_time.py: runs on a tiny size, labels matcher variants, writes its files."""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_decision_time_runs_each_incentive_allocator_once_per_matcher(tmp_path, capsys):
    bench = load("decision_time")
    assert (
        bench.main(
            [
                "--sizes",
                "20/3",
                "--scenarios",
                "1",
                "--allocators",
                "bigmrta",
                "feasrnd",
                "--matchers",
                "hungarian",
                "scipy",
                "dynamic",
                "--no-simulator",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    with open(tmp_path / "decision_time.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("allocator")]
    labels = {r["allocator"] for r in rows}
    assert labels == {"bigmrta", "bigmrta+scipy", "bigmrta+dynamic", "feasrnd"}
    assert "| bigmrta+dynamic | 20 | 3 |" in printed
    for r in rows:
        assert float(r["total_per_episode_s"]) > 0
    assert (tmp_path / "decision_time.png").stat().st_size > 0


def test_decision_time_rejects_bad_arguments():
    bench = load("decision_time")
    with pytest.raises(SystemExit):
        bench.main(["--sizes", "20/0"])
    with pytest.raises(SystemExit):
        bench.main(["--scenarios", "0"])
