"""Benchmark plots (matplotlib, Agg backend, PNG).

- :func:`completion_boxplots`: % task completion per method, one panel per size, in the layout
  of the paper's Fig. 4: a row per task count, s_r = 1 on the left and s_r = 2 on the right.
- :func:`decision_time_plot`: decision time per decision and per episode against the bigraph
  size N_R x N_T (log axes), ours beside the paper's Table I.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from mrta.bench.grid import Size, scale_factors
from mrta.files import atomic_write

#: One colour per method, stable across plots (matplotlib's tab10 cycle).
_COLOURS = plt.get_cmap("tab10").colors


def _save(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    try:
        return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=dpi), binary=True)
    finally:
        plt.close(fig)


def _panel_layout(sizes: Sequence[Size]) -> list[list[Size]]:
    """Sizes grouped by task count (rows, ascending), each row sorted by robot count."""
    rows: dict[int, list[Size]] = {}
    for size in sizes:
        rows.setdefault(size.n_tasks, []).append(size)
    return [sorted(rows[n]) for n in sorted(rows)]


def completion_boxplots(
    rows: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    path: str | os.PathLike[str],
    labels: Mapping[str, str] | None = None,
) -> Path:
    """Box plots of % task completion per method at each size (paper's Fig. 4 layout)."""
    labels = labels or {}
    layout = _panel_layout(sizes)
    n_rows, n_cols = len(layout), max(len(r) for r in layout)
    fig, axes = plt.subplots(
        n_rows, n_cols, figsize=(4.2 * n_cols, 2.9 * n_rows), squeeze=False, sharey=True
    )
    for i, row in enumerate(layout):
        for j in range(n_cols):
            ax = axes[i][j]
            if j >= len(row):
                ax.set_visible(False)
                continue
            size = row[j]
            data = [
                [
                    100.0 * r["completion_rate"]
                    for r in rows
                    if r["size"] == size.label and r["allocator"] == m
                ]
                for m in allocators
            ]
            box = ax.boxplot(
                data,
                patch_artist=True,
                widths=0.6,
                showmeans=True,
                meanprops={
                    "marker": "^",
                    "markerfacecolor": "white",
                    "markeredgecolor": "black",
                    "markersize": 5,
                },
            )
            for k, patch in enumerate(box["boxes"]):
                patch.set_facecolor(_COLOURS[k % len(_COLOURS)])
                patch.set_alpha(0.75)
            ax.set_xticks(range(1, len(allocators) + 1), [labels.get(m, m) for m in allocators])
            s_t, s_r = scale_factors(size)
            ax.set_title(
                f"{size.n_tasks} tasks, {size.n_robots} robots (s_t = {s_t:g}, s_r = {s_r:g})",
                fontsize=10,
            )
            ax.grid(axis="y", alpha=0.3)
            if j == 0:
                ax.set_ylabel("% task completion")
    fig.suptitle(
        "Task completion per scenario (box: quartiles, line: median, triangle: mean)", fontsize=11
    )
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.35 / (2.9 * n_rows)))
    return _save(fig, path)


def decision_time_plot(
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    path: str | os.PathLike[str],
    paper: Mapping[tuple[int, int], Mapping[str, tuple[float, float]]] | None = None,
    labels: Mapping[str, str] | None = None,
) -> Path:
    """Decision time per decision (left) and per episode (right) vs N_R x N_T, log-log.

    ``timing`` holds :func:`mrta.bench.stats.timing_stats` rows; ``paper`` maps (N_T, N_R) to
    {allocator: (total s, per-decision s)} and is drawn dashed with hollow markers.
    """
    labels = labels or {}
    paper = paper or {}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    ordered = sorted(sizes, key=lambda s: (s.n_tasks * s.n_robots, s))
    for k, method in enumerate(allocators):
        colour = _COLOURS[k % len(_COLOURS)]
        mine = {t["size"]: t for t in timing if t["allocator"] == method}
        for ax, column, index in ((axes[0], "per_decision_s", 1), (axes[1], "total_s", 0)):
            points = [
                (s.n_tasks * s.n_robots, mine[s.label][column])
                for s in ordered
                if s.label in mine
                and np.isfinite(mine[s.label][column])
                and mine[s.label][column] > 0
            ]
            if points:
                x, y = zip(*points, strict=False)
                ax.plot(x, y, "o-", color=colour, label=f"{labels.get(method, method)} (ours)")
            theirs = [
                (s.n_tasks * s.n_robots, paper[(s.n_tasks, s.n_robots)][method][index])
                for s in ordered
                if method in paper.get((s.n_tasks, s.n_robots), {})
            ]
            if theirs:
                x, y = zip(*theirs, strict=False)
                ax.plot(
                    x,
                    y,
                    "o--",
                    color=colour,
                    markerfacecolor="none",
                    alpha=0.8,
                    label=f"{labels.get(method, method)} (paper)",
                )
    for ax, title in ((axes[0], "per decision (allocator call)"), (axes[1], "per episode")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("bigraph size N_R x N_T")
        ax.set_ylabel("decision time, s")
        ax.set_title(f"Decision time {title}", fontsize=10)
        ax.grid(which="both", alpha=0.25)
    handles, names = axes[0].get_legend_handles_labels()
    if handles:
        axes[1].legend(handles, names, fontsize=8, loc="best")
    fig.tight_layout()
    return _save(fig, path)
