"""mrta.bench.plots: no side effect on import, ``ax=None`` panels, labels that do not collide, one
line per paper figure, and a legend clear of the data."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys

import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from mrta.bench import paper
from mrta.bench.grid import Size
from mrta.bench.plots import (
    completion_boxplots,
    completion_figure,
    decision_time_figure,
    decision_time_plot,
    plot_completion,
    plot_decision_time,
    tick_label,
)

LABELS = {
    "bigcam": "BiG-CAM",
    "bigcam-nearest": "BiG-CAM (nearest)",
    "bigmrta": "BiG-MRTA",
    "capam": "CapAM",
    "feasrnd": "Feas-Rnd",
}
SIZES = (Size(50, 6), Size(50, 12), Size(100, 12))


def _rows():
    return [
        {
            "size": s.label,
            "scenario": f"scenario_{k}",
            "allocator": m,
            "completion_rate": 0.4 + 0.05 * j + 0.01 * k,
            "status": "ok",
        }
        for s in SIZES
        for j, m in enumerate(LABELS)
        for k in range(4)
    ]


def _timing():
    return [
        {
            "size": s.label,
            "allocator": m,
            "n": 4,
            "total_s": 0.01 * (j + 1) * s.n_tasks,
            "per_decision_s": 1e-4 * (j + 1),
            "decisions": 60.0,
            "policy_calls": 40.0,
        }
        for s in SIZES
        for j, m in enumerate(LABELS)
    ]


def _drawn(fig: Figure):
    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    return canvas.get_renderer()


def test_importing_the_benchmark_leaves_matplotlib_alone():
    code = (
        "import matplotlib; before = matplotlib.get_backend(); "
        "import mrta.bench, mrta.bench.plots, mrta.bench.benchmark; "
        "print(before, matplotlib.get_backend())"
    )
    env = {**os.environ, "MPLBACKEND": "svg"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.split() == ["svg", "svg"]


def test_tick_labels_break_at_their_parenthesis():
    assert tick_label("BiG-CAM (nearest)") == "BiG-CAM\n(nearest)"
    assert tick_label("Feas-Rnd") == "Feas-Rnd"


def test_box_plot_labels_of_five_methods_do_not_overlap():
    fig = completion_figure(_rows(), SIZES, list(LABELS), LABELS)
    renderer = _drawn(fig)
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == 3
    for ax in panels:
        boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels()]
        assert [t.get_text().replace("\n", " ") for t in ax.get_xticklabels()] == list(
            LABELS.values()
        )
        for left, right in itertools.pairwise(boxes):
            assert left.x1 < right.x0, "tick labels overlap"


def test_panels_draw_on_the_axes_given_or_a_new_figure():
    ax = Figure().subplots()
    assert plot_completion(_rows(), SIZES[0], list(LABELS), LABELS, ax=ax) is ax
    assert len(ax.patches) == len(LABELS)  # one box each
    own = plot_decision_time(_timing(), SIZES, list(LABELS), labels=LABELS)
    assert isinstance(own.figure, Figure) and own.get_lines()


def test_methods_timed_as_one_paper_method_share_one_paper_line():
    fig = decision_time_figure(_timing(), SIZES, list(LABELS), LABELS)
    for ax in fig.axes:
        paper_lines = [line for line in ax.get_lines() if "(paper" in line.get_label()]
        # bigcam and bigcam-nearest share the paper's BiG-CAM: four methods, four lines
        assert len(paper_lines) == 4
        shared = [line for line in paper_lines if line.get_label().startswith("BiG-CAM (paper")]
        assert len(shared) == 1 and "also for BiG-CAM (nearest)" in shared[0].get_label()
        data = [tuple(map(tuple, line.get_xydata())) for line in ax.get_lines()]
        assert len(set(data)) == len(data), "two lines drawn on top of each other"
    assert paper.table_i(50, 6, "bigcam-nearest") == paper.table_i(50, 6, "bigcam")


def test_the_legend_covers_no_axes():
    fig = decision_time_figure(_timing(), SIZES, list(LABELS), LABELS)
    renderer = _drawn(fig)
    assert all(ax.get_legend() is None for ax in fig.axes)
    (legend,) = fig.legends
    box = legend.get_window_extent(renderer)
    for ax in fig.axes:
        assert not box.overlaps(ax.get_window_extent(renderer))


@pytest.mark.parametrize("write", ["boxplot", "time"])
def test_figures_save_as_png_headless(tmp_path, write):
    path = tmp_path / "plot.png"
    if write == "boxplot":
        completion_boxplots(_rows(), SIZES, list(LABELS), path, LABELS)
    else:
        decision_time_plot(_timing(), SIZES, list(LABELS), path, LABELS)
    with Image.open(path) as image:
        image.verify()
        assert image.format == "PNG"
