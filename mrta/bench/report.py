"""The benchmark report: markdown tables (``report.md``), the JSON summary, the terminal summary.

Tables:
- mean completion (% per size and method, mean +- std);
- completion statistics (n, mean, median, std, min, max per size and method);
- paired tests (t-test and Wilcoxon p-values for every pair of methods at each size);
- computing time in the layout of the paper's Table I: total decision time per episode with
  the time per decision in parentheses, ours beside the paper's and the ratio ours / paper;
- the plugins that played (kind, name, package and version).

Methods are shown by their labels (``labels``: registry name -> the plugin's ``label``, see
:func:`mrta.bench.benchmark.allocator_labels`); a name without one is shown as it is. The
terminal gets :func:`terminal_summary` (mean completion, the best method per size, time per
decision); the full tables go to ``report.md``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from mrta.bench import paper
from mrta.bench.grid import Size

DASH = "—"


Labels = Mapping[str, str] | None


def label(method: str, labels: Labels = None) -> str:
    """The label of ``method`` in ``labels``, else its registry name."""
    return (labels or {}).get(method) or method


def _g(x: float | None, digits: int = 3) -> str:
    """A number with ``digits`` significant digits (a dash for NaN)."""
    if x is None or not math.isfinite(x):
        return DASH
    return f"{x:.{digits}g}"


def _pct(x: float | None, digits: int = 1) -> str:
    return DASH if x is None or not math.isfinite(x) else f"{100 * x:.{digits}f}"


def _p(p: float | None) -> str:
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


def _size_table(
    records: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Labels,
    cell: Callable[[Mapping[str, Any]], str],
) -> str:
    """One row per size (N_T, N_R), one column per method: ``cell`` of the method's record of
    that size, a dash where it has no episodes."""
    by = {(r["size"], r["allocator"]): r for r in records}
    rows = [
        [str(s.n_tasks), str(s.n_robots)]
        + [cell(by[(s.label, m)]) if by[(s.label, m)]["n"] else DASH for m in allocators]
        for s in sizes
    ]
    return _table(
        ["N_T", "N_R"] + [label(m, labels) for m in allocators],
        rows,
        ["--:", "--:"] + ["--:"] * len(allocators),
    )


def mean_table(
    completion: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Labels = None,
) -> str:
    """% completion, mean +- std, one row per size, one column per method."""
    return _size_table(
        completion, sizes, allocators, labels, lambda c: f"{_pct(c['mean'])} ± {_pct(c['std'])}"
    )


def completion_table(completion: Sequence[Mapping[str, Any]], labels: Labels = None) -> str:
    """One row per size and method: n, mean, median, std, min, max (% completion)."""
    rows = [
        [
            c["size"],
            label(c["allocator"], labels),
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


def tests_table(tests: Sequence[Mapping[str, Any]], labels: Labels = None) -> str:
    """One row per size and pair: mean difference (points of %), t, p, W, p."""
    rows = [
        [
            t["size"],
            f"{label(t['a'], labels)} vs {label(t['b'], labels)}",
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
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Labels = None,
) -> str:
    """The paper's Table I layout: per method, ours, the paper's, and ours / paper.

    Each cell is ``total per episode (per decision)``, seconds; the ratio cell gives the
    ratio of the totals with the ratio of the per-decision times in parentheses. The paper's
    figures come from :mod:`mrta.bench.paper`.
    """
    by = {(t["size"], t["allocator"]): t for t in timing}
    header = ["N_T", "N_R"]
    for m in allocators:
        name = label(m, labels)
        header += [f"{name} ours", f"{name} paper", f"{name} ours/paper"]
    rows = []
    for s in sizes:
        cells = [str(s.n_tasks), str(s.n_robots)]
        for m in allocators:
            t = by[(s.label, m)]
            ours = f"{_g(t['total_s'])} ({_g(t['per_decision_s'], 2)})" if t["n"] else DASH
            theirs = paper.table_i(s.n_tasks, s.n_robots, m)
            if theirs is None or not t["n"]:
                paper_cell = DASH if theirs is None else f"{theirs[0]:g} ({theirs[1]:g})"
                cells += [ours, paper_cell, DASH]
                continue
            ratio_total = _g(t["total_s"] / theirs[0], 2)
            ratio_call = _g(t["per_decision_s"] / theirs[1], 2)
            cells += [ours, f"{theirs[0]:g} ({theirs[1]:g})", f"{ratio_total} ({ratio_call})"]
        rows.append(cells)
    return _table(header, rows, ["--:", "--:"] + ["--:"] * (3 * len(allocators)))


def decision_ms_table(
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Labels = None,
) -> str:
    """Mean time per allocator call, ms, one row per size, one column per method."""
    return _size_table(timing, sizes, allocators, labels, lambda t: _g(1e3 * t["per_decision_s"]))


def calls_table(
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Labels = None,
) -> str:
    """Mean decisions per episode, with the allocator calls among them in parentheses."""
    return _size_table(
        timing,
        sizes,
        allocators,
        labels,
        lambda t: f"{t['decisions']:.0f} ({t['policy_calls']:.0f})",
    )


def best_per_size(
    completion: Sequence[Mapping[str, Any]],
    tests: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Labels = None,
) -> list[str]:
    """One line per size: the method of highest mean completion, and its paired t-test against
    the runner-up (difference in percentage points, two-sided p)."""
    means = {(c["size"], c["allocator"]): c for c in completion}
    pairs = {(t["size"], t["a"], t["b"]): t for t in tests}
    width = max((len(s.label) for s in sizes), default=0)
    lines = []
    for s in sizes:
        ranked = sorted(
            (m for m in allocators if means[(s.label, m)]["n"]),
            key=lambda m: -means[(s.label, m)]["mean"],
        )
        if not ranked:
            continue
        best = ranked[0]
        line = f"{s.label:<{width}}  {label(best, labels)} {_pct(means[(s.label, best)]['mean'])} %"
        if len(ranked) > 1:
            second = ranked[1]
            test = pairs.get((s.label, best, second))
            sign = 1.0
            if test is None:
                test, sign = pairs.get((s.label, second, best)), -1.0
            if test is not None:
                diff = sign * test["mean_diff"] if math.isfinite(test["mean_diff"]) else math.nan
                line += (
                    f", {100 * diff:+.2f} pp over {label(second, labels)} "
                    f"(paired t-test p = {_p(test['t_pvalue'])})"
                )
        lines.append(line)
    return lines


def stdout_tables(
    completion: Sequence[Mapping[str, Any]],
    tests: Sequence[Mapping[str, Any]],
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Labels = None,
) -> str:
    """The full tables: mean completion, every paired test, the Table I layout."""
    parts = [
        "% task completion (mean ± std over scenarios)",
        mean_table(completion, sizes, allocators, labels),
    ]
    if tests:
        parts += [
            "",
            "Paired tests of % completion (two-sided p-values)",
            tests_table(tests, labels),
        ]
    parts += [
        "",
        "Decision time, s: total per episode (per decision), ours vs the paper's Table I",
        time_table(timing, sizes, allocators, labels),
    ]
    return "\n".join(parts)


def terminal_summary(
    completion: Sequence[Mapping[str, Any]],
    tests: Sequence[Mapping[str, Any]],
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    labels: Labels = None,
    *,
    timeouts: Sequence[Mapping[str, Any]] = (),
    report: str = "",
) -> str:
    """What ``mrta benchmark`` prints: mean completion per size and method, the best method per
    size against the runner-up, the mean time per decision, and where the full tables are."""
    parts = [
        "% task completion (mean ± std over scenarios)",
        mean_table(completion, sizes, allocators, labels),
    ]
    best = best_per_size(completion, tests, sizes, allocators, labels)
    if best and len(allocators) > 1:
        parts += ["", "Best per size:", *(f"  {line}" for line in best)]
    parts += [
        "",
        "Time per decision (allocator call), ms, mean over scenarios",
        decision_ms_table(timing, sizes, allocators, labels),
    ]
    if timeouts:
        parts += [
            "",
            "Episodes stopped by the time limit (not in the statistics): "
            + ", ".join(
                f"{label(t['allocator'], labels)} at {t['size']}: {t['n']}" for t in timeouts
            ),
        ]
    if report:
        parts += [
            "",
            f"Every paired test, the statistics and the paper's Table I: {report}",
        ]
    return "\n".join(parts)


def plugins_table(
    plugins: Mapping[str, Mapping[str, int]], allocators: Sequence[str], labels: Labels = None
) -> str:
    """One row per method: the plugins that played its rows (kind name: package version), with
    the row count of each when rows were made by different ones."""
    rows = []
    for m in allocators:
        seen = plugins.get(m, {})
        if len(seen) <= 1:
            cell = next(iter(seen), "") or DASH
        else:
            cell = "; ".join(f"[{k or 'not recorded'}] ({n} rows)" for k, n in seen.items())
        rows.append([f"{label(m, labels)} (`{m}`)", cell])
    return _table(["method", "plugins (kind name: package version)"], rows, ["---", "---"])


def report_markdown(
    *,
    completion: Sequence[Mapping[str, Any]],
    tests: Sequence[Mapping[str, Any]],
    timing: Sequence[Mapping[str, Any]],
    sizes: Sequence[Size],
    allocators: Sequence[str],
    info: Mapping[str, Any],
    plots: Mapping[str, str],
    labels: Labels = None,
    plugins: Mapping[str, Mapping[str, int]] | None = None,
    timeouts: Sequence[Mapping[str, Any]] = (),
) -> str:
    """The text of ``report.md``; ``plots`` maps a caption to a PNG path relative to it.

    ``plugins``: allocator -> the ``plugins`` cells of its rows -> how many rows;
    ``timeouts``: :func:`mrta.bench.stats.timeouts`.
    """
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
        f"- methods: {', '.join(f'{label(m, labels)} (`{m}`)' for m in allocators)}",
    ]
    if info.get("skipped"):
        lines.append(
            "- skipped (could not be built): "
            + "; ".join(f"`{name}`: {why}" for name, why in info["skipped"].items())
        )
    if info.get("episode_timeout_s") is not None:
        lines.append(f"- episode time limit: {info['episode_timeout_s']:g} s")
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
        "- files: `results.csv` (one row per scenario x method), `summary.json`, `run.json`",
        "",
        "## % task completion",
        "",
        "Mean ± sample standard deviation over the scenarios of each size.",
        "",
        mean_table(completion, sizes, allocators, labels),
        "",
    ]
    if timeouts:
        lines += [
            "### Episodes stopped by the time limit",
            "",
            (
                "These episodes did not finish within the episode time limit: they have no "
                "completion rate and are left out of every statistic below (n counts the "
                "others)."
            ),
            "",
            _table(
                ["size", "method", "n", "scenarios"],
                [
                    [
                        t["size"],
                        label(t["allocator"], labels),
                        str(t["n"]),
                        ", ".join(t["scenarios"]),
                    ]
                    for t in timeouts
                ],
                ["---", "---", "--:", "---"],
            ),
            "",
        ]
    for caption, path in plots.items():
        if "completion" in path:
            lines += [f"![{caption}]({path})", ""]
    lines += ["### Statistics per size and method", "", completion_table(completion, labels), ""]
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
            tests_table(tests, labels),
            "",
        ]
    lines += [
        "## Computing time (the paper's Table I layout)",
        "",
        (
            "Seconds spent in the allocator: total per episode, with the mean per allocator "
            "call in parentheses (a robot whose only option is the depot is not asked). The "
            "paper's figures are from its Table I (a Xeon CPU; for BiG-CAM the paper shrinks "
            "the bigraph to 6 x 50, so both BiG-CAM rows are compared with the same figures); "
            "ratio = ours / paper. Parallel workers share the machine, so the timings of a run "
            "with several workers are noisier."
        ),
        "",
        time_table(timing, sizes, allocators, labels),
        "",
    ]
    for caption, path in plots.items():
        if "completion" not in path:
            lines += [f"![{caption}]({path})", ""]
    lines += [
        "### Decisions per episode",
        "",
        "Mean trace records per episode, with the allocator calls among them in parentheses.",
        "",
        calls_table(timing, sizes, allocators, labels),
        "",
    ]
    if plugins is not None:
        lines += [
            "## Plugins that played",
            "",
            (
                "The kind, name, distribution package and version of every part of each "
                "method, as recorded in the `plugins` column of `results.csv`."
            ),
            "",
            plugins_table(plugins, allocators, labels),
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
