"""Box plots of every allocator on every variant suite: one row of panels per suite, one panel
per size (docs/benchmarks.md, "The variant suites").

Each argument is ``SUITE=FOLDER[,FOLDER...]``: the ``mrta benchmark --suite SUITE`` output
folders whose ``results.csv`` rows are drawn together (runs of different allocators on the same
scenarios, e.g. a base run and a learned run)::

    python benchmarks/suite_boxplots.py --out docs/img/suites_boxplot.png \\
        mixed-fleet=results/base-mixed-fleet,results/learned-mixed-fleet ...

Rows stopped by the episode time limit are left out, as in the benchmark's own plots.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from mrta.bench.benchmark import allocator_label
from mrta.bench.grid import Size
from mrta.bench.plots import plot_completion, save_figure
from mrta.bench.results import read_rows

#: The order the allocators are drawn in (others follow, sorted).
ORDER = ("bigmrta", "bigcam", "capam", "feasrnd", "rollout")


def parse_item(text: str) -> tuple[str, list[Path]]:
    """``SUITE=FOLDER[,FOLDER...]`` -> (suite, folders)."""
    suite, sep, folders = text.partition("=")
    if not sep or not suite or not folders:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SUITE=FOLDER[,FOLDER...]")
    return suite, [Path(f) for f in folders.split(",") if f]


def suite_rows(folders: Sequence[Path]) -> list[dict[str, Any]]:
    """Every row of the folders' results.csv files (ValueError naming a missing file)."""
    rows: list[dict[str, Any]] = []
    for folder in folders:
        path = folder / "results.csv"
        if not path.is_file():
            raise ValueError(f"{folder}: holds no results.csv")
        rows += read_rows(path)
    return rows


def figure(suites: Sequence[tuple[str, list[dict[str, Any]]]]) -> Figure:
    """One row per suite, one panel per size of its rows, every allocator in each panel."""
    names = {r["allocator"] for _, rows in suites for r in rows}
    allocators = [a for a in ORDER if a in names] + sorted(names - set(ORDER))
    labels = {a: allocator_label(a) for a in allocators}
    sizes = [
        sorted({Size.parse(r["size"]) for r in rows}, key=lambda s: (s.n_tasks, s.n_robots))
        for _, rows in suites
    ]
    n_cols = max(len(s) for s in sizes)
    fig = Figure(figsize=(3.6 * n_cols, 3.0 * len(suites) + 0.5), layout="constrained")
    axes = fig.subplots(len(suites), n_cols, squeeze=False, sharey=True)
    for i, ((suite, rows), row_sizes) in enumerate(zip(suites, sizes, strict=True)):
        for j in range(n_cols):
            ax = axes[i][j]
            if j >= len(row_sizes):
                ax.set_visible(False)
                continue
            plot_completion(rows, row_sizes[j], allocators, labels, ax=ax)
            ax.set_title(f"{suite}: {row_sizes[j].label}", fontsize=10)
            if j == 0:
                ax.set_ylabel("% task completion")
    fig.suptitle(
        "Task completion per scenario on the variant suites\n"
        "(box: quartiles, line: median, triangle: mean)",
        fontsize=11,
    )
    return fig


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("items", nargs="+", type=parse_item, metavar="SUITE=FOLDER[,FOLDER...]")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = parser.parse_args(argv)
    suites = [(suite, suite_rows(folders)) for suite, folders in args.items]
    path = save_figure(figure(suites), args.out)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
