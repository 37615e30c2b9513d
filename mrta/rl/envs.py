"""The training environment of the learned allocators.

:class:`TrainingEnv` wraps :class:`mrta.env.CollectiveTransportEnv` and changes three things:

* the observation drops the two dense adjacency matrices (the networks rebuild the similarity
  graph of the live nodes themselves, and a 50 000-step rollout buffer would otherwise hold
  500 MB of them) and adds ``depot`` (2,) km, which the core v0 observation lacks (the v1
  observation, ``observation="v1"``, has neither: its locations are relative to the depot);
* with ``action="bigraph"`` (BiG-CAM) the action is the bigraph's log-weight matrix
  ``log W`` (a flat Box of ``max_robots * max_tasks`` reals): the env removes the infeasible
  edges, runs the registered ``hungarian`` matcher on ``W = exp(log W)`` and applies the deciding
  robot's match (the depot when unmatched), so the matching is part of the environment and the
  policy is a proper continuous stochastic policy with a tractable log-density;
* :meth:`TrainingEnv.resume_state` / :meth:`TrainingEnv.restore` save and rebuild the episode
  in progress exactly (its scenario, the decisions taken so far, replayed through the
  deterministic simulator, and the scenario generator's state), for ``mrta train --resume``.

The training loop steps many episodes at once with :class:`mrta.rl.vecenv.BatchedEnv`, which
gives exactly this env's observations; this class is the one-episode reference (and what the
expert warm start plays).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mrta import plugins
from mrta.env import CollectiveTransportEnv, observation_space
from mrta.features import TIME_SCALE, UNITS, map_units_v0, robot_features, task_features
from mrta.interfaces import DEPOT, Matcher, TransportState
from mrta.rl.learned import ACTION_KINDS
from mrta.scenario import Scenario


def training_space(max_tasks: int, max_robots: int, observation: str = "v0") -> spaces.Dict:
    """The observation space of the training envs: the core env's without the adjacency
    matrices, plus ``depot`` (v0 only)."""
    base = observation_space(max_tasks, max_robots, observation)
    keys = {k: v for k, v in base.spaces.items() if k not in DROPPED_KEYS}
    if observation == "v0":
        big = np.float32(1e6)
        keys["depot"] = spaces.Box(-big, big, (2,), np.float32)
    return spaces.Dict(keys)


#: Observation keys of the core env that the networks do not read.
DROPPED_KEYS = ("task_adjacency", "robot_adjacency")
#: Log-weights are clipped to +-LOG_WEIGHT_LIMIT before exp (finite weights, no overflow).
LOG_WEIGHT_LIMIT = 60.0
ACTIONS = ACTION_KINDS


class TrainingEnv(gym.Env):
    """MRTA-CT for PPO: network observations, task or bigraph-weight actions, resumable.

    Args:
        n_tasks, n_robots: size of the generated scenarios (also the padded sizes).
        action: ``"task"`` (Discrete(1 + N_T), CapAM) or ``"bigraph"`` (log-weights, BiG-CAM).
        generator: keyword options of :func:`mrta.scenario.generate_scenario`.
        matcher: the registered matcher BiG-CAM's weights go through (default hungarian).
        observation: ``"v0"`` (default) or ``"v1"`` (docs/env.md).
        mix: draw each episode's scenario from this :class:`mrta.rl.mix.ScenarioMix`
            instead (padded to its largest size).
        units: ``"paper"`` (default) or ``"scenario"`` (observation v0 only): every
            observation mapped into the paper's scales, as a plugin's ``units="scenario"``
            reads it and as :class:`mrta.rl.vecenv.BatchedEnv` writes it (docs/env.md).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's own attribute

    def __init__(
        self,
        n_tasks: int = 50,
        n_robots: int = 6,
        *,
        action: str = "task",
        generator: dict[str, Any] | None = None,
        matcher: str = "hungarian",
        observation: str = "v0",
        mix: Any = None,
        units: str = "paper",
    ) -> None:
        if action not in ACTIONS:
            raise ValueError(f"action: {action!r} must be one of {', '.join(ACTIONS)}")
        if units not in UNITS or (units != "paper" and observation != "v0"):
            raise ValueError(
                f"units: {units!r} must be one of {', '.join(UNITS)} ('scenario' maps a v0 "
                f"observation; this env writes {observation})"
            )
        self.units = units
        if mix is not None:
            n_tasks, n_robots = mix.max_tasks, mix.max_robots
        self.env = CollectiveTransportEnv(
            n_tasks, n_robots, generator=generator, observation=observation, sampler=mix
        )
        self.observation_version = observation
        self.action_kind = action
        self.max_tasks, self.max_robots = self.env.max_tasks, self.env.max_robots
        self.observation_space = training_space(self.max_tasks, self.max_robots, observation)
        self.matcher: Matcher | None = None
        if action == "bigraph":
            self.action_space = spaces.Box(
                -LOG_WEIGHT_LIMIT, LOG_WEIGHT_LIMIT, (self.max_robots * self.max_tasks,), np.float32
            )
            self.matcher = plugins.create("matcher", matcher)
        else:
            self.action_space = self.env.action_space
        self._actions: list[int] = []

    # ---- Gymnasium API -----------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._actions = []
        return self._convert(obs), info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        task = self.task_action(action) if self.action_kind == "bigraph" else int(action)
        obs, reward, terminated, truncated, info = self.env.step(task)
        self._actions.append(task)
        info["task_action"] = task
        return self._convert(obs), reward, terminated, truncated, info

    # ---- BiG-CAM: weights -> the deciding robot's match --------------------------------------
    def task_action(self, log_weights: Any) -> int:
        """The deciding robot's action from the log-weight matrix (flat or (R, T))."""
        state = self.state
        if self.matcher is None:
            raise ValueError("task_action: the env takes task actions, not bigraph weights")
        z = np.asarray(log_weights, dtype=np.float64).reshape(self.max_robots, self.max_tasks)
        z = z[: state.n_robots, : state.n_tasks]
        weights = np.exp(np.clip(z, -LOG_WEIGHT_LIMIT, LOG_WEIGHT_LIMIT))
        weights *= state.feasible
        task = int(self.matcher.match(weights)[state.robot])
        return DEPOT if task < 0 else task + 1

    # ---- observation -------------------------------------------------------------------
    def _convert(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if self.observation_version != "v0":
            return obs
        for key in DROPPED_KEYS:
            obs.pop(key, None)
        state = self.state
        obs["depot"] = np.asarray(state.depot, dtype=np.float32).copy()
        if self.units == "scenario":  # the same arithmetic as BatchedEnv's (vecenv._write_v0)
            task, robot = task_features(state), robot_features(state)
            length, scale = map_units_v0(state, task, robot)
            obs["task_features"][: state.n_tasks] = task
            obs["robot_features"][: state.n_robots] = robot
            obs["time"][0] = state.time / TIME_SCALE * scale
            obs["depot"] *= np.float32(length)
        return obs

    def observation(self) -> dict[str, np.ndarray]:
        """The observation of the current state (what the last reset or step returned)."""
        return self._convert(self.env._observation())

    @property
    def state(self) -> TransportState:
        """The simulator state of the episode in progress (ValueError before a reset)."""
        if self.env.state is None:
            raise ValueError("state: the env has not been reset")
        return self.env.state

    # ---- exact save / restore --------------------------------------------------------------
    def resume_state(self) -> dict[str, Any]:
        """A JSON-ready description of the episode in progress and the generator's state."""
        if self.env.state is None:
            raise ValueError("resume_state: the env has not been reset")
        return slot_resume_state(self.env, self._actions)

    def restore(self, saved: dict[str, Any]) -> dict[str, np.ndarray]:
        """Rebuild the episode of :meth:`resume_state` (replaying its decisions); returns
        the current observation."""
        self._actions = restore_slot(self.env, saved, self.matcher)
        return self.observation()


def slot_resume_state(env: CollectiveTransportEnv, actions: list[int]) -> dict[str, Any]:
    """The episode in progress of ``env`` (its scenario and the ``actions`` taken so far) and
    its generator's state, JSON-ready."""
    state = env._state()
    return {
        "scenario": state.scenario.to_dict(),
        "actions": list(actions),
        "generator": _jsonable(env.np_random.bit_generator.state),
        "next_scenario": env._next_scenario,
    }


def restore_slot(
    env: CollectiveTransportEnv, saved: dict[str, Any], matcher: Matcher | None = None
) -> list[int]:
    """Rebuild in ``env`` the episode of :func:`slot_resume_state` by replaying its decisions
    through the simulator; returns the actions. ValueError when they do not replay."""
    try:
        scenario = Scenario.from_dict(saved["scenario"])
        actions = [int(a) for a in saved["actions"]]
        generator = saved["generator"]
        rng = np.random.Generator(getattr(np.random, generator["bit_generator"])())
        rng.bit_generator.state = generator
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        raise ValueError(f"env state: malformed ({exc})") from None
    env._reset_state({"scenario": scenario})
    if matcher is not None:
        matcher.reset()
    for k, action in enumerate(actions):
        _, terminated, invalid = env._step_state(action)
        if invalid or (terminated and k < len(actions) - 1):
            raise ValueError(f"env state: decision {k} ({action}) does not replay")
    env._np_random = rng
    env._next_scenario = int(saved.get("next_scenario", 0))
    return actions


def _jsonable(value: Any) -> Any:
    """numpy generator states -> plain JSON types (big ints stay ints)."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.integer):
        return int(value)
    return value
