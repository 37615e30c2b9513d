"""mrta.nn.prior: BiG-MRTA's incentive recomputed from the scale-free v1 inputs."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from decision_states import random_states

from mrta import CollectiveTransport, generate_scenario
from mrta.nn.inputs import from_state
from mrta.nn.prior import expert_actions, expert_assignment, expert_log_incentive
from mrta_plugins.bigmrta import ExpertIncentive

VARIANTS = {
    "speed": (0.005, 0.015),
    "capacity": (4, 8),
    "release_fraction": 0.5,
    "failure_fraction": 0.5,
}


def variant_states(count: int, seed: int):
    """Decision states of a scenario with a mixed fleet, releases and failures."""
    problem = CollectiveTransport()
    state = problem.reset(generate_scenario(40, 6, seed=seed, **VARIANTS))
    rng = np.random.default_rng(seed)
    for n, (robot, _) in enumerate(problem.decisions(state)):
        if n >= count:
            return
        if n % 5 == 0:
            yield state
        feasible = np.flatnonzero(state.feasible[robot])
        problem.step(state, robot, int(rng.choice(feasible)) + 1 if feasible.size else 0)


@pytest.mark.parametrize("source", ["plain", "variants"])
def test_the_prior_is_the_experts_log_incentive_up_to_one_constant(source: str) -> None:
    # On every edge with a positive expert weight, prior - log(weight) is the same number in
    # a state (-log L, L = v H): the matching of exp(prior) is BiG-MRTA's (alpha = H).
    states = (
        [s for s, _ in random_states(50, 6, 4, seed=2)]
        if source == "plain"
        else list(variant_states(60, seed=4))
    )
    assert states
    for state in states:
        prior = expert_log_incentive(from_state(state, observation="v1"))[0].double().numpy()
        assert np.isfinite(prior).all()
        weights = ExpertIncentive(alpha="deadline").weights(state)
        edges = state.feasible & (weights > 0)
        if not edges.any():
            continue
        offset = prior[edges] - np.log(weights[edges])
        assert offset.max() - offset.min() < 1e-5, offset
        assert offset.mean() < 0  # -log L with L = v H > 1 here (km)


def test_the_prior_reads_observation_v1_only() -> None:
    state = next(random_states(20, 3, 1, seed=1))[0]
    with pytest.raises(ValueError, match="expert prior: it reads observation v1"):
        expert_log_incentive(from_state(state, observation="v0"))


def test_the_prior_is_computed_in_float32_under_autocast() -> None:
    state = next(random_states(30, 4, 1, seed=3))[0]
    x = from_state(state, observation="v1")
    plain = expert_log_incentive(x)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        mixed = expert_log_incentive(x)
    assert mixed.dtype == torch.float32
    torch.testing.assert_close(mixed, plain)


def _forced_value(weights: np.ndarray, robot: int, action: int) -> float:
    """The heaviest matching of ``weights`` in which ``robot`` takes ``action`` (0: none)."""
    from scipy.optimize import linear_sum_assignment

    forced = weights.copy()
    forced[robot] = 0.0
    value = 0.0
    if action:
        value = weights[robot, action - 1]
        forced[:, action - 1] = 0.0
    r, c = linear_sum_assignment(forced, maximize=True)
    return value + float(forced[r, c].sum())


@pytest.mark.parametrize("source", ["plain", "variants"])
def test_expert_actions_are_bigmrtas_decisions(source: str) -> None:
    # The decider's task in a maximum-weight matching of the prior: BiG-MRTA's (alpha = H)
    # decision, or one as good when robots alike make several matchings optimal.
    from mrta import Allocator

    states = (
        [s for s, _ in random_states(40, 6, 6, seed=5)]
        if source == "plain"
        else list(variant_states(80, seed=6))
    )
    same = 0
    for state in states:
        expert = Allocator(incentive=ExpertIncentive(alpha="deadline"))
        action = int(expert_actions(from_state(state, observation="v1"))[0])
        chosen = expert.decide(state, state.robot)
        weights = np.array(ExpertIncentive(alpha="deadline").weights(state))
        best = _forced_value(weights, state.robot, chosen)
        assert _forced_value(weights, state.robot, action) >= best * (1 - 1e-5)
        same += action == chosen
    assert same >= 0.8 * len(states)


def test_expert_actions_send_a_robot_without_an_edge_home() -> None:
    state = next(random_states(20, 3, 1, seed=1))[0]
    x = from_state(state, observation="v1")
    x = x._replace(bigraph_mask=x.bigraph_mask & False)
    assert int(expert_actions(x)[0]) == 0


def test_expert_assignment_is_one_matching_with_the_deciders_action_in_it() -> None:
    # Every robot's action in the expert's matching: the decider's is expert_actions', no task
    # is taken twice, and every action taken is one of the robot's edges.
    for state in variant_states(80, seed=7):
        x = from_state(state, observation="v1")
        every = expert_assignment(x)[0].numpy()
        assert every.shape == (state.n_robots,)
        assert every[state.robot] == int(expert_actions(x)[0])
        taken = every[every > 0]
        assert len(set(taken.tolist())) == taken.size
        for robot in np.flatnonzero(every):
            assert x.bigraph_mask[0, robot, every[robot] - 1]
        assert (every[~x.bigraph_mask[0].numpy().any(1)] == 0).all()
