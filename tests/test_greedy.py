"""Greedy: the feasible task reached first, the depot when none."""

from __future__ import annotations

import dataclasses

import numpy as np
from decision_states import random_states

from mrta import Allocator, generate_scenario
from mrta.interfaces import DEPOT
from mrta.problems.collective_transport import CollectiveTransport
from mrta_plugins.greedy import Greedy


def test_greedy_takes_the_feasible_task_it_reaches_first() -> None:
    # against every feasible task's arrival, computed here from the distances and speed
    policy = Greedy()
    for state, robot in random_states(30, 4, 25, seed=5):
        action = policy.decide(state, robot)
        feasible = np.flatnonzero(state.feasible[robot]) + 1
        assert action in feasible
        node, speed = state.robot_node[robot], state.scenario.robot_speed[robot]
        arrival = state.robot_next_time[robot] + state.dist[node, feasible] / speed
        assert arrival[feasible == action][0] == arrival.min()


def test_greedy_goes_to_the_depot_when_nothing_is_feasible_and_ties_go_low() -> None:
    scenario = generate_scenario(6, 2, seed=1)
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    policy = Greedy()
    robot = next(r for r, choice in problem.decisions(state) if choice)
    state._feasible[robot] = False  # a state with no feasible task
    assert policy.decide(state, robot) == DEPOT
    # two tasks at the same place, nearest the depot: the first decision takes the lower one
    twin = scenario.task_xy.copy()
    twin[2] = twin[4] = np.asarray(scenario.depot) + 1e-3
    twins = problem.reset(dataclasses.replace(scenario, task_xy=twin))
    robot = next(r for r, choice in problem.decisions(twins) if choice)
    assert twins.feasible[robot, 2] and twins.feasible[robot, 4]
    assert policy.decide(twins, robot) == 3


def test_greedy_plays_the_same_episode_every_time() -> None:
    scenario = generate_scenario(40, 5, seed=9)
    runs = [Allocator("greedy").run(scenario, seed=s) for s in (0, 1)]
    assert runs[0].decisions == runs[1].decisions  # no generator is drawn
    assert 0 < runs[0].completion_rate <= 1
