"""``mrta benchmark`` end to end on a tiny grid: files, CSV, report, plots, resume, skipping."""

from __future__ import annotations

import json
from types import SimpleNamespace

import pytest
from PIL import Image

from mrta import plugins
from mrta.bench import BenchmarkConfig, BenchmarkInterrupted, Size, run_benchmark
from mrta.bench import benchmark as bench_module
from mrta.bench.results import read_rows, write_rows
from mrta.bench.runner import CSV_COLUMNS, TIMING_COLUMNS
from mrta.cli import main
from mrta.hookspecs import hookimpl

TINY = [
    "--sizes",
    "20x2",
    "20x4",
    "40x4",
    "--count",
    "3",
    "--allocators",
    "bigmrta",
    "feasrnd",
    "--no-progress",
]


def _untimed(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One tiny benchmark through the CLI, two process workers."""
    root = tmp_path_factory.mktemp("bench")
    argv = [
        "benchmark",
        *TINY,
        "--scenarios",
        str(root / "scenarios"),
        "--out",
        str(root / "out"),
        "--workers",
        "2",
    ]
    return root, argv


def test_tiny_grid_end_to_end(tiny, capsys):
    root, argv = tiny
    assert main(argv) == 0
    printed = capsys.readouterr().out
    out = root / "out"
    # the scenario sets, written like `mrta generate`
    assert sorted(p.name for p in (root / "scenarios").iterdir()) == ["20x2", "20x4", "40x4"]
    assert len(list((root / "scenarios" / "40x4").glob("scenario_40_4_*.json"))) == 3
    # the CSV: one row per scenario x allocator, in size, scenario, allocator order
    text = (out / "results.csv").read_text()
    assert text.splitlines()[0] == ",".join(CSV_COLUMNS)
    rows = read_rows(out / "results.csv")
    assert [(r["size"], r["scenario"][-1], r["allocator"]) for r in rows[:4]] == [
        ("20x2", "0", "bigmrta"),
        ("20x2", "0", "feasrnd"),
        ("20x2", "1", "bigmrta"),
        ("20x2", "1", "feasrnd"),
    ]
    assert len(rows) == 3 * 3 * 2 and {r["size"] for r in rows} == {"20x2", "20x4", "40x4"}
    # the summary
    summary = json.loads((out / "summary.json").read_text())
    assert summary["format"] == "mrta-benchmark/1"
    assert summary["config"]["allocators"] == ["bigmrta", "feasrnd"]
    assert len(summary["completion"]) == 6 and len(summary["tests"]) == 3
    mean = {(c["size"], c["allocator"]): c["mean"] for c in summary["completion"]}
    by_hand = (
        sum(
            r["completion_rate"]
            for r in rows
            if r["size"] == "20x4" and r["allocator"] == "feasrnd"
        )
        / 3
    )
    assert mean[("20x4", "feasrnd")] == pytest.approx(by_hand)
    # the report, its tables and linked plots
    report = (out / "report.md").read_text()
    for needle in (
        "% task completion",
        "Paired tests",
        "Table I",
        "BiG-MRTA vs Feas-Rnd",
        "](completion_boxplot.png)",
        "](decision_time.png)",
    ):
        assert needle in report
    for name in ("completion_boxplot.png", "decision_time.png"):
        with Image.open(out / name) as image:
            image.verify()
            assert image.format == "PNG"
    # the terminal gets a compact summary; the full tables are in report.md
    assert "| N_T | N_R | BiG-MRTA | Feas-Rnd |" in printed
    assert "Best per size:" in printed and "Time per decision" in printed
    assert f"{out / 'report.md'}" in printed
    for full_table_only in ("Paired tests", "BiG-MRTA vs Feas-Rnd", "ours/paper", "| 20x2 |"):
        assert full_table_only not in printed
    assert len(printed.splitlines()) <= 25
    # the plugins that played: in every row and in the report
    assert {r["status"] for r in rows} == {"ok"}
    assert all(
        "incentive bigmrta: mrta " in r["plugins"] for r in rows if r["allocator"] == "bigmrta"
    )
    assert all("policy feasrnd: mrta " in r["plugins"] for r in rows if r["allocator"] == "feasrnd")
    assert "## Plugins that played" in report and "matcher hungarian: mrta " in report
    # the settings the rows were made with, next to them
    settings = json.loads((out / "run.json").read_text())
    assert settings["format"] == "mrta-benchmark-run/1"
    assert (settings["sizes"], settings["count"], settings["seed"]) == (
        ["20x2", "20x4", "40x4"],
        3,
        0,
    )
    assert settings["allocators"] == ["bigmrta", "feasrnd"]
    assert settings["scenarios"] == str((root / "scenarios").resolve())


def test_resume_plays_only_the_missing_rows(tiny, capsys):
    root, argv = tiny
    out = root / "out"
    if not (out / "results.csv").exists():
        assert main(argv) == 0
    full = read_rows(out / "results.csv")
    write_rows(out / "results.csv", full[:5] + full[9:])  # rows 5..8 lost
    config = BenchmarkConfig(
        sizes=(Size(20, 2), Size(20, 4), Size(40, 4)),
        count=3,
        allocators=["bigmrta", "feasrnd"],
        scenarios=root / "scenarios",
        out=out,
        backend="serial",
        resume=True,
        progress=False,
    )
    result = run_benchmark(config, echo=lambda _: None)
    assert result.episodes_run == 4
    resumed = read_rows(out / "results.csv")
    assert resumed[:5] == full[:5] and resumed[9:] == full[9:]  # kept rows untouched
    # the same seeds give the same CSV, whatever the backend and the order of play
    assert _untimed(resumed) == _untimed(full)
    # resuming under another seed is refused, naming the setting
    with pytest.raises(ValueError, match="seed: 0 there, 9 now"):
        run_benchmark(BenchmarkConfig(**{**config.__dict__, "seed": 9}), echo=lambda _: None)


def test_interrupt_saves_the_rows_done(tmp_path, monkeypatch):
    from mrta.bench import runner

    real = runner.run_job
    calls = []

    def flaky(job):
        if len(calls) == 3:
            raise KeyboardInterrupt
        calls.append(job)
        return real(job)

    monkeypatch.setattr(runner, "run_job", flaky)
    config = BenchmarkConfig(
        sizes=(Size(10, 2),),
        count=4,
        allocators=["feasrnd"],
        scenarios=tmp_path / "s",
        out=tmp_path / "o",
        backend="serial",
        progress=False,
    )
    with pytest.raises(BenchmarkInterrupted) as info:
        run_benchmark(config, echo=lambda _: None)
    assert (info.value.done, info.value.total) == (3, 4)
    assert len(read_rows(tmp_path / "o" / "results.csv")) == 3
    monkeypatch.setattr(runner, "run_job", real)
    config.resume = True
    assert run_benchmark(config, echo=lambda _: None).episodes_run == 1


class _Unbuildable:
    """A plugin whose incentive cannot be built (like a learned one without a checkpoint)."""

    @staticmethod
    @hookimpl
    def register_incentives(register):
        def factory(checkpoint=None):
            if checkpoint is None:
                raise ValueError("checkpoint: none given")
            return SimpleNamespace()

        register("needs-checkpoint", factory)


@pytest.fixture
def with_unbuildable(monkeypatch):
    """The built-in expert and random allocators, plus one that cannot be built."""
    monkeypatch.setenv("MRTA_LOAD_PLUGINS", "collective-transport,bigmrta,feasrnd,matchers")
    registry = plugins.load_registry()
    registry.add_plugin(_Unbuildable, "unbuildable")
    monkeypatch.setattr(plugins, "_registry", registry)
    return registry


def test_default_allocators_skip_the_unbuildable(with_unbuildable, tmp_path):
    lines = []
    config = BenchmarkConfig(
        sizes=(Size(10, 2),),
        count=2,
        scenarios=tmp_path / "s",
        out=tmp_path / "o",
        backend="serial",
        progress=False,
    )
    result = run_benchmark(config, echo=lines.append)
    assert result.allocators == ["bigmrta", "feasrnd"]
    assert list(result.skipped) == ["needs-checkpoint"]
    assert result.skipped["needs-checkpoint"].endswith("checkpoint: none given")
    assert any("skipping allocator 'needs-checkpoint'" in line for line in lines)
    assert "needs-checkpoint" in (tmp_path / "o" / "report.md").read_text()


def test_requested_unbuildable_allocator_is_an_error(with_unbuildable, tmp_path, capsys):
    argv = [
        "benchmark",
        "--sizes",
        "10x2",
        "--count",
        "1",
        "--allocators",
        "needs-checkpoint",
        "--scenarios",
        str(tmp_path / "s"),
        "--out",
        str(tmp_path / "o"),
        "--no-progress",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "allocator 'needs-checkpoint' cannot be built" in err
    assert err.rstrip().endswith("checkpoint: none given")
    assert main([*argv[:6], "no-such-allocator", *argv[7:]]) == 2
    assert "'no-such-allocator' is not installed" in capsys.readouterr().err


def test_default_allocators_are_every_installed_incentive_and_policy():
    reg = plugins.registry()
    entries = {**reg.entries["incentive"], **reg.entries["policy"]}
    names = {n for n, e in entries.items() if getattr(e.factory, "benchmark", True)}
    assert set(bench_module.installed_allocators()) == names
    assert {"routes", "rollout"} <= set(entries) - names  # a replayer and a planner opt out


def test_quick_and_option_parsing(monkeypatch, tmp_path):
    seen = {}

    def fake(config, **_):
        seen["config"] = config
        raise ValueError("stop here")

    monkeypatch.setattr(bench_module, "run_benchmark", fake)
    monkeypatch.setattr("mrta.bench.run_benchmark", fake)
    assert (
        main(
            [
                "benchmark",
                "--quick",
                "--option",
                "bigmrta.alpha=300",
                "--option",
                "bigcam.checkpoint=runs/x.zip",
            ]
        )
        == 2
    )
    config = seen["config"]
    assert [s.label for s in config.sizes] == ["50x6", "50x12", "100x12", "100x24"]
    assert config.count == 10 and str(config.out) == "results/quick"
    assert config.options == {"bigmrta": {"alpha": 300}, "bigcam": {"checkpoint": "runs/x.zip"}}
    assert main(["benchmark", "--address", "auto"]) == 2 and seen["config"].backend == "ray"
    with pytest.raises(SystemExit):
        main(["benchmark", "--option", "alpha=3"])
