"""The benchmark report: markdown tables (``report.md``), the JSON summary, the stdout tables.

Tables:
- mean completion (% per size and method, mean +- std);
- completion statistics (n, mean, median, std, min, max per size and method);
- paired tests (t-test and Wilcoxon p-values for every pair of methods at each size);
- computing time in the layout of the paper's Table I: total decision time per episode with
  the time per decision in parentheses, ours beside the paper's and the ratio ours / paper.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from mrta.bench.grid import Size

#: Paper names of the built-in allocators.
PAPER_LABELS = {
    "bigcam": "BiG-CAM",
    "bigcam-nearest": "BiG-CAM (nearest)",
    "bigmrta": "BiG-MRTA",
    "capam": "CapAM",
    "feasrnd": "Feas-Rnd",
}

#: The paper's Table I (docs/evaluation.md): (N_T, N_R) -> allocator -> (total s per episode,
#: s per decision), on a Xeon CPU.
PAPER_TABLE_I: dict[tuple[int, int], dict[str, tuple[float, float]]] = {
    (50, 6): {
        "bigcam": (0.67, 0.007),
        "bigmrta": (0.28, 0.004),
        "capam": (0.20, 0.003),
        "feasrnd": (0.002, 2e-5),
    },
    (50, 12): {
        "bigcam": (1.3, 0.007),
        "bigmrta": (0.7, 0.006),
        "capam": (0.28, 0.002),
        "feasrnd": (0.002, 1.6e-4),
    },
    (100, 12): {
        "bigcam": (2.26, 0.012),
        "bigmrta": (1.6, 0.007),
        "capam": (0.64, 0.004),
        "feasrnd": (0.003, 1.7e-5),
    },
    (100, 24): {
        "bigcam": (5.47, 0.012),
        "bigmrta": (4.7, 0.009),
        "capam": (0.92, 0.004),
        "feasrnd": (0.005, 1.8e-5),
    },
    (250, 30): {
        "bigcam": (12.99, 0.02),
        "bigmrta": (23.2, 0.07),
        "capam": (3.03, 0.009),
        "feasrnd": (0.006, 1.8e-5),
    },
    (250, 60): {
        "bigcam": (38.15, 0.04),
        "bigmrta": (67.10, 0.2),
        "capam": (6.39, 0.009),
        "feasrnd": (0.013, 1.8e-5),
    },
    (500, 60): {
        "bigcam": (91.9, 0.09),
        "bigmrta": (174.4, 0.40),
        "capam": (25.5, 0.03),
        "feasrnd": (0.012, 1.9e-5),
    },
    (500, 120): {
        "bigcam": (192.0, 0.11),
        "bigmrta": (464.0, 0.90),
        "capam": (35.6, 0.03),
        "feasrnd": (0.014, 1.9e-5),
    },
}
# The paper's BiG-CAM ran on the reduced ("nearest") bigraph at every size it timed.
for _row in PAPER_TABLE_I.values():
    _row["bigcam-nearest"] = _row["bigcam"]

DASH = "—"


def label(method: str) -> str:
    """The paper's name of a method where it has one, else its registry name."""
    return PAPER_LABELS.get(method, method)


def _g(x: float, digits: int = 3) -> str:
    """A number with ``digits`` significant digits (a dash for NaN)."""
    if x is None or not math.isfinite(x):
        return DASH
    return f"{x:.{digits}g}"


def _pct(x: float, digits: int = 1) -> str:
    return DASH if x is None or not math.isfinite(x) else f"{100 * x:.{digits}f}"


def _p(p: float) -> str:
    if p is None or not math.isfinite(p):
        return "NaN"
    return f"{p:.3g}" if p >= 1e-4 else f"{p:.1e}"


def _table(
    header: Sequence[str], rows: Sequence[Sequence[str]], align: Sequence[str] | None = None
) -> str:
    align = align or ["---"] + ["--:"] * (len(header) - 1)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def mean_table(
    completion: Sequence[Mapping[str, Any]], sizes: Sequence[Size], allocators: Sequence[str]
) -> str:
    """% completion, mean +- std, one row per size, one column per method."""
    by = {(c["size"], c["allocator"]): c for c in completion}
    rows = []
    for s in sizes:
        cells = []
        for m in allocators:
            c = by[(s.label, m)]
            cells.append(f"{_pct(c['mean'])} ± {_pct(c['std'])}" if c["n"] else DASH)
        rows.append([str(s.n_tasks), str(s.n_robots), *cells])
    return _table(
        ["N_T", "N_R"] + [label(m) for m in allocators],
        rows,
        ["--:", "--:"] + ["--:"] * len(allocators),
    )


def completion_table(completion: Sequence[Mapping[str, Any]]) -> str:
    """One row per size and method: n, mean, median, std, min, max (% completion)."""
    rows = [
        [
            c["size"],
            label(c["allocator"]),
            str(c["n"]),
            _pct(c["mean"]),
            _pct(c["median"]),
            _pct(c["std"]),
            _pct(c["min"]),
            _pct(c["max"]),
        ]
        for c in completion
    ]
    return _table(
        ["size", "method", "n", "mean %", "median %", "std %", "min %", "max %"],
        rows,
        ["---", "---"] + ["--:"] * 6,
    )


def tests_table(tests: Sequence[Mapping[str, Any]]) -> str:
    """One row per size and pair: mean difference (points of %), t, p, W, p."""
    rows = [
        [
            t["size"],
            f"{label(t['a'])} vs {label(t['b'])}",
            str(t["n"]),
            _pct(t["mean_diff"], 2),
            _g(t["t_statistic"]),
            _p(t["t_pvalue"]),
            _g(t["w_statistic"]),
            _p(t["w_pvalue"]),
        ]
        for t in tests
    ]
    return _table(
        ["size", "pair (a vs b)", "n", "mean a - b (pp)", "t", "p (t-test)", "W", "p (Wilcoxon)"],
        rows,
        ["---", "---"] + ["--:"] * 6,
    )


def time_table(
    timing: Sequence[Mapping[str, Any]], sizes: Sequence[Size], allocators: Sequence[str]
) -> str:
    """The paper's Table I layout: per method, ours, the paper's, and ours / paper.

    Each cell is ``total per episode (per decision)``, seconds; the ratio cell gives the
    ratio of the totals with the ratio of the per-decision times in parentheses.
    """
    by = {(t["size"], t["allocator"]): t for t in timing}
    header = ["N_T", "N_R"]
    for m in allocators:
        header += [f"{label(m)} ours", f"{label(m)} paper", f"{label(m)} ours/paper"]
    rows = []
    for s in sizes:
        cells = [str(s.n_tasks), str(s.n_robots)]
        for m in allocators:
            t = by[(s.label, m)]
            ours = f"{_g(t['total_s'])} ({_g(t['per_decision_s'], 2)})" if t["n"] else DASH
            theirs = PAPER_TABLE_I.get((s.n_tasks, s.n_robots), {}).get(m)
            if theirs is None or not t["n"]:
                paper_cell = DASH if theirs is None else f"{theirs[0]:g} ({theirs[1]:g})"
                cells += [ours, paper_cell, DASH]
                continue
            ratio_total = _g(t["total_s"] / theirs[0], 2)
            ratio_call = _g(t["per_decision_s"] / theirs[1], 2)
            cells += [ours, f"{theirs[0]:g} ({theirs[1]:g})", f"{ratio_total} ({ratio_call})"]
        rows.append(cells)
    return _table(header, rows, ["--:", "--:"] + ["--:"] * (3 * len(allocators)))


def calls_table(
    timing: Sequence[Mapping[str, Any]], sizes: Sequence[Size], allocators: Sequence[str]
) -> str:
    """Mean decisions per episode, with the allocator calls among them in parentheses."""
    by = {(t["size"], t["allocator"]): t for t in timing}
    rows = [
        [str(s.n_tasks), str(s.n_robots)]
        + [
            f"{by[(s.label, m)]['decisions']:.0f} ({by[(s.label, m)]['policy_calls']:.0f})"
            if by[(s.label, m)]["n"]
            else DASH
            for m in allocators
        ]
        for s in sizes
    ]
    return _table(
        ["N_T", "N_R"] + [label(m) for m in allocators],
        rows,
        ["--:", "--:"] + ["--:"] * len(allocators),
    )


def stdout_tables(
    completion: Sequence[Mapping[str, Any]],
    tests: Sequence[Mapping[str, Any]],
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
) -> str:
    """The tables printed at the end of ``mrta benchmark``."""
    parts = [
        "% task completion (mean ± std over scenarios)",
        mean_table(completion, sizes, allocators),
    ]
    if tests:
        parts += ["", "Paired tests of % completion (two-sided p-values)", tests_table(tests)]
    parts += [
        "",
        ("Decision time, s: total per episode (per decision), ours vs the paper's Table I"),
        time_table(timing, sizes, allocators),
    ]
    return "\n".join(parts)


def report_markdown(
    *,
    completion: Sequence[Mapping[str, Any]],
    tests: Sequence[Mapping[str, Any]],
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    info: Mapping[str, Any],
    plots: Mapping[str, str],
) -> str:
    """The text of ``report.md``; ``plots`` maps a caption to a PNG path relative to it."""
    counts = sorted({c["n"] for c in completion})
    lines = [
        "# mrta benchmark",
        "",
        f"- command: `{info.get('command', '')}`",
        (
            f"- sizes: {', '.join(s.label for s in sizes)}; scenarios per size: "
            f"{', '.join(map(str, counts))}; scenario seed base {info.get('seed', 0)} "
            f"(folder `{info.get('scenarios', '')}`)"
        ),
        f"- methods: {', '.join(f'{label(m)} (`{m}`)' for m in allocators)}",
    ]
    if info.get("skipped"):
        lines.append(
            "- skipped (could not be built): "
            + "; ".join(f"`{name}`: {why}" for name, why in info["skipped"].items())
        )
    lines += [
        (
            f"- backend: {info.get('backend', '')}, workers: {info.get('workers', '')}; "
            f"machine: {info.get('machine', '')}"
        ),
        (
            f"- wall time of this run: {info.get('wall_time_s', float('nan')):.1f} s "
            f"({info.get('episodes_run', 0)} episodes played, {info.get('episodes_reused', 0)} "
            "reused from an earlier run)"
        ),
        "- files: `results.csv` (one row per scenario x method), `summary.json`",
        "",
        "## % task completion",
        "",
        "Mean ± sample standard deviation over the scenarios of each size.",
        "",
        mean_table(completion, sizes, allocators),
        "",
    ]
    for caption, path in plots.items():
        if "completion" in path:
            lines += [f"![{caption}]({path})", ""]
    lines += ["### Statistics per size and method", "", completion_table(completion), ""]
    if tests:
        lines += [
            "## Paired tests",
            "",
            (
                "On the scenarios both methods played: paired t-test (`scipy.stats.ttest_rel`) "
                "and Wilcoxon signed-rank test (`scipy.stats.wilcoxon`, zero differences "
                "dropped), two-sided. All differences 0: p = 1.0; all differences equal but "
                "nonzero: the t-test is undefined (NaN). pp = percentage points."
            ),
            "",
            tests_table(tests),
            "",
        ]
    lines += [
        "## Computing time (the paper's Table I layout)",
        "",
        (
            "Seconds spent in the allocator: total per episode, with the mean per allocator "
            "call in parentheses (a robot whose only option is the depot is not asked). The "
            "paper's figures are from its Table I (a Xeon CPU; for BiG-CAM at the larger sizes "
            "the paper shrinks the bigraph to 6 x 50); ratio = ours / paper. Parallel workers "
            "share the machine, so the timings of a run with several workers are noisier."
        ),
        "",
        time_table(timing, sizes, allocators),
        "",
    ]
    for caption, path in plots.items():
        if "completion" not in path:
            lines += [f"![{caption}]({path})", ""]
    lines += [
        "### Decisions per episode",
        "",
        ("Mean trace records per episode, with the allocator calls among them in parentheses."),
        "",
        calls_table(timing, sizes, allocators),
        "",
    ]
    return "\n".join(lines)


def clean_json(value: Any) -> Any:
    """``value`` with NaN and infinities replaced by None (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {k: clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_json(v) for v in value]
    return value
