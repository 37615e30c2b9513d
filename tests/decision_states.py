"""Test helpers: decision states met on seeded scenarios (``first_decision`` in conftest.py
hands out :func:`decision_state`; the learned-model tests use :func:`random_states`)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mrta import CollectiveTransport, Scenario, State, generate_scenario


def decision_state(scenario: Scenario, decisions: int = 0, seed: int = 0) -> State:
    """The state of an episode of ``scenario`` at its decision number ``decisions`` (0: the
    first); the decisions before it go to a feasible task drawn at random (seeded by ``seed``),
    or to the depot. ``state.robot`` is the robot deciding."""
    problem, rng = CollectiveTransport(), np.random.default_rng(seed)
    state = problem.reset(scenario)
    for count, (robot, _) in enumerate(problem.decisions(state)):
        if count == decisions:
            return state
        feasible = np.flatnonzero(state.feasible[robot])
        problem.step(state, robot, int(rng.choice(feasible)) + 1 if feasible.size else 0)
    raise AssertionError(f"the episode ended before decision {decisions}: ask for fewer")


def random_states(
    n_tasks: int, n_robots: int, count: int, seed: int
) -> Iterator[tuple[State, int]]:
    """Decision states (with a choice) met by Feas-Rnd on seeded scenarios."""
    problem, rng = CollectiveTransport(), np.random.default_rng(seed)
    found = 0
    while found < count:
        state = problem.reset(generate_scenario(n_tasks, n_robots, seed=int(rng.integers(10**9))))
        for robot, has_choice in problem.decisions(state):
            if found >= count:
                break
            feasible = np.flatnonzero(state.feasible[robot])
            if has_choice:
                found += 1
                yield state, robot
            action = int(rng.choice(feasible)) + 1 if feasible.size else 0
            problem.step(state, robot, action)


def in_other_units(s: Scenario, length: float, time: float, demand: int = 1) -> Scenario:
    """The same scenario in other units: km x length, s x time, units of demand x demand."""
    per_robot = lambda v: v if not isinstance(v, np.ndarray) else v.copy()  # noqa: E731
    return Scenario(
        depot=s.depot * length,
        task_xy=s.task_xy * length,
        demand=s.demand * demand,
        deadline=s.deadline * time,
        n_robots=s.n_robots,
        capacity=per_robot(s.capacity) * demand,
        range=per_robot(s.range) * length,
        speed=per_robot(s.speed) * (length / time),
        release=None if s.release is None else s.release * time,
        failure=None if s.failure is None else s.failure * time,
    )
