"""The command line: generate, run (text, JSON, trace), plugins, errors."""

from __future__ import annotations

import json

import pytest
from tracecheck import check_trace

from mrta import Scenario, load_trace
from mrta.cli import main


def test_generate_then_run_with_trace(tmp_path, capsys):
    assert (
        main(
            [
                "generate",
                "--tasks",
                "30",
                "--robots",
                "4",
                "--seed",
                "2",
                "--count",
                "3",
                "--out",
                str(tmp_path / "sc"),
                "--capacity",
                "4",
                "--range",
                "3",
            ]
        )
        == 0
    )
    files = sorted((tmp_path / "sc").glob("*.json"))
    assert len(files) == 3
    scenario = Scenario.load(files[0])
    assert (scenario.n_tasks, scenario.n_robots, scenario.capacity, scenario.range) == (
        30,
        4,
        4,
        3.0,
    )
    for allocator in ("bigmrta", "feasrnd"):
        trace_path = tmp_path / f"{allocator}.json"
        capsys.readouterr()
        assert (
            main(
                [
                    "run",
                    "--allocator",
                    allocator,
                    "--scenario",
                    str(files[1]),
                    "--trace",
                    str(trace_path),
                ]
            )
            == 0
        )
        out = capsys.readouterr().out
        assert "completion rate" in out and "per decision" in out
        trace = load_trace(trace_path)
        check_trace(trace)
        assert trace["allocator"] == allocator


def test_run_json(capsys):
    assert (
        main(
            [
                "run",
                "--allocator",
                "bigmrta",
                "--tasks",
                "50",
                "--robots",
                "6",
                "--seed",
                "0",
                "--json",
            ]
        )
        == 0
    )
    result = json.loads(capsys.readouterr().out)
    assert {
        "allocator",
        "completion_rate",
        "decisions",
        "decision_time_total_s",
        "decision_time_mean_s",
    } <= set(result)
    assert result["allocator"] == "bigmrta" and 0 <= result["completion_rate"] <= 1


def test_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "mrta-scenario/9"}')
    assert main(["run", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "format: 'mrta-scenario/9' is not supported" in err and "Traceback" not in err
    assert main(["run", "--allocator", "nope"]) == 2
    assert "allocator 'nope' is not installed" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["generate", "--tasks", "0", "--out", str(tmp_path)])
    assert "must be >= 1" in capsys.readouterr().err
