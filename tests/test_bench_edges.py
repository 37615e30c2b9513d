"""``mrta benchmark`` at its edges: Ctrl-C, episode time limits, crashed workers, saved rows that
must not be lost or mixed, typed options, plugin labels and the plugins recorded in each row.

Slow or hanging plugins act only in benchmark episodes (scenarios named ``scenario_...``), never
in the warm-up episode an allocator plays when it is built.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from mrta import plugins
from mrta.bench import BenchmarkConfig, BenchmarkInterrupted, Size, run_benchmark, runner
from mrta.bench import benchmark as bench_module
from mrta.bench.benchmark import allocator_labels
from mrta.bench.results import LEGACY_COLUMNS, read_rows
from mrta.bench.runner import JobError
from mrta.cli import main
from mrta.commands._options import (
    add_scenario_group_options,
    group_plugin_options,
    scenario_groups,
    typed_plugin_options,
)
from mrta.hookspecs import hookimpl
from mrta.interfaces import DEPOT, Policy

BUILTINS = "collective-transport,bigmrta,feasrnd,matchers"


class _FirstFeasible(Policy):
    """The lowest feasible task; ``act`` runs at each decision of a benchmark episode."""

    def __init__(self) -> None:
        self.benchmark = False
        self.scenario = ""

    def reset(self, scenario, rng) -> None:
        self.scenario = scenario.name
        self.benchmark = scenario.name.startswith("scenario_")

    def act(self) -> None:
        pass

    def decide(self, state, robot) -> int:
        if self.benchmark:
            self.act()
        tasks = state.feasible[robot].nonzero()[0]
        return int(tasks[0]) + 1 if tasks.size else DEPOT


class _Hang(_FirstFeasible):
    label = "Hangs"

    def act(self) -> None:
        time.sleep(3600)


class _InterruptOnce(_FirstFeasible):
    """Ctrl-C once, at the first decision on scenario 1; the episode then plays on."""

    def __init__(self) -> None:
        super().__init__()
        self.sent = False

    def act(self) -> None:
        if not self.sent and self.scenario.endswith("_00001"):
            self.sent = True
            os.kill(os.getpid(), signal.SIGINT)


class _InterruptTwice(_FirstFeasible):
    """Ctrl-C, then a second one 0.3 s later, while the episode hangs."""

    def act(self) -> None:
        os.kill(os.getpid(), signal.SIGINT)
        threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGINT)).start()
        time.sleep(3600)


class _Labelled(_FirstFeasible):
    label = "My Policy (test)"


class _TestPolicies:
    @staticmethod
    @hookimpl
    def register_policies(register):
        register("hang", _Hang)
        register("interrupt-once", _InterruptOnce)
        register("interrupt-twice", _InterruptTwice)
        register("mine", _Labelled)
        register("plain", _FirstFeasible)


@pytest.fixture
def test_policies(monkeypatch):
    """The built-in expert and random allocators plus the test policies (package testpkg 9.9);
    a fresh allocator cache."""
    monkeypatch.setenv("MRTA_LOAD_PLUGINS", BUILTINS)
    registry = plugins.load_registry()
    registry.add_plugin(_TestPolicies, "test-policies", "testpkg", "9.9")
    monkeypatch.setattr(plugins, "_registry", registry)
    monkeypatch.setattr(runner, "_ALLOCATORS", {})
    return registry


def _config(tmp_path, allocators, **changes) -> BenchmarkConfig:
    base = {
        "sizes": (Size(10, 2),),
        "count": 2,
        "allocators": list(allocators),
        "scenarios": tmp_path / "s",
        "out": tmp_path / "o",
        "backend": "serial",
        "progress": False,
    }
    return BenchmarkConfig(**{**base, **changes})


# ---- Ctrl-C ---------------------------------------------------------------------------------
def test_first_ctrl_c_lets_the_running_episode_finish_then_stops(test_policies, tmp_path):
    lines = []
    config = _config(tmp_path, ["feasrnd", "interrupt-once"], count=3)
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when started in the background
    with pytest.raises(BenchmarkInterrupted) as info:
        run_benchmark(config, echo=lines.append)
    # scenario 0 (both), scenario 1 (both: the interrupted episode finished), not scenario 2
    assert (info.value.done, info.value.total) == (4, 6)
    rows = read_rows(tmp_path / "o" / "results.csv")
    assert [(r["scenario"][-1], r["allocator"]) for r in rows] == [
        ("0", "feasrnd"),
        ("0", "interrupt-once"),
        ("1", "feasrnd"),
        ("1", "interrupt-once"),
    ]
    assert {r["status"] for r in rows} == {"ok"}
    assert any("waiting for 1 running episode" in line for line in lines)
    assert signal.getsignal(signal.SIGINT) is before  # the handler is restored
    config.resume = True
    assert run_benchmark(config, echo=lines.append).episodes_run == 2


def test_second_ctrl_c_stops_at_once_with_the_rows_saved(test_policies, tmp_path):
    config = _config(tmp_path, ["feasrnd", "interrupt-twice"])
    with pytest.raises(BenchmarkInterrupted) as info:
        run_benchmark(config, echo=lambda _: None)
    assert (info.value.done, info.value.total) == (1, 4)
    rows = read_rows(tmp_path / "o" / "results.csv")
    assert [(r["scenario"][-1], r["allocator"]) for r in rows] == [("0", "feasrnd")]


# ---- episode time limit ---------------------------------------------------------------------
def test_episode_timeout_is_recorded_as_such_and_replayed_under_another_limit(
    test_policies, tmp_path
):
    config = _config(tmp_path, ["feasrnd", "hang"], episode_timeout=0.5)
    result = run_benchmark(config, echo=lambda _: None)
    status = {(r["scenario"][-1], r["allocator"]): r["status"] for r in result.rows}
    assert status == {
        ("0", "feasrnd"): "ok",
        ("0", "hang"): "timeout",
        ("1", "feasrnd"): "ok",
        ("1", "hang"): "timeout",
    }
    with open(tmp_path / "o" / "results.csv", newline="") as f:
        cells = [r for r in csv.DictReader(f) if r["allocator"] == "hang"]
    assert all(r["completion_rate"] == "" and r["decisions"] == "" for r in cells)
    assert all(r["plugins"].startswith("problem collective-transport") for r in cells)
    assert [(t["allocator"], t["n"]) for t in result.timeouts] == [("hang", 2)]
    hang = next(c for c in result.completion if c["allocator"] == "hang")
    assert hang["n"] == 0  # not counted as a result, nor as a crash
    report = (tmp_path / "o" / "report.md").read_text()
    assert "Episodes stopped by the time limit" in report and "episode time limit: 0.5 s" in report
    assert "stopped by the time limit" in result.summary()
    # resuming under the same limit keeps them; under another, they are played again
    assert (
        run_benchmark(
            _config(tmp_path, ["feasrnd", "hang"], episode_timeout=0.5, resume=True),
            echo=lambda _: None,
        ).episodes_run
        == 0
    )
    again = _config(tmp_path, ["feasrnd", "hang"], episode_timeout=0.6, resume=True)
    assert run_benchmark(again, echo=lambda _: None).episodes_run == 2


def test_episode_timeout_must_be_positive(test_policies, tmp_path):
    with pytest.raises(ValueError, match="episode_timeout"):
        run_benchmark(_config(tmp_path, ["feasrnd"], episode_timeout=0), echo=lambda _: None)
    with pytest.raises(SystemExit):
        main(["benchmark", "--episode-timeout", "-1"])


# ---- plugins installed for worker processes -------------------------------------------------
_INSTALLED = """
import os
import signal
import time

from mrta.hookspecs import hookimpl
from mrta.interfaces import DEPOT, Policy


class _Base(Policy):
    benchmark = False

    def reset(self, scenario, rng):
        self.benchmark = scenario.name.startswith("scenario_")

    def decide(self, state, robot):
        if self.benchmark:
            self.act()
        tasks = state.feasible[robot].nonzero()[0]
        return int(tasks[0]) + 1 if tasks.size else DEPOT


class Hang(_Base):
    def act(self):
        time.sleep(3600)


class Crash(_Base):
    def act(self):
        os.kill(os.getpid(), signal.SIGSEGV)


@hookimpl
def register_policies(register):
    register("test-hang", Hang)
    register("test-crash", Crash)
"""


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """A folder holding an "installed" distribution (module + dist-info entry point), so that
    spawned workers, which load plugins from entry points, find the test plugins."""
    root = tmp_path_factory.mktemp("site")
    (root / "mrta_test_edges.py").write_text(_INSTALLED)
    info = root / "mrta_test_edges-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: mrta-test-edges\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[mrta]\ntest-edges = mrta_test_edges\n")
    return root


@pytest.fixture
def with_installed(installed, monkeypatch):
    monkeypatch.syspath_prepend(str(installed))
    monkeypatch.delenv("MRTA_LOAD_PLUGINS", raising=False)
    monkeypatch.setattr(plugins, "_registry", plugins.load_registry())
    monkeypatch.setattr(runner, "_ALLOCATORS", {})
    assert "test-hang" in plugins.registry().entries["policy"]
    return installed


def _children(pid: int) -> list[int]:
    """Live child processes of ``pid`` that are multiprocessing workers (Linux /proc)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
            command = (stat.parent / "cmdline").read_bytes()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid and fields[0] != "Z" and b"spawn_main" in command:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


@needs_proc
def test_process_workers_time_out_crash_by_name_and_never_outlive_the_run(with_installed, tmp_path):
    config = _config(
        tmp_path,
        ["feasrnd", "test-hang"],
        count=1,
        backend="process",
        workers=2,
        episode_timeout=1.0,
    )
    result = run_benchmark(config, echo=lambda _: None)
    assert [(r["allocator"], r["status"]) for r in result.rows] == [
        ("feasrnd", "ok"),
        ("test-hang", "timeout"),
    ]
    assert "policy test-hang: mrta-test-edges 0.1" in result.rows[1]["plugins"]
    assert _children(os.getpid()) == []
    # a worker killed by a signal names the episode it was playing
    crash = _config(tmp_path / "c", ["test-crash"], backend="process", workers=2)
    with pytest.raises(JobError) as info:
        run_benchmark(crash, echo=lambda _: None)
    message = str(info.value)
    assert "allocator 'test-crash' on scenario_10_2_0000" in message
    assert "SIGSEGV" in message and "rows saved in" in message
    assert _children(os.getpid()) == []


@needs_proc
def test_ctrl_c_on_the_command_waits_then_stops_and_leaves_no_worker(installed, tmp_path):
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(installed), os.environ.get("PYTHONPATH", "")]),
    }
    env.pop("MRTA_LOAD_PLUGINS", None)
    out = tmp_path / "o"
    command = [
        sys.executable,
        "-m",
        "mrta.cli",
        "benchmark",
        "--sizes",
        "10x2",
        "--count",
        "2",
        "--allocators",
        "feasrnd",
        "test-hang",
        "--workers",
        "2",
        "--scenarios",
        str(tmp_path / "s"),
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.Popen(
        command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 120
        while True:  # both feasrnd rows saved: both workers now hang on test-hang
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "the benchmark did not start"
            try:
                done = read_rows(out / "results.csv")
            except ValueError:
                done = []
            if len(done) == 2 and len(_children(proc.pid)) == 2:
                break
            time.sleep(0.2)
        workers = _children(proc.pid)
        proc.send_signal(signal.SIGINT)
        time.sleep(1.0)
        assert proc.poll() is None  # waiting for the two running episodes
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 130, err
    assert "waiting for 2 running episodes" in err
    assert "interrupted: 2/4 rows saved" in err and "Traceback" not in err
    assert [r["allocator"] for r in read_rows(out / "results.csv")] == ["feasrnd", "feasrnd"]
    time.sleep(0.5)
    assert [pid for pid in workers if _alive(pid)] == []


# ---- saved rows: never lost, never mixed ----------------------------------------------------
def test_saved_rows_are_not_replaced_without_overwrite(test_policies, tmp_path, capsys):
    config = _config(tmp_path, ["feasrnd"])
    run_benchmark(config, echo=lambda _: None)
    csv_path = tmp_path / "o" / "results.csv"
    before = csv_path.read_bytes()
    with pytest.raises(ValueError, match=r"holds 2 rows .*--resume .*--overwrite"):
        run_benchmark(config, echo=lambda _: None)
    assert csv_path.read_bytes() == before
    argv = [
        "benchmark",
        "--sizes",
        "10x2",
        "--count",
        "2",
        "--allocators",
        "feasrnd",
        "--backend",
        "serial",
        "--scenarios",
        str(tmp_path / "s"),
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
    ]
    assert main(argv) == 2
    assert "holds 2 rows" in capsys.readouterr().err
    assert csv_path.read_bytes() == before
    with pytest.raises(ValueError, match="choose one"):
        run_benchmark(_config(tmp_path, ["feasrnd"], resume=True, overwrite=True), echo=print)
    (tmp_path / "o" / "summary.json").write_text("stale")
    result = run_benchmark(_config(tmp_path, ["feasrnd"], overwrite=True), echo=lambda _: None)
    assert result.episodes_run == 2
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["episodes_run"] == 2


def test_resume_refuses_rows_made_with_other_settings(test_policies, tmp_path):
    quiet = {"echo": lambda _: None}
    run_benchmark(_config(tmp_path, ["bigmrta"], options={"bigmrta": {"alpha": 300.0}}), **quiet)
    same = {"options": {"bigmrta": {"alpha": 300.0}}, "resume": True}
    for changes, setting in (
        ({"options": {"bigmrta": {"alpha": 400.0}}}, "options"),
        ({"options": {}}, "options"),
        ({"count": 3}, "count"),
        ({"sizes": (Size(10, 2), Size(10, 3))}, "sizes"),
        ({"seed": 1}, "seed"),
        ({"scenarios": tmp_path / "other"}, "scenarios"),
        ({"allocators": ["bigmrta", "feasrnd"]}, "allocators"),
    ):
        config = _config(tmp_path, **{"allocators": ["bigmrta"], **same, **changes})
        with pytest.raises(ValueError, match=rf"run\.json: --resume .*\({setting}: "):
            run_benchmark(config, **quiet)
    # another version of a plugin made the saved rows
    run_json = tmp_path / "o" / "run.json"
    settings = json.loads(run_json.read_text())
    settings["plugins"]["bigmrta"] = settings["plugins"]["bigmrta"].replace("mrta ", "mrta 0.0.1+")
    run_json.write_text(json.dumps(settings))
    with pytest.raises(ValueError, match="plugins: "):
        run_benchmark(_config(tmp_path, ["bigmrta"], **same), **quiet)
    settings["plugins"] = json.loads(json.dumps(settings["plugins"]).replace("0.0.1+", ""))
    run_json.write_text(json.dumps(settings))
    assert run_benchmark(_config(tmp_path, ["bigmrta"], **same), **quiet).episodes_run == 0


def test_a_csv_written_before_statuses_and_plugins_still_resumes(test_policies, tmp_path):
    lines = []
    run_benchmark(_config(tmp_path, ["feasrnd"], count=3), echo=lambda _: None)
    out = tmp_path / "o"
    full = read_rows(out / "results.csv")
    with open(out / "results.csv", "w", newline="") as f:  # the old format, one row lost
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(LEGACY_COLUMNS)
        for row in full[:2]:
            writer.writerow(
                [repr(row[c]) if isinstance(row[c], float) else row[c] for c in LEGACY_COLUMNS]
            )
    (out / "run.json").unlink()
    result = run_benchmark(_config(tmp_path, ["feasrnd"], count=3, resume=True), echo=lines.append)
    assert result.episodes_run == 1
    rows = read_rows(out / "results.csv")
    assert [r["status"] for r in rows] == ["ok"] * 3
    assert [bool(r["plugins"]) for r in rows] == [False, False, True]
    assert any("without" in line and "run.json" in line for line in lines)
    assert any("different plugins or versions" in line for line in lines)
    assert "not recorded] (2 rows)" in (out / "report.md").read_text()
    assert (out / "run.json").exists()


def test_out_that_is_a_file_is_refused_before_anything_runs(tmp_path, capsys):
    target = tmp_path / "file"
    target.write_text("x")
    argv = [
        "benchmark",
        "--sizes",
        "10x2",
        "--count",
        "1",
        "--allocators",
        "feasrnd",
        "--scenarios",
        str(tmp_path / "s"),
        "--out",
        str(target),
        "--no-progress",
    ]
    assert main(argv) == 2
    assert "not a folder" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()


# ---- options --------------------------------------------------------------------------------
def test_option_values_are_typed_by_the_plugins_signature():
    typed = typed_plugin_options(
        group_plugin_options(
            [
                ("capam", "sample", "False"),
                ("bigmrta", "alpha", "300"),
                ("bigcam", "bigraph", "nearest"),
            ]
        )
    )
    assert typed == {
        "capam": {"sample": False},
        "bigmrta": {"alpha": 300.0},
        "bigcam": {"bigraph": "nearest"},
    }
    assert typed["capam"]["sample"] is False
    for raw, match in (
        ({"capam": {"sample": "maybe"}}, r"capam.*sample.*true or false"),
        ({"bigmrta": {"alpha": "fast"}}, r"bigmrta.*alpha.*number"),
        ({"bigmrta": {"beta": "1"}}, r"unknown option 'beta'"),
        ({"bigcam": {"bigraph": "sideways"}}, r"bigraph.*'full', 'nearest'"),
        ({"nosuch": {"x": "1"}}, r"'nosuch' is not an installed incentive or policy"),
    ):
        with pytest.raises(ValueError, match=match):
            typed_plugin_options(raw)
    with pytest.raises(ValueError, match=r"bigmrta\.alpha is given twice"):
        group_plugin_options([("bigmrta", "alpha", "1"), ("bigmrta", "alpha", "2")])


def test_scenario_groups_are_validation_sizes_then_files(tmp_path, capsys):
    import argparse

    from mrta import generate_scenario

    parser = argparse.ArgumentParser()
    add_scenario_group_options(parser)
    folder = tmp_path / "imp"
    folder.mkdir()
    for seed in (1, 2):
        generate_scenario(12, 2, seed=seed).save(folder / f"s{seed}.json")
    (tmp_path / "empty").mkdir()
    single = tmp_path / "one.json"
    generate_scenario(10, 2, seed=3, speed=0.02).save(single)
    args = parser.parse_args(
        ["--sizes", "10x2", "--count", "2", "--files", str(folder), str(single)]
    )
    groups = scenario_groups(parser, args, speed=0.006)
    assert list(groups) == ["10x2", "imp", "one.json"]
    assert groups["10x2"] == [
        generate_scenario(10, 2, seed=10_000 + k, speed=0.006) for k in (0, 1)
    ]
    assert len(groups["imp"]) == 2 and len(groups["one.json"]) == 1
    assert groups["one.json"][0] == generate_scenario(10, 2, seed=3, speed=0.02)
    for argv, match in (
        (["--count", "2"], "give --sizes or --files"),
        (["--sizes", "10x2", "--seed", "99"], "test seeds"),
        (["--files", str(tmp_path / "nowhere")], "not a folder"),
        (["--files", str(tmp_path / "empty")], "holds no *.json"),
    ):
        with pytest.raises(SystemExit):
            scenario_groups(parser, parser.parse_args(argv))
        assert match in capsys.readouterr().err


def test_a_bad_option_is_refused_before_anything_runs(tmp_path, capsys):
    argv = [
        "benchmark",
        "--sizes",
        "10x2",
        "--count",
        "1",
        "--option",
        "bigmrta.alpha=fast",
        "--scenarios",
        str(tmp_path / "s"),
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "bigmrta" in err and "alpha" in err and "'fast'" in err
    assert not (tmp_path / "s").exists() and not (tmp_path / "o").exists()


def test_cli_passes_timeout_and_overwrite(monkeypatch):
    seen = {}

    def fake(config, **_):
        seen["config"] = config
        raise ValueError("stop here")

    monkeypatch.setattr("mrta.bench.run_benchmark", fake)
    assert main(["benchmark", "--quick", "--episode-timeout", "2.5", "--overwrite"]) == 2
    assert seen["config"].episode_timeout == 2.5 and seen["config"].overwrite is True


# ---- labels and plugins ---------------------------------------------------------------------
def test_labels_come_from_the_plugins_and_rows_record_their_package(test_policies, tmp_path):
    result = run_benchmark(_config(tmp_path, ["feasrnd", "mine", "plain"]), echo=lambda _: None)
    assert result.labels == {"feasrnd": "Feas-Rnd", "mine": "My Policy (test)", "plain": "plain"}
    report = (tmp_path / "o" / "report.md").read_text()
    assert "| N_T | N_R | Feas-Rnd | My Policy (test) | plain |" in report
    assert "| N_T | N_R | Feas-Rnd | My Policy (test) | plain |" in result.summary()
    mine = [r for r in result.rows if r["allocator"] == "mine"]
    assert mine and all("policy mine: testpkg 9.9" in r["plugins"] for r in mine)
    assert "policy mine: testpkg 9.9" in report
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["labels"]["mine"] == "My Policy (test)"


def test_labels_two_allocators_share_get_their_names(test_policies):
    options = {m: "{}" for m in ("hang", "mine", "plain")}
    assert allocator_labels(["hang", "plain"], options) == {"hang": "Hangs", "plain": "plain"}
    _Hang.label = "My Policy (test)"
    try:
        labels = allocator_labels(["hang", "mine"], options)
    finally:
        _Hang.label = "Hangs"
    assert labels == {"hang": "My Policy (test) [hang]", "mine": "My Policy (test) [mine]"}


class _ThirdParty:
    @staticmethod
    @hookimpl
    def register_policies(register):
        register("aaa", _FirstFeasible)


def test_built_ins_come_first_in_the_default_order(monkeypatch):
    monkeypatch.delenv("MRTA_LOAD_PLUGINS", raising=False)
    registry = plugins.load_registry()
    registry.add_plugin(_ThirdParty, "third-party", "elsewhere", "1.0")
    monkeypatch.setattr(plugins, "_registry", registry)
    assert bench_module.installed_allocators() == [
        "bigcam",
        "bigcam-nearest",
        "bigmrta",
        "capam",
        "capam-matched",
        "feasrnd",
        "greedy",
        "aaa",
    ]
