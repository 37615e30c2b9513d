"""mrta.bench.stats against hand-computed values, and the degenerate cases without warnings."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import stats as sst

from mrta.bench.stats import completion_stats, describe, paired_tests, pairwise_tests, timing_stats


def test_describe_by_hand():
    d = describe([0.2, 0.4, 0.4, 1.0])
    assert d["n"] == 4 and d["mean"] == pytest.approx(0.5)
    assert d["median"] == pytest.approx(0.4)
    # sample variance: (0.09 + 0.01 + 0.01 + 0.25) / 3 = 0.12
    assert d["std"] == pytest.approx(math.sqrt(0.12))
    assert (d["min"], d["max"]) == (0.2, 1.0)
    one = describe([0.3])
    assert one["mean"] == 0.3 and math.isnan(one["std"])
    assert describe([])["n"] == 0 and math.isnan(describe([])["mean"])


def test_paired_t_test_by_hand():
    a = [1.0, 2.0, 3.0, 4.0]
    b = [0.0, 2.0, 1.0, 1.0]
    # d = 1, 0, 2, 3: mean 1.5, sample sd sqrt(5/3), t = 1.5 / (sd / 2)
    t = 1.5 / (math.sqrt(5 / 3) / 2)
    out = paired_tests(a, b)
    assert out["n"] == 4 and out["mean_diff"] == pytest.approx(1.5)
    assert out["t_statistic"] == pytest.approx(t)
    assert out["t_pvalue"] == pytest.approx(2 * sst.t.sf(t, df=3))
    assert out["t_pvalue"] == pytest.approx(0.1027, abs=1e-4)


def test_wilcoxon_exact_by_hand():
    # five positive differences of distinct size: W- = 0, exact two-sided p = 2 / 2^5
    out = paired_tests([1.0, 2.0, 3.0, 4.0, 5.0], [0.0] * 5)
    assert out["w_statistic"] == 0.0
    assert out["w_pvalue"] == pytest.approx(2 / 32)
    # one negative difference of rank 1: W = 1, p = 2 * 2 / 32
    out = paired_tests([-1.0, 2.0, 3.0, 4.0, 5.0], [0.0] * 5)
    assert out["w_statistic"] == 1.0 and out["w_pvalue"] == pytest.approx(4 / 32)


def _silent(a, b):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return paired_tests(a, b)


def test_identical_methods_give_p_one_without_warnings():
    a = np.array([0.62, 0.7, 0.58, 0.66])
    out = _silent(a, a.copy())
    assert out["t_pvalue"] == 1.0 and out["w_pvalue"] == 1.0
    assert out["t_statistic"] == 0.0 and out["mean_diff"] == 0.0


def test_constant_shift_t_test_is_nan_wilcoxon_computed():
    a = np.array([0.62, 0.7, 0.58, 0.66, 0.5, 0.54])
    out = _silent(a + 0.1, a)  # differences equal up to rounding
    assert math.isnan(out["t_statistic"]) and math.isnan(out["t_pvalue"])
    assert out["w_pvalue"] == pytest.approx(2 / 64)
    assert out["mean_diff"] == pytest.approx(0.1)


def test_too_few_pairs_and_mismatched_shapes():
    out = _silent([0.5], [0.4])
    assert all(math.isnan(out[k]) for k in ("t_pvalue", "w_pvalue"))
    with pytest.raises(ValueError, match="shapes"):
        paired_tests([1.0, 2.0], [1.0])


def _rows():
    rows = []
    for k, (x, y) in enumerate([(0.5, 0.3), (0.6, 0.4), (0.7, 0.2)]):
        for m, v, t in (("A", x, 0.2), ("B", y, 0.01)):
            rows.append(
                {
                    "size": "10x2",
                    "scenario": f"s{k}",
                    "allocator": m,
                    "completion_rate": v,
                    "decision_time_total_s": t * (k + 1),
                    "decision_time_mean_s": t / 10,
                    "decisions": 10 + k,
                    "policy_calls": 8,
                }
            )
    return rows


def test_tables_from_rows():
    rows = _rows()
    comp = completion_stats(rows, ["10x2"], ["A", "B"])
    assert [c["allocator"] for c in comp] == ["A", "B"]
    assert comp[0]["mean"] == pytest.approx(0.6) and comp[1]["median"] == pytest.approx(0.3)
    (test,) = pairwise_tests(rows, ["10x2"], ["A", "B"])
    assert (test["a"], test["b"], test["n"]) == ("A", "B", 3)
    assert test["mean_diff"] == pytest.approx(0.3)
    assert test["t_pvalue"] == pytest.approx(sst.ttest_rel([0.5, 0.6, 0.7], [0.3, 0.4, 0.2]).pvalue)
    timing = {t["allocator"]: t for t in timing_stats(rows, ["10x2"], ["A", "B"])}
    assert timing["A"]["total_s"] == pytest.approx(0.4)  # (0.2 + 0.4 + 0.6) / 3
    assert timing["B"]["per_decision_s"] == pytest.approx(0.001)
    assert timing["A"]["decisions"] == pytest.approx(11)


def test_pairs_use_common_scenarios_only():
    rows = [r for r in _rows() if not (r["allocator"] == "B" and r["scenario"] == "s2")]
    (test,) = pairwise_tests(rows, ["10x2"], ["A", "B"])
    assert test["n"] == 2 and test["mean_diff"] == pytest.approx(0.2)
