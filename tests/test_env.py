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
