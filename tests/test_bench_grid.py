"""mrta.bench.grid: the paper's sizes, scenario sets written once and reused, episode seeds."""

from __future__ import annotations

import pytest

from mrta import generate_scenario
from mrta.bench.grid import (
    PAPER_SIZES,
    QUICK_SIZES,
    Size,
    episode_seed,
    scale_factors,
    scenario_name,
    scenario_set,
)
from mrta.scenario import Scenario


def test_paper_sizes_follow_the_scale_factors():
    assert [s.label for s in PAPER_SIZES] == [
        "50x6",
        "50x12",
        "100x12",
        "100x24",
        "250x30",
        "250x60",
        "500x60",
        "500x120",
    ]
    for size in PAPER_SIZES:
        s_t, s_r = scale_factors(size)
        assert s_t in (1, 2, 5, 10) and s_r in (1, 2)
        assert (size.n_tasks, size.n_robots) == (50 * s_t, 6 * s_t * s_r)
    assert set(QUICK_SIZES) <= set(PAPER_SIZES)


@pytest.mark.parametrize(
    "text, size", [("50x6", Size(50, 6)), ("100/24", Size(100, 24)), ("7X3", Size(7, 3))]
)
def test_size_parse(text, size):
    assert Size.parse(text) == size and Size.parse(size.label) == size


@pytest.mark.parametrize("text", ["50", "50x", "ax6", "0x6", "50x6x2", "50x-1"])
def test_size_parse_refuses(text):
    with pytest.raises(ValueError, match="size"):
        Size.parse(text)


def test_scenario_set_is_written_once_like_mrta_generate(tmp_path):
    size = Size(12, 3)
    first = scenario_set(tmp_path, size, 3, base_seed=5)
    files = sorted((tmp_path / "12x3").glob("*.json"))
    assert [f.stem for f in files] == [scenario_name(size, s) for s in (5, 6, 7)]
    for k, (ref, scenario) in enumerate(first):
        assert (ref.index, ref.seed, ref.name) == (k, 5 + k, f"scenario_12_3_{5 + k:05d}")
        # the same draw as `mrta generate --tasks 12 --robots 3 --seed 5 --count 3`
        assert scenario == generate_scenario(12, 3, 5 + k)
        assert Scenario.load(ref.path) == scenario
    stamps = [f.stat().st_mtime_ns for f in files]
    # a smaller set is a prefix, and existing files are read back, not rewritten
    again = scenario_set(tmp_path, size, 2, base_seed=5)
    assert [r.name for r, _ in again] == [r.name for r, _ in first[:2]]
    assert [f.stat().st_mtime_ns for f in files] == stamps
    assert all(a == b for (_, a), (_, b) in zip(again, first, strict=False))


def test_scenario_set_reuses_edited_files_and_checks_their_size(tmp_path):
    size = Size(10, 2)
    ((ref, scenario),) = scenario_set(tmp_path, size, 1)
    Scenario(
        depot=scenario.depot,
        task_xy=scenario.task_xy,
        demand=scenario.demand,
        deadline=scenario.deadline,
        n_robots=4,
    ).save(ref.path)
    with pytest.raises(ValueError, match="expected 10 / 2"):
        scenario_set(tmp_path, size, 1)


def test_scenario_set_refuses_bad_counts(tmp_path):
    with pytest.raises(ValueError, match="count"):
        scenario_set(tmp_path, Size(5, 1), 0)
    with pytest.raises(ValueError, match="seed"):
        scenario_set(tmp_path, Size(5, 1), 1, base_seed=-1)


def test_episode_seed_depends_on_the_scenario_only():
    seeds = {episode_seed(size, k) for size in PAPER_SIZES for k in range(100)}
    assert len(seeds) == 800  # distinct across sizes and scenarios
    assert episode_seed(Size(50, 6), 3) == episode_seed(Size(50, 6), 3)
    assert all(0 <= s < 2**32 for s in seeds)
