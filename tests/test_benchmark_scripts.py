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


def test_decision_time_plot_draws_each_paper_figure_once_beside_the_axes(tmp_path, monkeypatch):
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    bench = load("decision_time")

    def refuse(*args, **kwargs):
        raise AssertionError("write_plot must not switch matplotlib's backend")

    monkeypatch.setattr(matplotlib, "use", refuse)
    saved = []
    real_savefig = Figure.savefig

    def keep(fig, *args, **kwargs):
        saved.append(fig)
        return real_savefig(fig, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    stats = [
        {
            "allocator": name,
            "n_tasks": n_t,
            "n_robots": n_r,
            "median_decision_s": 1e-3 * (k + 1),
            "mean_decision_s": 1.2e-3 * (k + 1),
            "paper_decision_s": bench.paper_figures.table_i(n_t, n_r, name.split("+")[0])[1],
        }
        for k, name in enumerate(["bigcam", "bigcam-nearest", "bigmrta", "bigmrta+scipy"])
        for n_t, n_r in ((50, 6), (100, 12))
    ]
    bench.write_plot(tmp_path / "decision_time.png", stats, "test")
    (fig,) = saved
    (ax,) = fig.axes
    paper = [line.get_label() for line in ax.get_lines() if "paper" in line.get_label()]
    assert paper == ["paper's bigcam (for bigcam, bigcam-nearest)", "bigmrta (paper)"]
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    renderer = canvas.get_renderer()
    (legend,) = fig.legends
    assert not legend.get_window_extent(renderer).overlaps(ax.get_window_extent(renderer))
    assert (tmp_path / "decision_time.png").stat().st_size > 0
