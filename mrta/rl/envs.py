"""The training environment of the learned allocators.

:class:`TrainingEnv` wraps :class:`mrta.env.CollectiveTransportEnv` and changes three things:

* the observation drops the two dense adjacency matrices (the networks rebuild the similarity
  graph of the live nodes themselves, and a 50 000-step rollout buffer would otherwise hold
  500 MB of them) and adds ``depot`` (2,) km, which the core observation lacks;
* with ``action="bigraph"`` (BiG-CAM) the action is the bigraph's log-weight matrix
  ``log W`` (a flat Box of ``max_robots * max_tasks`` reals): the env removes the infeasible
  edges, runs the registered ``hungarian`` matcher on ``W = exp(log W)`` and applies the deciding
  robot's match (the depot when unmatched), so the matching is part of the environment and the
  policy is a proper continuous stochastic policy with a tractable log-density;
* :meth:`TrainingEnv.resume_state` / :meth:`TrainingEnv.restore` save and rebuild the episode
  in progress exactly (its scenario, the decisions taken so far, replayed through the
  deterministic simulator, and the scenario generator's state), for ``mrta train --resume``.
"""

from __future__ import annotations

from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mrta import plugins
from mrta.env import CollectiveTransportEnv
from mrta.interfaces import DEPOT, Matcher, TransportState
from mrta.rl.learned import ACTION_KINDS
from mrta.scenario import Scenario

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
    ) -> None:
        if action not in ACTIONS:
            raise ValueError(f"action: {action!r} must be one of {', '.join(ACTIONS)}")
        self.env = CollectiveTransportEnv(n_tasks, n_robots, generator=generator)
        self.action_kind = action
        self.max_tasks, self.max_robots = self.env.max_tasks, self.env.max_robots
        base = cast(spaces.Dict, self.env.observation_space)
        obs_spaces = {k: v for k, v in base.spaces.items() if k not in DROPPED_KEYS}
        big = np.float32(1e6)
        obs_spaces["depot"] = spaces.Box(-big, big, (2,), np.float32)
        self.observation_space = spaces.Dict(obs_spaces)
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
        for key in DROPPED_KEYS:
            obs.pop(key, None)
        obs["depot"] = np.asarray(self.state.depot, dtype=np.float32).copy()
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
        return {
            "scenario": self.state.scenario.to_dict(),
            "actions": list(self._actions),
            "generator": _jsonable(self.env.np_random.bit_generator.state),
            "next_scenario": self.env._next_scenario,
        }

    def restore(self, saved: dict[str, Any]) -> dict[str, np.ndarray]:
        """Rebuild the episode of :meth:`resume_state` (replaying its decisions); returns
        the current observation."""
        try:
            scenario = Scenario.from_dict(saved["scenario"])
            actions = [int(a) for a in saved["actions"]]
            generator = saved["generator"]
        except (KeyError, TypeError) as exc:
            raise ValueError(f"env state: malformed ({exc})") from None
        self.env.reset(options={"scenario": scenario})
        for k, action in enumerate(actions):
            _, _, terminated, _, info = self.env.step(action)
            if info["invalid_action"] or (terminated and k < len(actions) - 1):
                raise ValueError(f"env state: decision {k} ({action}) does not replay")
        self._actions = actions
        rng = np.random.Generator(getattr(np.random, generator["bit_generator"])())
        rng.bit_generator.state = generator
        self.env._np_random = rng
        self.env._next_scenario = int(saved.get("next_scenario", 0))
        return self.observation()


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
