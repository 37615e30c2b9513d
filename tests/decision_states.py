"""Test helper: decision states met on seeded scenarios (shared by the learned-model tests)."""

from __future__ import annotations

import numpy as np

from mrta import CollectiveTransport, generate_scenario


def random_states(n_tasks: int, n_robots: int, count: int, seed: int):
    """Decision states (with a choice) met by Feas-Rnd on seeded scenarios."""
    problem, rng = CollectiveTransport(), np.random.default_rng(seed)
    found = 0
    while found < count:
        state = problem.reset(generate_scenario(n_tasks, n_robots, seed=int(rng.integers(1e9))))
        while (robot := problem.next_robot(state)) is not None and found < count:
            feasible = np.flatnonzero(state.feasible[robot])
            if feasible.size:
                found += 1
                yield state, robot
            action = int(rng.choice(feasible)) + 1 if feasible.size else 0
            problem.step(state, robot, action)
