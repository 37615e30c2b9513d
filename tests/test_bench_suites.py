"""Benchmark suites (the variants) and ``--files`` groups."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mrta import generate_scenario
from mrta.bench import BenchmarkConfig, Size, run_benchmark
from mrta.bench.grid import scenario_set
from mrta.bench.suites import SUITES, VARIANT_SUITES, suite


def test_every_suite_shares_the_papers_depot_and_tasks(tmp_path):
    size = Size(20, 4)
    paper = scenario_set(tmp_path / "p", size, 3)
    assert set(SUITES) == {"paper", "routes", *VARIANT_SUITES}
    for name in VARIANT_SUITES:
        chosen = SUITES[name]
        assert chosen.sizes == (Size(50, 6), Size(100, 12), Size(250, 30), Size(500, 60))
        variant = scenario_set(tmp_path / name, size, 3, **chosen.generator)
        for (_, a), (_, b) in zip(paper, variant, strict=True):
            assert np.array_equal(a.task_xy, b.task_xy) and np.array_equal(a.deadline, b.deadline)
            assert b.variant_fields
    assert set(suite("all-variants").generator) >= {
        "capacity",
        "release_fraction",
        "failure_fraction",
    }
    with pytest.raises(ValueError, match="suite: 'nope' is not one of paper"):
        suite("nope")


def test_the_routes_suite_is_c1_10_1s_regime(tmp_path):
    # VRPLIB units, deadlines laid along routes: a payload holds many mean demands (the trip
    # gate of the shipped CapAM applies there, docs/learned.md), ten tasks per robot
    routes = suite("routes")
    assert [(s.n_tasks, s.n_robots) for s in routes.sizes] == [(100, 10), (250, 25), (500, 50)]
    plain = scenario_set(tmp_path / "p", Size(40, 4), 3)
    drawn = scenario_set(tmp_path / "r", Size(40, 4), 3, **routes.generator)
    for (_, paper), (_, route) in zip(plain, drawn, strict=True):
        assert route.robot_capacity.min() / route.demand.mean() > 5
        assert paper.robot_capacity.max() / paper.demand.mean() < 3
        assert route.task_xy.max() > 1.0 and route.demand.min() >= 10
        assert route.deadline.max() > 550.0  # not the paper's deadlines
    result = run_benchmark(_config(tmp_path, suite="routes"), echo=lambda _: None)
    assert len(result.rows) == 4 and (tmp_path / "scenarios" / "routes" / "12x3").is_dir()


def _config(tmp_path, **kw):
    base = dict(
        sizes=(Size(12, 3),),
        count=2,
        allocators=["bigmrta", "feasrnd"],
        scenarios=tmp_path / "scenarios",
        out=tmp_path / "out",
        backend="serial",
        progress=False,
    )
    base.update(kw)
    return BenchmarkConfig(**base)


def test_a_variant_suite_runs_and_resume_refuses_another_suite(tmp_path):
    result = run_benchmark(_config(tmp_path, suite="dynamic"), echo=lambda _: None)
    assert len(result.rows) == 4
    assert (tmp_path / "scenarios" / "dynamic" / "12x3").is_dir()
    saved = json.loads((tmp_path / "out" / "run.json").read_text())
    assert saved["suite"] == "dynamic" and saved["files"] == []
    with pytest.raises(ValueError, match=r'suite: "dynamic" there, "faults" now'):
        run_benchmark(_config(tmp_path, suite="faults", resume=True), echo=lambda _: None)


def test_files_play_one_group_per_folder(tmp_path):
    for folder, n_t in (("small", 8), ("larger", 14)):
        for k in range(2):
            generate_scenario(n_t, 2, seed=k).save(tmp_path / folder / f"s{k}.json")
    config = _config(tmp_path, files=(tmp_path / "small", tmp_path / "larger"))
    result = run_benchmark(config, echo=lambda _: None)
    assert [s.label for s in result.sizes] == ["small", "larger"]
    assert {r["size"] for r in result.rows} == {"small", "larger"}
    assert len(result.rows) == 8
    report = (tmp_path / "out" / "report.md").read_text()
    assert "small" in report and "larger" in report
    (tmp_path / "empty").mkdir()
    for folder, message in (("empty", "holds no"), ("missing", "is not a folder")):
        with pytest.raises(ValueError, match=message):
            run_benchmark(
                _config(tmp_path, files=(tmp_path / folder,), out=tmp_path / "o2"),
                echo=lambda _: None,
            )


def test_the_cli_refuses_files_with_sizes(tmp_path):
    import subprocess
    import sys

    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "mrta.cli",
            "benchmark",
            "--files",
            str(tmp_path),
            "--sizes",
            "50x6",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2 and "--files: plays the given folders" in done.stderr
