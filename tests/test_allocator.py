"""Allocator: the forms of construction, decisions, episodes and validation of plugin outputs."""

from __future__ import annotations

import numpy as np
import pytest
from decision_states import decision_state

from mrta import (
    DEPOT,
    Allocator,
    CollectiveTransport,
    IncentiveModel,
    PluginError,
    Policy,
    generate_scenario,
)
from mrta.testing import check_trace
from mrta_plugins.bigmrta import ExpertIncentive


def _state(n_t=20, n_r=4, seed=0):
    """The state at the first decision (the ``first_decision`` fixture's helper)."""
    return decision_state(generate_scenario(n_t, n_r, seed=seed))


def test_readme_example_runs():
    from mrta import Allocator, generate_scenario

    episode = Allocator("bigmrta").run(generate_scenario(50, 6, seed=0))
    assert 0 < episode.completion_rate <= 1
    assert episode.summary()["decisions"] == len(episode.decisions) > 0


def test_forms_of_construction():
    assert Allocator("bigmrta").matcher.name == "hungarian"
    assert Allocator("bigmrta", matcher="networkx").matcher.name == "networkx"
    assert Allocator(incentive=ExpertIncentive(), matcher="hungarian").name == "bigmrta"
    assert Allocator("feasrnd", seed=0).policy.name == "feasrnd"
    assert Allocator("bigmrta", alpha=100.0).incentive.alpha == 100.0
    with pytest.raises(
        ValueError, match=r"allocator 'nope' is not installed; installed: .*bigmrta"
    ):
        Allocator("nope")
    with pytest.raises(ValueError, match="exactly one"):
        Allocator()
    with pytest.raises(ValueError, match="matcher 'nope' is not installed"):
        Allocator("bigmrta", matcher="nope")
    with pytest.raises(ValueError, match="alpha"):
        Allocator("bigmrta", alpha=-1)
    with pytest.raises(ValueError, match="unknown option 'color'; options: alpha"):
        Allocator("bigmrta", color="red")


def test_expert_incentive_matches_the_formula():
    state = _state()
    w = ExpertIncentive().weights(state)
    d = state.dist
    for r in range(state.n_robots):
        p = state.robot_node[r]
        for i in range(state.n_tasks):
            t = state.robot_next_time[r] + d[p, i + 1] / state.scenario.speed
            slack = state.robot_range[r] - (d[p, i + 1] + d[i + 1, 0])
            expected = max(0.0, slack) * np.exp(-t / 550.0) if state.feasible[r, i] else 0.0
            assert w[r, i] == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_bigmrta_takes_its_matched_task():
    state = _state()
    allocator = Allocator("bigmrta")
    assignment = allocator.matcher.match(allocator.weights(state))
    assert allocator.decide(state, state.robot) == assignment[state.robot] + 1


class _OnlyRobotZero(IncentiveModel):
    """Edges for robot 0 only."""

    def weights(self, state):
        w = np.zeros(state.feasible.shape)
        w[0] = state.feasible[0]
        return w


def _robot_one_deciding():
    """A state where robot 1 decides, with feasible tasks (robot 0 took one first)."""
    problem = CollectiveTransport()
    state = problem.reset(generate_scenario(10, 3, seed=0))
    decisions = problem.decisions(state)
    robot, _ = next(decisions)
    problem.step(state, robot, int(np.flatnonzero(state.feasible[robot])[0]) + 1)
    assert next(decisions)[0] == 1 and state.feasible[1].any()
    return state


def test_unmatched_robot_goes_to_the_depot():
    state = _robot_one_deciding()  # robot 1 has no edge under _OnlyRobotZero
    assert Allocator(incentive=_OnlyRobotZero()).decide(state, 1) == DEPOT


class _OnlyTaskZero(IncentiveModel):
    """Every robot weighs task 1 (column 0) alone, robot r with weight 1 + r, the decider with
    0.5: another robot holds it in the maximum-weight matching and the decider is unmatched."""

    def __init__(self, decider, unmatched=None):
        self.decider = decider
        if unmatched is not None:
            self.unmatched = unmatched

    def weights(self, state):
        w = np.zeros(state.feasible.shape)
        w[:, 0] = state.feasible[:, 0] * (1.0 + np.arange(state.feasible.shape[0]))
        w[self.decider, 0] = 0.5
        w[self.decider, 1:] = 0.0
        return w


@pytest.mark.parametrize("size", [(12, 3), (400, 20)])  # the whole matrix, and the block
def test_an_unmatched_decider_takes_its_best_edge_with_unmatched_best(size):
    state = CollectiveTransport().reset(generate_scenario(*size, seed=1))
    robot = state.robot
    assert state.feasible[:, 0].sum() >= 2 and state.feasible[robot, 0]
    assert Allocator(incentive=_OnlyTaskZero(robot)).decide(state, robot) == DEPOT
    assert Allocator(incentive=_OnlyTaskZero(robot), unmatched="best").decide(state, robot) == 1
    # The incentive's own attribute is the default; the Allocator's argument wins over it.
    assert Allocator(incentive=_OnlyTaskZero(robot, "best")).decide(state, robot) == 1
    given = Allocator(incentive=_OnlyTaskZero(robot, "best"), unmatched="depot")
    assert given.decide(state, robot) == DEPOT


def test_unmatched_best_still_waits_without_an_edge_and_is_checked():
    state = _robot_one_deciding()
    assert Allocator(incentive=_OnlyRobotZero(), unmatched="best").decide(state, 1) == DEPOT
    with pytest.raises(ValueError, match="unmatched 'wait' must be one of depot, best"):
        Allocator("bigmrta", unmatched="wait")
    with pytest.raises(ValueError, match="unmatched applies only to an incentive"):
        Allocator("feasrnd", unmatched="best")
    with pytest.raises(ValueError, match="unmatched: 'x' must be one of depot, best"):
        ExpertIncentive(unmatched="x")
    broken = _OnlyRobotZero()
    broken.unmatched = "never"
    with pytest.raises(ValueError, match="unmatched attribute 'never'"):
        Allocator(incentive=broken)
    assert "unmatched='best'" in repr(Allocator("bigmrta", unmatched="best"))
    assert "unmatched" not in repr(Allocator("bigmrta"))


def test_unmatched_depot_is_the_default_and_best_waits_less():
    # The default rule is the paper's (the traces of a plain allocator do not change); with
    # "best" the robots BiG-MRTA leaves unmatched take a task instead of waiting.
    scenario = generate_scenario(40, 12, seed=3)
    paper = Allocator("bigmrta").run(scenario)
    assert paper.decisions == Allocator("bigmrta", unmatched="depot").run(scenario).decisions
    best = Allocator("bigmrta", unmatched="best").run(scenario)
    assert 0.0 < best.completion_rate <= 1.0
    waits = [d for d in paper.decisions if d["action"] == 0]
    assert waits  # 12 robots for 40 tasks: BiG-MRTA leaves some unmatched
    assert len([d for d in best.decisions if d["action"] == 0]) < len(waits)


def test_infeasible_edges_are_removed():
    class Everywhere(IncentiveModel):
        def weights(self, state):
            return np.ones(state.feasible.shape)

    state = _state(seed=4)
    allocator = Allocator(incentive=Everywhere())
    assert ((allocator.weights(state) > 0) == state.feasible).all()
    episode = allocator.run(generate_scenario(20, 3, seed=1))  # check=True: no infeasible move
    assert check_trace(episode) == [] and episode.completion_rate > 0


@pytest.mark.parametrize(
    "bad,message",
    [
        (lambda s: np.ones((1, 1)), "shape"),
        (lambda s: np.full(s.feasible.shape, np.nan), "not finite"),
        (lambda s: np.full(s.feasible.shape, np.inf), "not finite"),
        (lambda s: -np.ones(s.feasible.shape), "negative"),
    ],
)
def test_bad_incentive_output_names_plugin_and_decision(bad, message):
    class Bad(IncentiveModel):
        name = "bad-incentive"

        def weights(self, state):
            return bad(state)

    state = _state()
    with pytest.raises(
        PluginError,
        match=rf"incentive 'bad-incentive', decision of robot 0 "
        rf"at t=0\.000 s: .*{message}",
    ):
        Allocator(incentive=Bad()).decide(state, state.robot)


@pytest.mark.parametrize(
    "action,message",
    [(99, "is not 0 .depot. or a task"), (1.0, "must be an int"), (None, "must be an int")],
)
def test_bad_policy_action_is_refused(action, message):
    class Bad(Policy):
        name = "bad-policy"

        def decide(self, state, robot):
            return action

    state = _state()
    with pytest.raises(PluginError, match=f"policy 'bad-policy'.*{message}"):
        Allocator(policy=Bad()).decide(state, state.robot)


def test_infeasible_policy_action_is_refused():
    class Infeasible(Policy):
        name = "infeasible"

        def decide(self, state, robot):
            return int(np.flatnonzero(~state.feasible[robot])[0]) + 1

    scenario = generate_scenario(40, 2, seed=0, deadline=(10, 200))
    with pytest.raises(PluginError, match=r"policy 'infeasible'.*not feasible"):
        Allocator(policy=Infeasible()).run(scenario)


def test_run_is_reproducible_and_seedable():
    scenario = generate_scenario(50, 6, seed=2)
    a = Allocator("feasrnd", seed=3)
    assert a.run(scenario).decisions == a.run(scenario).decisions
    assert a.run(scenario, seed=3).decisions == Allocator("feasrnd", seed=3).run(scenario).decisions
    episode = a.run(scenario)
    assert episode.policy_calls <= len(episode.decisions)
    assert episode.decision_time_total >= 0 and episode.decision_times.shape == (
        episode.policy_calls,
    )


def test_trace_round_trip(tmp_path):
    from mrta import load_trace

    episode = Allocator("bigmrta").run(generate_scenario(20, 3, seed=0))
    path = episode.save_trace(tmp_path / "t.json")
    trace = load_trace(path)
    assert trace["decisions"] == episode.decisions and trace["allocator"] == "bigmrta"
    assert trace["scenario"] == episode.scenario


def test_complex_weights_are_refused():
    class Complex(IncentiveModel):
        name = "complex"

        def weights(self, state):
            return np.ones(state.feasible.shape) * (1 + 0j)

    state = _state()
    with pytest.raises(PluginError, match="complex128 are not real numbers"):
        Allocator(incentive=Complex()).decide(state, state.robot)


class _FixedMatcher:
    """A matcher that returns whatever it is told (to test the output check)."""

    name = "fixed"

    def __init__(self, make):
        self.make = make

    def match(self, weights):
        return self.make(weights)


@pytest.mark.parametrize(
    "make,message",
    [
        (lambda w: np.zeros(w.shape[0] + 1, dtype=np.int64), "shape"),
        (lambda w: np.zeros(w.shape[0]), "int array"),
        (lambda w: [0] * w.shape[0], "int array"),
        (lambda w: np.full(w.shape[0], w.shape[1], dtype=np.int64), "outside"),
        (lambda w: np.full(w.shape[0], -2, dtype=np.int64), "below -1"),
        (lambda w: np.zeros(w.shape[0], dtype=np.int64), "matched to two robots"),
        (lambda w: np.where(np.arange(w.shape[0]) == 0, 0, -1), "non-edge"),
    ],
)
def test_a_broken_matching_is_the_matchers_fault(make, message):
    class FirstTaskNoEdge(IncentiveModel):
        def weights(self, state):
            weights = np.ones(state.feasible.shape)
            weights[:, 0] = 0.0  # column 0 holds no edge
            return weights

    state = _state()
    allocator = Allocator(incentive=FirstTaskNoEdge(), matcher=_FixedMatcher(make))
    with pytest.raises(PluginError, match=rf"matcher 'fixed', decision of robot 0 .*{message}"):
        allocator.decide(state, state.robot)


def test_exceptions_inside_plugins_name_the_plugin_package_and_decision():
    class Raising(IncentiveModel):
        name = "raising"

        def weights(self, state):
            raise KeyError("lost")

    state = _state()
    with pytest.raises(
        PluginError, match=r"incentive 'raising', decision of robot 0 at t=0\.000 s: KeyError"
    ) as info:
        Allocator(incentive=Raising()).decide(state, state.robot)
    assert isinstance(info.value.__cause__, KeyError)  # the traceback is kept

    def boom(weights):
        raise ZeroDivisionError("matcher bug")

    with pytest.raises(PluginError, match=r"matcher 'fixed'.*ZeroDivisionError: matcher bug"):
        Allocator("bigmrta", matcher=_FixedMatcher(boom)).decide(state, state.robot)
    with pytest.raises(PluginError, match=r"incentive 'bigmrta' \(mrta [^)]+\)"):
        Allocator("bigmrta").weights(object())


def test_a_bare_policy_that_raises_is_named_by_run_episode():
    from mrta import run_episode

    class Raising(Policy):
        name = "raises"

        def decide(self, state, robot):
            raise RuntimeError("policy bug")

    with pytest.raises(PluginError, match=r"policy 'raises', decision of robot 0 .*RuntimeError"):
        run_episode(generate_scenario(5, 2, seed=0), Raising())


def test_the_trace_records_every_plugin_that_played():
    from mrta import plugins

    episode = Allocator("bigmrta").run(generate_scenario(10, 2, seed=0))
    parts = {p["kind"]: p for p in episode.to_trace()["plugins"]}
    assert set(parts) == {"problem", "incentive", "matcher"}
    entry = plugins.registry().get("incentive", "bigmrta")
    assert parts["incentive"] == {
        "kind": "incentive",
        "name": "bigmrta",
        "plugin": "bigmrta",
        "package": "mrta",
        "version": entry.version,
    }
    assert parts["matcher"]["name"] == "hungarian"


def test_allocator_checks_actions_with_the_problems_rule():
    class Strict(CollectiveTransport):
        def check_action(self, state, robot, action):
            if action != DEPOT:
                raise ValueError(f"robot {robot} at t=0: only the depot today")
            return action

    allocator = Allocator("feasrnd", problem=Strict())
    state = _state()
    with pytest.raises(PluginError, match=r"policy 'feasrnd'.*only the depot today"):
        allocator.decide(state, state.robot)
