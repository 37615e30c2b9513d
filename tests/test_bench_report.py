"""The per-size tables of mrta.bench.report: one row per size, one column per method, a dash
where a method has no episodes of that size."""

from __future__ import annotations

from mrta.bench.grid import Size
from mrta.bench.report import DASH, calls_table, decision_ms_table, mean_table

SIZES = [Size(50, 6), Size(100, 12)]
METHODS = ["bigmrta", "mine"]


def _timing() -> list[dict[str, object]]:
    def record(size: str, method: str, n: int, seconds: float, decisions: float) -> dict:
        return {
            "size": size,
            "allocator": method,
            "n": n,
            "per_decision_s": seconds,
            "decisions": decisions,
            "policy_calls": decisions / 2,
        }

    return [
        record("50x6", "bigmrta", 3, 0.0012, 80.0),
        record("50x6", "mine", 3, 0.0034, 90.0),
        record("100x12", "bigmrta", 3, 0.0025, 160.0),
        record("100x12", "mine", 0, 0.0, 0.0),
    ]


def _rows(table: str) -> list[list[str]]:
    lines = table.splitlines()
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]


def test_mean_table_cells_and_dash() -> None:
    completion = [
        {"size": "50x6", "allocator": "bigmrta", "n": 2, "mean": 0.5, "std": 0.25},
        {"size": "50x6", "allocator": "mine", "n": 2, "mean": 0.75, "std": 0.0},
        {"size": "100x12", "allocator": "bigmrta", "n": 0, "mean": None, "std": None},
        {"size": "100x12", "allocator": "mine", "n": 2, "mean": 1.0, "std": 0.0},
    ]
    table = mean_table(completion, SIZES, METHODS, {"mine": "Mine"})
    assert table.splitlines()[0] == "| N_T | N_R | bigmrta | Mine |"
    assert _rows(table) == [
        ["50", "6", "50.0 ± 25.0", "75.0 ± 0.0"],
        ["100", "12", DASH, "100.0 ± 0.0"],
    ]


def test_decision_ms_table_in_milliseconds() -> None:
    rows = _rows(decision_ms_table(_timing(), SIZES, METHODS))
    assert rows == [["50", "6", "1.2", "3.4"], ["100", "12", "2.5", DASH]]


def test_calls_table_decisions_and_calls() -> None:
    rows = _rows(calls_table(_timing(), SIZES, METHODS))
    assert rows == [["50", "6", "80 (40)", "90 (45)"], ["100", "12", "160 (80)", DASH]]
