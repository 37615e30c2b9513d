"""Benchmark plots (matplotlib, PNG), drawn on ``matplotlib.figure.Figure`` objects.

Nothing here touches pyplot or the backend: figures are built with ``Figure()`` and saved with
its Agg canvas, so they work headless and leave an application's matplotlib set-up alone. Each
panel function takes ``ax=None`` (a new figure's axes when None) and returns the axes.

- :func:`plot_completion`: % task completion per method at one size (a box plot);
  :func:`completion_boxplots` writes one panel per size in the layout of the paper's Fig. 4: a
  row per task count, s_r = 1 on the left and s_r = 2 on the right.
- :func:`plot_decision_time`: decision time against the bigraph size N_R x N_T (log axes), ours
  beside the paper's Table I; :func:`decision_time_plot` writes per decision and per episode
  side by side, with the legend below them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from mrta.bench import paper
from mrta.bench.grid import Size, scale_factors
from mrta.files import atomic_write

#: One colour per method, stable across plots (matplotlib's tab10).
COLOURS: tuple[Any, ...] = tuple(matplotlib.colormaps["tab10"].colors)  # type: ignore[attr-defined]
#: Box plot panel width per method, inches (labels of two lines of ~10 characters fit).
_INCHES_PER_METHOD = 1.0


def colour(k: int) -> Any:
    """The colour of the k-th method."""
    return COLOURS[k % len(COLOURS)]


def _name(method: str, labels: Mapping[str, str] | None) -> str:
    return (labels or {}).get(method) or method


def tick_label(text: str, width: int = 10) -> str:
    """A label broken onto two lines at its parenthesis or last space when it is longer than
    ``width`` characters, e.g. ``"BiG-CAM (nearest)"`` -> ``"BiG-CAM\\n(nearest)"``."""
    if len(text) <= width:
        return text
    cut = text.rfind(" (")
    if cut <= 0:
        cut = text.rfind(" ", 0, max(width, len(text) // 2 + 1))
    if cut <= 0:
        return text
    return text[:cut] + "\n" + text[cut + 1 :]


def _axes(ax: Axes | None, figsize: tuple[float, float]) -> Axes:
    if ax is not None:
        return ax
    return Figure(figsize=figsize).subplots()


def save_figure(fig: Figure, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Write ``fig`` as a PNG at ``path`` atomically; returns the path."""
    return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=dpi), binary=True)


def _panel_layout(sizes: Sequence[Size]) -> list[list[Size]]:
    """Sizes grouped by task count (rows, ascending), each row sorted by robot count."""
    rows: dict[int, list[Size]] = {}
    for size in sizes:
        rows.setdefault(size.n_tasks, []).append(size)
    return [sorted(rows[n]) for n in sorted(rows)]


def plot_completion(
    rows: Sequence[Mapping[str, Any]],
    size: Size,
    allocators: Sequence[str],
    labels: Mapping[str, str] | None = None,
    ax: Axes | None = None,
) -> Axes:
    """Box plot of % task completion per method at ``size`` (rows of ``results.csv``; rows
    stopped by the time limit are left out)."""
    ax = _axes(ax, (_INCHES_PER_METHOD * len(allocators) + 1.2, 3.2))
    data = [
        [
            100.0 * r["completion_rate"]
            for r in rows
            if r["size"] == size.label
            and r["allocator"] == m
            and r.get("status", "ok") == "ok"
            and r["completion_rate"] is not None
        ]
        for m in allocators
    ]
    box = ax.boxplot(
        data,
        patch_artist=True,
        widths=0.6,
        showmeans=True,
        medianprops={"color": "black"},
        meanprops={
            "marker": "^",
            "markerfacecolor": "white",
            "markeredgecolor": "black",
            "markersize": 5,
        },
    )
    for k, patch in enumerate(box["boxes"]):
        patch.set_facecolor(colour(k))
        patch.set_alpha(0.75)
    ax.set_xticks(
        range(1, len(allocators) + 1),
        [tick_label(_name(m, labels)) for m in allocators],
        fontsize=9,
    )
    s_t, s_r = scale_factors(size)
    ax.set_title(
        f"{size.n_tasks} tasks, {size.n_robots} robots (s_t = {s_t:g}, s_r = {s_r:g})",
        fontsize=10,
    )
    ax.grid(axis="y", alpha=0.3)
    return ax


def completion_figure(
    rows: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Mapping[str, str] | None = None,
) -> Figure:
    """:func:`plot_completion` for every size, in the layout of the paper's Fig. 4."""
    layout = _panel_layout(sizes)
    n_rows, n_cols = len(layout), max(len(r) for r in layout)
    width = max(4.2, _INCHES_PER_METHOD * len(allocators) + 1.2)
    fig = Figure(figsize=(width * n_cols, 3.2 * n_rows + 0.4), layout="constrained")
    axes = fig.subplots(n_rows, n_cols, squeeze=False, sharey=True)
    for i, row in enumerate(layout):
        for j in range(n_cols):
            ax = axes[i][j]
            if j >= len(row):
                ax.set_visible(False)
                continue
            plot_completion(rows, row[j], allocators, labels, ax=ax)
            if j == 0:
                ax.set_ylabel("% task completion")
    fig.suptitle(
        "Task completion per scenario (box: quartiles, line: median, triangle: mean)", fontsize=11
    )
    return fig


def completion_boxplots(
    rows: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    path: str | os.PathLike[str],
    labels: Mapping[str, str] | None = None,
) -> Path:
    """Write :func:`completion_figure` as a PNG at ``path``."""
    return save_figure(completion_figure(rows, sizes, allocators, labels), path)


def plot_decision_time(
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    column: str = "per_decision_s",
    labels: Mapping[str, str] | None = None,
    *,
    with_paper: bool = True,
    ax: Axes | None = None,
) -> Axes:
    """Mean decision time (``column``: ``per_decision_s`` or ``total_s``) against N_R x N_T,
    log-log, one solid line per method; the paper's Table I dashed with hollow markers.

    ``timing`` holds :func:`mrta.bench.stats.timing_stats` rows. Methods compared with the same
    figures of the paper (``bigcam`` and ``bigcam-nearest``, :data:`mrta.bench.paper.TIMED_AS`)
    share one dashed line, in the colour of the method the paper names (else the first).
    """
    ax = _axes(ax, (6.0, 4.2))
    index = {"total_s": 0, "per_decision_s": 1}[column]
    ordered = sorted(sizes, key=lambda s: (s.n_tasks * s.n_robots, s))
    for k, method in enumerate(allocators):
        mine = {t["size"]: t for t in timing if t["allocator"] == method}
        points = [
            (s.n_tasks * s.n_robots, mine[s.label][column])
            for s in ordered
            if s.label in mine and np.isfinite(mine[s.label][column]) and mine[s.label][column] > 0
        ]
        if points:
            x, y = zip(*points, strict=True)
            ax.plot(x, y, "o-", color=colour(k), label=f"{_name(method, labels)} (ours)")
    if with_paper:
        groups: dict[str, list[int]] = {}
        for k, method in enumerate(allocators):
            key = paper.paper_method(method)
            if key is not None:
                groups.setdefault(key, []).append(k)
        for key, members in groups.items():
            named = [k for k in members if allocators[k] == key]
            k = (named or members)[0]
            theirs = [
                (s.n_tasks * s.n_robots, figures[index])
                for s in ordered
                if (figures := paper.table_i(s.n_tasks, s.n_robots, key)) is not None
            ]
            if theirs:
                x, y = zip(*theirs, strict=True)
                ax.plot(
                    x,
                    y,
                    "s--",
                    color=colour(k),
                    markerfacecolor="none",
                    alpha=0.8,
                    label=f"{_name(allocators[k], labels)} (paper"
                    + "".join(
                        f"; also for {_name(allocators[o], labels)}" for o in members if o != k
                    )
                    + ")",
                )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("bigraph size N_R x N_T")
    ax.set_ylabel("decision time, s")
    ax.grid(which="both", alpha=0.25)
    return ax


def decision_time_figure(
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Mapping[str, str] | None = None,
    *,
    with_paper: bool = True,
) -> Figure:
    """Decision time per decision (left) and per episode (right), one legend below both."""
    fig = Figure(figsize=(11, 5.2), layout="constrained")
    left, right = fig.subplots(1, 2)
    for ax, column, title in (
        (left, "per_decision_s", "per decision (allocator call)"),
        (right, "total_s", "per episode"),
    ):
        plot_decision_time(timing, sizes, allocators, column, labels, with_paper=with_paper, ax=ax)
        ax.set_title(f"Decision time {title}", fontsize=10)
    handles, names = left.get_legend_handles_labels()
    if handles:
        fig.legend(
            handles, names, loc="outside lower center", ncols=min(4, len(handles)), fontsize=8
        )
    return fig


def decision_time_plot(
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    path: str | os.PathLike[str],
    labels: Mapping[str, str] | None = None,
    *,
    with_paper: bool = True,
) -> Path:
    """Write :func:`decision_time_figure` as a PNG at ``path``."""
    return save_figure(
        decision_time_figure(timing, sizes, allocators, labels, with_paper=with_paper), path
    )
