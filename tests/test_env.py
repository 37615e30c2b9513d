"""The Gymnasium view: registration, check_env, seeding, masks, reward = completion rate."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mrta  # noqa: F401 - registers the env
from mrta import Allocator, generate_scenario
from mrta.env import CollectiveTransportEnv, observation


def test_registered_and_passes_check_env():
    env = gym.make("mrta/CollectiveTransport-v0", n_tasks=20, n_robots=3)
    check_env(env.unwrapped)
    env.close()


def test_padded_shapes_and_masks():
    env = CollectiveTransportEnv(10, 2, max_tasks=16, max_robots=4)
    obs, _ = env.reset(seed=0)
    assert obs["task_features"].shape == (16, 4) and obs["robot_features"].shape == (4, 5)
    assert obs["task_adjacency"].shape == (16, 16) and obs["bigraph_mask"].shape == (4, 16)
    assert obs["task_mask"].sum() == 10 and obs["robot_mask"].sum() == 2
    assert obs["action_mask"][0] == 1 and obs["action_mask"][11:].sum() == 0
    assert (obs["task_adjacency"][10:] == 0).all()
    assert env.observation_space.contains(obs)


def test_seeded_reset_is_reproducible():
    env = CollectiveTransportEnv(15, 3)
    a, _ = env.reset(seed=5)
    b, _ = env.reset(seed=5)
    c, _ = env.reset(seed=6)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["task_features"], c["task_features"])


def test_return_equals_the_simulator_completion_rate():
    scenario = generate_scenario(30, 4, seed=9)
    expert = Allocator("bigmrta")
    env = CollectiveTransportEnv(scenarios=[scenario])
    env.reset(seed=0)
    total, done, steps = 0.0, False, 0
    while not done:
        action = expert.decide(env.state, env.state.robot)
        _, reward, done, truncated, info = env.step(action)
        assert not info["invalid_action"] and not truncated
        total += reward
        steps += 1
    episode = expert.run(scenario)
    assert total == pytest.approx(episode.completion_rate)
    assert info["completion_rate"] == pytest.approx(episode.completion_rate)
    assert steps == episode.policy_calls


def test_invalid_action_becomes_the_depot():
    env = CollectiveTransportEnv(10, 2, generator={"deadline": (100, 120)})
    obs, _ = env.reset(seed=1)
    masked = np.flatnonzero(obs["action_mask"] == 0)
    if masked.size:
        _, _, _, _, info = env.step(int(masked[0]))
        assert info["invalid_action"]
    _, _, _, _, info = env.step(10_000)
    assert info["invalid_action"]


def test_observation_features_follow_the_state():
    env = CollectiveTransportEnv(12, 3)
    env.reset(seed=2)
    obs = observation(env.state)
    assert np.allclose(obs["task_features"][:, :2], env.state.task_xy)
    assert np.allclose(obs["task_features"][:, 3], env.state.task_unreserved / 10.0)
    adj = obs["task_adjacency"]
    f = obs["task_features"]
    assert adj[0, 1] == pytest.approx(1 / (1 + np.linalg.norm(f[0] - f[1])), rel=1e-5)
    assert np.allclose(np.diag(adj), 1.0)


def test_a_non_integer_action_is_refused_not_rounded():
    env = CollectiveTransportEnv(10, 2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action: 1\.5 must be an integer"):
        env.step(1.5)
    with pytest.raises(ValueError, match="must be an integer"):
        env.step("2")
    _, _, _, _, info = env.step(np.int64(0))
    assert info["invalid_action"] is False
    _, _, _, _, info = env.step(np.float64(0.0))  # an integral float is that integer
    assert info["invalid_action"] is False


# ---- observation v1: scale-free, variant-aware ----------------------------------------------
from decision_states import in_other_units

from mrta import Scenario
from mrta.env import observation_v1
from mrta.features import ROBOT_FEATURES_V1, TASK_FEATURES_V1


def test_v1_is_registered_and_passes_check_env():
    env = gym.make("mrta/CollectiveTransport-v1", n_tasks=20, n_robots=3)
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert obs["task_features"].shape == (20, TASK_FEATURES_V1)
    assert obs["robot_features"].shape == (3, ROBOT_FEATURES_V1)
    assert "task_adjacency" not in obs and "depot" not in obs
    env.close()
    variants = {"capacity": (3, 9), "release_fraction": 0.5, "failure_fraction": 0.5}
    check_env(CollectiveTransportEnv(15, 4, observation="v1", generator=variants))
    with pytest.raises(ValueError, match="observation: 'v2' must be one of v0, v1"):
        CollectiveTransportEnv(10, 2, observation="v2")


def test_v1_padding_is_zero_and_masked():
    env = CollectiveTransportEnv(10, 2, max_tasks=16, max_robots=4, observation="v1")
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert (obs["task_features"][10:] == 0).all() and (obs["robot_features"][2:] == 0).all()
    assert obs["task_mask"][10:].sum() == 0 and obs["robot_mask"][2:].sum() == 0
    assert obs["task_mask"][:10].all() and obs["robot_mask"][:2].all()
    assert obs["action_mask"][0] == 1 and obs["action_mask"][11:].sum() == 0


def test_v1_is_the_same_in_any_units():
    # Coordinates and ranges x100, times x100 (speed x1), demand and capacity x3: the same
    # decisions see the same observation, all episode long (variants included).
    base = generate_scenario(
        25, 4, seed=3, capacity=(3, 9), speed=(0.005, 0.015), release_fraction=0.4
    )
    other = in_other_units(base, 100.0, 100.0, 3)
    expert = Allocator("bigmrta")
    a = CollectiveTransportEnv(scenarios=[base], observation="v1")
    b = CollectiveTransportEnv(scenarios=[other], observation="v1")
    oa, ob = a.reset(seed=0)[0], b.reset(seed=0)[0]
    steps, done = 0, False
    while not done:
        for key in oa:
            if oa[key].dtype == np.float32:
                np.testing.assert_allclose(oa[key], ob[key], rtol=1e-5, atol=1e-6, err_msg=key)
            else:
                assert np.array_equal(oa[key], ob[key]), key
        action = expert.decide(a.state, a.state.robot)
        oa, ra, done, _, _ = a.step(action)
        ob, rb, done_b, _, _ = b.step(action)
        assert ra == rb and done == done_b
        steps += 1
    assert steps > 20
    # v0 is not: its features are in the paper's km and s.
    assert not np.allclose(
        observation(a.problem.reset(base))["task_features"],
        observation(b.problem.reset(other))["task_features"],
    )


def test_v1_unreleased_tasks_are_invisible():
    base = generate_scenario(20, 3, seed=4, release_fraction=0.5, release_window=(50.0, 150.0))
    hidden = np.flatnonzero(base.task_release > 0)
    assert hidden.size
    # The same scenario with every unreleased task moved, its demand and deadline changed.
    xy, demand, deadline = base.task_xy.copy(), base.demand.copy(), base.deadline.copy()
    xy[hidden] = 1.0 - xy[hidden]
    demand[hidden] = 10
    deadline[hidden] = np.maximum(deadline[hidden] * 0.9, base.task_release[hidden] + 1.0)
    moved = Scenario(
        depot=base.depot,
        task_xy=xy,
        demand=demand,
        deadline=deadline,
        n_robots=3,
        release=base.task_release.copy(),
    )
    env = CollectiveTransportEnv(scenarios=[base, moved], observation="v1")
    first = env.reset(seed=0)[0]
    second = env.reset(seed=0)[0]
    assert env.state.time < base.task_release[hidden].min()
    for key in first:
        assert np.array_equal(first[key], second[key]), key
    assert (first["task_features"][hidden] == 0).all() and not first["task_mask"][hidden].any()


def test_v1_masks_failed_robots_and_dead_tasks():
    scenario = generate_scenario(20, 3, seed=5, failure_fraction=1.0, failure_window=(1.0, 60.0))
    env = CollectiveTransportEnv(scenarios=[scenario], observation="v1")
    obs, _ = env.reset(seed=0)
    done, seen_failure = False, False
    while not done:
        state = env.state
        failed = np.asarray(state.robot_failed)
        assert np.array_equal(obs["robot_mask"].astype(bool), ~failed & ~state.robot_retired)
        assert (obs["robot_features"][failed] == 0).all()
        seen_failure |= bool(failed.any())
        dead = (state.task_unreserved == 0) & ~state.feasible.any(0)
        assert not obs["task_mask"][dead].any()
        obs, _, done, _, _ = env.step(int(np.flatnonzero(obs["action_mask"])[-1]))
    assert seen_failure


def test_v1_features_read_the_variants():
    scenario = generate_scenario(10, 4, seed=6, capacity=(3, 9), speed=(0.005, 0.015))
    state = CollectiveTransportEnv(scenarios=[scenario]).problem.reset(scenario)
    obs = observation_v1(state)
    capacity, speed = scenario.robot_capacity, scenario.robot_speed
    rf = obs["robot_features"]
    np.testing.assert_allclose(rf[:, 4], capacity / capacity.mean(), rtol=1e-6)
    np.testing.assert_allclose(rf[:, 5], speed / speed.mean(), rtol=1e-6)
    np.testing.assert_allclose(rf[:, 3], capacity / capacity.mean(), rtol=1e-6)  # full payload
    # An imported instance's unlimited range reads v_r / v (range never binds by the horizon).
    unlimited = Scenario(
        depot=scenario.depot,
        task_xy=scenario.task_xy,
        demand=scenario.demand,
        deadline=scenario.deadline,
        n_robots=4,
        capacity=scenario.capacity,
        range=1e9,
        speed=scenario.speed,
    )
    rf = observation_v1(CollectiveTransportEnv().problem.reset(unlimited))["robot_features"]
    np.testing.assert_allclose(rf[:, 2], speed / speed.mean(), rtol=1e-6)
