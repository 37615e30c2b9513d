"""The command line: generate, run (text, JSON, trace), plugins, errors."""

from __future__ import annotations

import errno
import json
import os
import stat
import subprocess
import sys

import pytest

from mrta import Allocator, Episode, Scenario, generate_scenario, load_trace
from mrta.cli import main
from mrta.commands import generate as generate_command
from mrta.testing import check_trace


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


# ---- output paths checked before the work; OSError and closed pipes in one line (or none) ----
def _fifo(path):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no FIFOs on this system")
    os.mkfifo(path)
    return path


@pytest.fixture
def no_episode(monkeypatch):
    """Fail the test if an episode is played."""
    played: list[str] = []

    def run(self, scenario, *args, **kwargs):
        played.append(self.name)
        raise AssertionError("the episode was played before the output path was checked")

    monkeypatch.setattr(Allocator, "run", run)
    return played


def test_run_checks_the_trace_path_before_playing(tmp_path, capsys, no_episode):
    blocker = tmp_path / "results"
    blocker.write_text("a file")
    assert main(["run", "--tasks", "5", "--robots", "2", "--trace", str(blocker / "t.json")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "mrta run: error:" in err and "results is a file, not a folder" in err
    fifo = _fifo(tmp_path / "trace.json")
    assert main(["run", "--tasks", "5", "--robots", "2", "--trace", str(fifo)]) == 2
    assert "trace.json: is a FIFO (named pipe), not a regular file" in capsys.readouterr().err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    (tmp_path / "folder.json").mkdir()
    assert main(["run", "--trace", str(tmp_path / "folder.json")]) == 2
    assert "folder.json: is a directory" in capsys.readouterr().err
    assert no_episode == []


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="no /proc")
def test_run_refuses_a_trace_in_proc(capsys, no_episode):
    assert main(["run", "--tasks", "5", "--robots", "2", "--trace", "/proc/mrta.json"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mrta run: error: /proc/mrta.json: cannot write in /proc")
    assert no_episode == []


def test_run_trace_through_a_symlink_keeps_the_link(tmp_path):
    target = tmp_path / "real.json"
    link = tmp_path / "link.json"
    link.symlink_to(target)
    assert main(["run", "--tasks", "6", "--robots", "2", "--trace", str(link)]) == 0
    assert link.is_symlink() and load_trace(target)["scenario"].n_tasks == 6


def test_an_os_error_is_one_line_with_exit_status_1(tmp_path, capsys, monkeypatch):
    def disk_full(self, path):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(Episode, "save_trace", disk_full)
    trace = tmp_path / "t.json"
    assert main(["run", "--tasks", "5", "--robots", "2", "--trace", str(trace)]) == 1
    err = capsys.readouterr().err
    assert err == f"mrta run: error: {trace}: No space left on device\n"


def test_debug_adds_the_traceback(tmp_path, capsys, monkeypatch):
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "mrta-scenario/9"}')
    monkeypatch.delenv("MRTA_DEBUG", raising=False)
    assert main(["--debug", "run", "--scenario", str(bad)]) == 2
    err = capsys.readouterr().err
    last = err.splitlines()[-1]
    assert "Traceback" in err and last.startswith("mrta run: error: ")
    assert "is not supported" in last
    monkeypatch.setenv("MRTA_DEBUG", "1")
    assert main(["run", "--scenario", str(bad)]) == 2
    assert "Traceback" in capsys.readouterr().err
    monkeypatch.setenv("MRTA_DEBUG", "0")
    assert main(["run", "--scenario", str(bad)]) == 2
    assert "Traceback" not in capsys.readouterr().err


def test_duplicate_keys_in_a_scenario_file_are_refused(tmp_path, capsys):
    text = json.dumps(generate_scenario(3, 2, seed=0).to_dict())
    dup = tmp_path / "dup.json"
    dup.write_text(text.replace('"robots": {', '"robots": {"count": 99, ', 1))
    assert main(["run", "--scenario", str(dup)]) == 2
    assert "dup.json: duplicate key 'count'" in capsys.readouterr().err


def test_a_closed_stdout_exits_quietly():
    command = [sys.executable, "-m", "mrta.cli", "plugins", "--json"]
    reader = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    reader.stdout.close()  # as `| head -1` does once it has its line
    err = reader.stderr.read().decode()
    reader.stderr.close()
    assert reader.wait(timeout=120) == 141
    assert err == ""


def test_generate_checks_its_folder_and_bounds_the_count(tmp_path, capsys, monkeypatch):
    plain = tmp_path / "plain"
    plain.write_text("x")
    assert main(["generate", "--out", str(plain)]) == 2
    assert f"mrta generate: error: {plain}: is a file, not a folder" in capsys.readouterr().err
    assert main(["generate", "--count", "100000000", "--out", str(tmp_path / "many")]) == 2
    err = capsys.readouterr().err
    assert "--count: 100000000 scenario files is more than 100,000; add --yes" in err
    assert not (tmp_path / "many").exists()
    monkeypatch.setattr(generate_command, "MAX_COUNT", 2)
    assert main(["generate", "--tasks", "3", "--count", "3", "--out", str(tmp_path / "a")]) == 2
    assert (
        main(["generate", "--tasks", "3", "--count", "3", "--yes", "--out", str(tmp_path / "a")])
        == 0
    )
    assert len(list((tmp_path / "a").glob("*.json"))) == 3


def test_generate_clustered_tasks(tmp_path, capsys):
    out = tmp_path / "c"
    assert (
        main(
            [
                "generate",
                "--tasks",
                "40",
                "--clusters",
                "3",
                "--cluster-spread",
                "0.02",
                "--seed",
                "5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    (path,) = out.glob("*.json")
    want = generate_scenario(40, 6, seed=5, clusters=3, cluster_spread=0.02)
    assert Scenario.load(path) == want
    windows = tmp_path / "w"
    args = ["generate", "--tasks", "40", "--clusters", "3", "--seed", "5", "--out", str(windows)]
    assert main([*args, "--cluster-deadline-width", "0.25"]) == 0
    (path,) = windows.glob("*.json")
    want = generate_scenario(40, 6, seed=5, clusters=3, cluster_deadline_width=0.25)
    assert Scenario.load(path) == want
    routes = tmp_path / "r"
    assert main([*args[:-1], str(routes), "--route-slack", "0", "50"]) == 0
    (path,) = routes.glob("*.json")
    want = generate_scenario(40, 6, seed=5, clusters=3, route_slack=(0.0, 50.0))
    assert Scenario.load(path) == want
    bad = ["generate", "--cluster-deadline-width", "0.5", "--out", str(tmp_path / "bad")]
    assert main(bad) == 2
    assert "cluster_deadline_width: 0.5 below 1 needs clusters" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["generate", "--clusters=-2", "--out", str(tmp_path / "bad")])
    assert "argument --clusters: -2 must be >= 0" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
