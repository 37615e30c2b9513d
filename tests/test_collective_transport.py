"""The MRTA-CT rules, checked by property tests over random scenarios and every built-in policy."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta import DEPOT, Allocator, CollectiveTransport, Policy, generate_scenario, run_episode
from mrta.simulate import parse_trace
from mrta.testing import check_trace


class RandomWithDepot(Policy):
    """Feasible tasks or the depot at random: exercises waiting at the depot and early returns."""

    name = "random-depot"

    def reset(self, scenario, rng):
        self.rng = rng

    def decide(self, state, robot):
        options = np.concatenate([[DEPOT], np.flatnonzero(state.feasible[robot]) + 1])
        return int(self.rng.choice(options))


scenarios = st.builds(
    lambda n_t, n_r, seed, cap, rng, dl, speed: generate_scenario(
        n_t, n_r, seed, capacity=cap, range=rng, deadline=dl, speed=speed
    ),
    n_t=st.integers(1, 60),
    n_r=st.integers(1, 12),
    seed=st.integers(0, 2**31),
    cap=st.sampled_from([1, 2, 6, 10]),
    rng=st.sampled_from([0.3, 1.0, 1.5, 4.0]),  # 0.3 km and 1 km are too short for many tasks
    dl=st.sampled_from([(165.0, 550.0), (1.0, 20.0), (5.0, 600.0)]),  # (1, 20) s: no trip fits
    speed=st.sampled_from([0.01, 0.05]),
)


def policies():
    return [Allocator("bigmrta"), Allocator("feasrnd"), RandomWithDepot()]


@settings(max_examples=60)
@given(scenario=scenarios, seed=st.integers(0, 1000))
def test_every_rule_holds_for_every_policy(scenario, seed):
    for policy in policies():
        episode = run_episode(scenario, policy, seed=seed)
        trace = episode.to_trace()
        check_trace(trace)
        parse_trace(trace)  # what we write, we can read
        assert np.isclose(episode.total_reward, episode.completion_rate)


@settings(max_examples=20)
@given(scenario=scenarios, seed=st.integers(0, 1000))
def test_same_seed_same_trace(scenario, seed):
    for make in (lambda: Allocator("feasrnd"), RandomWithDepot, lambda: Allocator("bigmrta")):
        first = run_episode(scenario, make(), seed=seed).to_trace()
        second = run_episode(scenario, make(), seed=seed).to_trace()
        assert first == second


def test_different_seeds_differ_for_random_policy():
    scenario = generate_scenario(50, 6, seed=1)
    traces = {str(run_episode(scenario, Allocator("feasrnd"), seed=s).decisions) for s in range(5)}
    assert len(traces) > 1


def test_state_arrays_are_read_only(small_scenario):
    state = CollectiveTransport().reset(small_scenario)
    for name in ("robot_range", "robot_payload", "feasible", "task_unreserved", "arrival"):
        with pytest.raises(ValueError):
            getattr(state, name)[0] = 0


def test_first_decisions_are_at_time_zero_in_robot_order(small_scenario):
    problem = CollectiveTransport()
    state = problem.reset(small_scenario)
    order = []
    for _ in range(small_scenario.n_robots):
        robot = problem.next_robot(state)
        order.append((robot, state.time))
        task = int(np.flatnonzero(state.feasible[robot])[0]) + 1
        problem.step(state, robot, task)
    assert order == [(r, 0.0) for r in range(small_scenario.n_robots)]


def test_commit_reserves_min_of_payload_and_demand():
    scenario = generate_scenario(5, 2, seed=0, capacity=3, demand=(5, 5))
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    r = problem.next_robot(state)
    record, reward = problem.step(state, r, 1)
    assert record["delivered"] == 3 and reward == 0.0
    assert state.task_unreserved[0] == 2 and state.robot_payload[r] == 0
    assert not state.feasible[r].any()  # no payload left: only the depot
    r2 = problem.next_robot(state)
    record, reward = problem.step(state, r2, 1)
    assert record["delivered"] == 2 and reward == pytest.approx(1 / 5)
    assert not state.feasible[:, 0].any()  # fully reserved: no robot may take it


def test_infeasible_and_unknown_actions_are_refused(small_scenario):
    problem = CollectiveTransport()
    state = problem.reset(small_scenario)
    robot = problem.next_robot(state)
    with pytest.raises(ValueError, match=r"not 0 .depot. or a task"):
        problem.step(state, robot, small_scenario.n_tasks + 1)
    with pytest.raises(ValueError, match="must be an int"):
        problem.step(state, robot, 1.5)
    with pytest.raises(ValueError, match="turn to decide"):
        problem.step(state, robot + 1, 0)
    far = generate_scenario(3, 1, seed=0, range=0.01)
    state = problem.reset(far)
    problem_robot = problem.next_robot(state)
    assert problem_robot is None  # nothing is reachable: the only robot retires at once


def test_deadline_feasibility_is_exact():
    scenario = generate_scenario(30, 3, seed=5)
    state = CollectiveTransport().reset(scenario)
    d = scenario.distances()
    expected = (d[0, 1:] / scenario.speed <= scenario.deadline) & (
        d[0, 1:] + d[1:, 0] <= scenario.range
    )
    assert (state.feasible == expected[None, :]).all()


def test_waiting_robot_waits_for_the_next_later_robot():
    scenario = generate_scenario(10, 2, seed=2)
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    r0 = problem.next_robot(state)
    task = int(np.flatnonzero(state.feasible[r0])[0]) + 1
    rec0, _ = problem.step(state, r0, task)
    r1 = problem.next_robot(state)
    rec1, _ = problem.step(state, r1, DEPOT)  # wait at the depot
    assert rec1["arrival"] == rec0["arrival"]
    # robot 0 arrives first (tie -> lowest index) and decides before the waiting robot 1
    assert problem.next_robot(state) == 0


def test_lone_waiting_robot_retires():
    scenario = generate_scenario(10, 1, seed=2)
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    robot = problem.next_robot(state)
    record, _ = problem.step(state, robot, DEPOT)
    assert record is None and state.robot_retired[robot]
    assert problem.next_robot(state) is None


@pytest.mark.parametrize("tamper", ["over_deliver", "late", "skip_home", "wrong_completed"])
def test_the_referee_catches_broken_traces(tamper):
    """The referee (mrta.testing.check_trace) is only worth something if it fails on broken
    traces (tests/test_testing.py tampers with many more)."""
    trace = Allocator("bigmrta").run(generate_scenario(30, 3, seed=4)).to_trace()
    task_moves = [d for d in trace["decisions"] if d["action"] > 0]
    if tamper == "over_deliver":
        task_moves[0]["delivered"] += 1
    elif tamper == "late":
        task = task_moves[0]["action"] - 1
        trace["scenario"]["tasks"]["deadline"][task] = task_moves[0]["arrival"] - 1.0
    elif tamper == "skip_home":
        trace["decisions"].pop()
    else:
        trace["completed"] = trace["completed"][1:]
    with pytest.raises(AssertionError):
        check_trace(trace)


def test_a_copy_plays_ahead_without_touching_the_original():
    problem = CollectiveTransport()
    scenario = generate_scenario(30, 4, seed=2)
    state = problem.reset(scenario)
    policy = Allocator("bigmrta")
    policy.reset(scenario, np.random.default_rng(0))
    for robot, has_choice in problem.decisions(state):
        problem.step(state, robot, policy.decide(state, robot) if has_choice else DEPOT)
        if state.time > 100:
            break
    before = {k: np.array(v) for k, v in vars(state).items() if isinstance(v, np.ndarray)}
    copy = state.copy()
    for robot, has_choice in problem.decisions(copy):
        problem.step(copy, robot, policy.decide(copy, robot) if has_choice else DEPOT)
    assert copy.robot == -1 and state.robot >= 0
    for key, value in before.items():
        assert np.array_equal(getattr(state, key), value), key
    assert not copy.feasible.flags.writeable and copy.feasible.base is not state.feasible.base


def test_a_known_only_copy_never_sees_future_releases_or_failures():
    problem = CollectiveTransport()
    scenario = generate_scenario(20, 3, seed=1, release_fraction=0.8, failure_fraction=1.0)
    state = problem.reset(scenario)
    problem.next_robot(state)
    copy = state.copy(known_only=True)
    for robot, _ in problem.decisions(copy):
        problem.step(copy, robot, DEPOT)
    assert not copy.robot_failed.any()
    assert np.array_equal(copy.task_released, state.task_released)
