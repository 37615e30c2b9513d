"""Statistics of a benchmark: completion per method and size, paired tests, computing time.

Completion rates are fractions (0..1); the report shows them in %. ``std`` is the sample
standard deviation (ddof = 1; NaN for a single scenario).

Paired tests (:func:`paired_tests`) compare two methods on the same scenarios: the paired t-test
(``scipy.stats.ttest_rel``) and the Wilcoxon signed-rank test (``scipy.stats.wilcoxon``,
zero differences dropped, exact p when scipy can, else the normal approximation), both two-sided.
Degenerate cases give defined values without warnings:

- every difference is 0 (the methods did the same on every scenario): both p-values are 1.0
  and both statistics 0.0 (no evidence of a difference);
- every difference is the same nonzero value: the t statistic is undefined (zero variance), so
  t and its p-value are NaN; the Wilcoxon test is computed as usual;
- fewer than 2 pairs: every statistic and p-value is NaN.

Differences closer than 1e-12 are taken as equal (completion rates k / N_T carry rounding noise).

Only rows whose ``status`` is ``ok`` count: an episode stopped by the time limit has no
completion rate or timing (:func:`timeouts` lists them).
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats as _scipy_stats

#: Differences within this distance of each other (or of 0) count as equal.
TOLERANCE = 1e-12


def describe(values: Sequence[float] | np.ndarray) -> dict[str, float]:
    """n, mean, median, std (ddof = 1), min and max of a sample (NaN where undefined)."""
    x = np.asarray(values, dtype=np.float64)
    if x.size == 0:
        nan = float("nan")
        return {"n": 0, "mean": nan, "median": nan, "std": nan, "min": nan, "max": nan}
    return {
        "n": int(x.size),
        "mean": float(x.mean()),
        "median": float(np.median(x)),
        "std": float(x.std(ddof=1)) if x.size > 1 else float("nan"),
        "min": float(x.min()),
        "max": float(x.max()),
    }


def paired_tests(
    a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray
) -> dict[str, float]:
    """Paired t-test and Wilcoxon signed-rank test of ``a`` against ``b`` (same scenarios).

    Returns n, mean_diff (mean of a - b), t_statistic, t_pvalue, w_statistic, w_pvalue; the
    degenerate cases are those of the module docstring.
    """
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"paired samples: shapes {x.shape} and {y.shape} must be equal and 1-D")
    nan = float("nan")
    out = {
        "n": int(x.size),
        "mean_diff": float(np.mean(x - y)) if x.size else nan,
        "t_statistic": nan,
        "t_pvalue": nan,
        "w_statistic": nan,
        "w_pvalue": nan,
    }
    if x.size < 2:
        return out
    diff = x - y
    if np.all(np.abs(diff) <= TOLERANCE):
        out.update(t_statistic=0.0, t_pvalue=1.0, w_statistic=0.0, w_pvalue=1.0)
        return out
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        if np.ptp(diff) > TOLERANCE:
            t = _scipy_stats.ttest_rel(x, y)
            out.update(t_statistic=float(t.statistic), t_pvalue=float(t.pvalue))
        # Drop the differences that are zero up to rounding before ranking.
        nonzero = np.where(np.abs(diff) <= TOLERANCE, 0.0, diff)
        w = _scipy_stats.wilcoxon(nonzero, zero_method="wilcox")
        out.update(w_statistic=float(w.statistic), w_pvalue=float(w.pvalue))
    return out


def _played(row: dict[str, Any]) -> bool:
    """The episode ran to its end (rows without a status are from before statuses existed)."""
    return row.get("status", "ok") == "ok"


def _completion(rows: Sequence[dict[str, Any]], size: str, allocator: str) -> dict[str, float]:
    return {
        r["scenario"]: float(r["completion_rate"])
        for r in rows
        if r["size"] == size and r["allocator"] == allocator and _played(r)
    }


def timeouts(
    rows: Sequence[dict[str, Any]], sizes: Sequence[str], allocators: Sequence[str]
) -> list[dict[str, Any]]:
    """Per size and allocator with at least one: the episodes stopped by the time limit
    (``n`` and the scenario names)."""
    out = []
    for size in sizes:
        for allocator in allocators:
            names = [
                r["scenario"]
                for r in rows
                if r["size"] == size
                and r["allocator"] == allocator
                and r.get("status") == "timeout"
            ]
            if names:
                out.append(
                    {"size": size, "allocator": allocator, "n": len(names), "scenarios": names}
                )
    return out


def completion_stats(
    rows: Sequence[dict[str, Any]], sizes: Sequence[str], allocators: Sequence[str]
) -> list[dict[str, Any]]:
    """Per size and allocator: the :func:`describe` of its completion rates (fractions)."""
    out = []
    for size in sizes:
        for allocator in allocators:
            values = list(_completion(rows, size, allocator).values())
            out.append({"size": size, "allocator": allocator, **describe(values)})
    return out


def pairwise_tests(
    rows: Sequence[dict[str, Any]], sizes: Sequence[str], allocators: Sequence[str]
) -> list[dict[str, Any]]:
    """Per size, every pair (a, b) of allocators in the given order: :func:`paired_tests`.

    Pairs are formed on the scenarios both methods played; ``mean_diff`` is a - b.
    """
    out = []
    for size in sizes:
        by_method = {m: _completion(rows, size, m) for m in allocators}
        for a, b in itertools.combinations(allocators, 2):
            common = sorted(set(by_method[a]) & set(by_method[b]))
            x = [by_method[a][s] for s in common]
            y = [by_method[b][s] for s in common]
            out.append({"size": size, "a": a, "b": b, **paired_tests(x, y)})
    return out


def timing_stats(
    rows: Sequence[dict[str, Any]], sizes: Sequence[str], allocators: Sequence[str]
) -> list[dict[str, Any]]:
    """Per size and allocator: means over scenarios of the decision time per episode (s), per
    allocator call (s), and of the decisions and allocator calls per episode."""
    out = []
    for size in sizes:
        for allocator in allocators:
            mine = [
                r for r in rows if r["size"] == size and r["allocator"] == allocator and _played(r)
            ]

            def mean(column: str, rows_: list[dict[str, Any]] = mine) -> float:
                return float(np.mean([r[column] for r in rows_])) if rows_ else math.nan

            out.append(
                {
                    "size": size,
                    "allocator": allocator,
                    "n": len(mine),
                    "total_s": mean("decision_time_total_s"),
                    "per_decision_s": mean("decision_time_mean_s"),
                    "decisions": mean("decisions"),
                    "policy_calls": mean("policy_calls"),
                }
            )
    return out
