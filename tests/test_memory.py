"""The size guard: a 5000-task / 1000-robot scenario runs; one that cannot fit is refused."""

from __future__ import annotations

import pytest

from mrta import Allocator, CollectiveTransport, generate_scenario
from mrta.memory import available_bytes, check_fits, episode_bytes


def test_estimate_grows_with_size_and_counts_the_big_arrays():
    small, big = episode_bytes(50, 6), episode_bytes(5000, 1000)
    assert small < big
    assert big >= 5001**2 * 8 + 5000 * 1000 * 17  # distances + arrival, margin, mask at least


def test_refused_up_front_with_the_memory_it_would_need():
    with pytest.raises(ValueError, match=r"5000 tasks x 1000 robots needs about 0\.\d GiB"):
        check_fits(5000, 1000, available=2**28)
    check_fits(50, 6, available=2**28)
    assert available_bytes() > 0


def test_huge_scenario_is_refused_before_allocating():
    scenario = generate_scenario(200_000, 10, seed=0)  # 200k tasks: ~600 GiB of distances
    with pytest.raises(ValueError, match=r"needs about .* GiB of memory"):
        CollectiveTransport().reset(scenario)


def test_5000_tasks_1000_robots_runs():
    scenario = generate_scenario(5000, 1000, seed=0)
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    policy = Allocator("feasrnd")
    for count, (robot, _) in enumerate(problem.decisions(state)):
        problem.step(state, robot, policy.decide(state, robot))
        if count == 49:
            break
    assert state.task_unreserved.sum() < scenario.demand.sum()
