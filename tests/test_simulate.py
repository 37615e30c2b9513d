"""run_episode, the Episode and the trace format's reader."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mrta import (
    Allocator,
    CollectiveTransport,
    IncentiveModel,
    generate_scenario,
    run_episode,
    simulate,
)
from mrta.simulate import DECISIONS_PER_LINE_WARNING, parse_trace


class _Uniform(IncentiveModel):
    """Every feasible edge weighs 1: ties everywhere."""

    name = "uniform"

    def weights(self, state):
        return state.feasible.astype(np.float64)


def test_the_episode_loop_is_the_problems_generator():
    problem = CollectiveTransport()
    scenario = generate_scenario(12, 3, seed=1)
    state = problem.reset(scenario)
    by_hand = []
    for robot, has_choice in problem.decisions(state):
        action = int(np.flatnonzero(state.feasible[robot])[0]) + 1 if has_choice else 0
        record, _ = problem.step(state, robot, action)
        if record is not None:
            by_hand.append(record)
    assert state.robot == -1 and state.robot_retired.all()

    class First:
        name = "first"

        def reset(self, scenario, rng):
            pass

        def decide(self, state, robot):
            return int(np.flatnonzero(state.feasible[robot])[0]) + 1

    assert run_episode(scenario, First()).decisions == by_hand


def test_an_exploding_episode_warns_once_and_finishes(monkeypatch):
    assert DECISIONS_PER_LINE_WARNING == 50
    monkeypatch.setattr(simulate, "DECISIONS_PER_LINE_WARNING", 10)  # a small, fast case
    scenario = generate_scenario(20, 100, seed=0)  # ties: ~28 decisions per task and robot
    with pytest.warns(RuntimeWarning, match="re-decide at every other robot") as record:
        episode = Allocator(incentive=_Uniform()).run(scenario)
    assert len([w for w in record if "re-decide" in str(w.message)]) == 1
    assert len(episode.decisions) >= 10 * 120
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an ordinary episode does not warn
        Allocator("bigmrta").run(generate_scenario(50, 6, seed=0))


def test_the_trace_round_trips_with_its_plugins():
    episode = Allocator("feasrnd").run(generate_scenario(8, 2, seed=3))
    trace = parse_trace(episode.to_trace())
    assert [p["name"] for p in trace["plugins"]] == ["collective-transport", "feasrnd"]
    bad = dict(episode.to_trace(), plugins=[{"kind": 1}])
    with pytest.raises(ValueError, match="plugins: must be a list of objects of strings"):
        parse_trace(bad)
