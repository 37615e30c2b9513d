"""Gymnasium view of MRTA-CT: ``mrta/CollectiveTransport-v0`` and ``-v1`` (``import mrta``).

One step is one decision of the deciding robot. Robots whose only option is the depot go there
without a step; the episode terminates once every robot has retired. Observation (a Dict with
fixed, padded shapes; padding rows are zero and masked out)::

    task_features    (max_tasks, 4)  float32   x, y, deadline, unreserved demand (normalised)
    task_mask        (max_tasks,)    int8      1 for a real task
    task_adjacency   (max_tasks, max_tasks)    1 / (1 + ||delta_i - delta_j||)
    robot_features   (max_robots, 5) float32   x, y, range, payload, next decision time
    robot_mask       (max_robots,)   int8      1 for a real robot
    robot_adjacency  (max_robots, max_robots)
    robot            Discrete(max_robots)      the deciding robot
    bigraph_mask     (max_robots, max_tasks) int8   the feasibility mask of every robot
    action_mask      (1 + max_tasks,) int8     depot (always 1) then each task
    time             (1,) float32              current time / TIME_SCALE

``mrta/CollectiveTransport-v1`` (``observation="v1"``) is scale-free and carries the variants
(docs/env.md; :func:`mrta.features.task_features_v1`): no adjacency matrices (the networks
rebuild the graphs), and the masks mark only what an allocator can still use::

    task_features    (max_tasks, 5)  float32   x, y / L, deadline / H, unreserved / C, release / H
    task_mask        (max_tasks,)    int8      1 for a live task (released, not dead)
    robot_features   (max_robots, 8) float32   x, y / L, range, payload, capacity, speed, times
    robot_mask       (max_robots,)   int8      1 for an active robot (not retired or failed)
    robot, bigraph_mask, action_mask           as v0
    time             (1,) float32              current time / H

Action: Discrete(1 + max_tasks), 0 = depot, i = task i. Reward: 1/N_T at the decision that
fully reserves a task, so an episode's return is its completion rate. An action outside the mask
is replaced by the depot and flagged in ``info["invalid_action"]`` (the Problem's
``check_action`` decides); a non-integer action (1.5, "2") is a ValueError.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from mrta.features import (
    OBSERVATIONS,
    ROBOT_FEATURES,
    TASK_FEATURES,
    TIME_SCALE,
    feature_sizes,
    robot_features,
    robot_features_v1,
    robot_mask_v1,
    scales_v1,
    similarity_adjacency,
    task_features,
    task_features_v1,
    task_mask_v1,
    time_v1,
)
from mrta.interfaces import DEPOT
from mrta.problems.collective_transport import CollectiveTransport, State
from mrta.scenario import Scenario, generate_scenario


class CollectiveTransportEnv(gym.Env):
    """MRTA-CT as a Gymnasium environment.

    Args:
        n_tasks, n_robots: size of generated scenarios (default 50 / 6).
        max_tasks, max_robots: padded sizes of the observation (default: n_tasks, n_robots).
        scenarios: play these scenarios in turn instead of generating new ones.
        generator: keyword options of ``generate_scenario`` (capacity, range, ...).
        observation: ``"v0"`` (default, ``mrta/CollectiveTransport-v0``) or ``"v1"``
            (scale-free, variant-aware: ``mrta/CollectiveTransport-v1``).
        sampler: draws each episode's scenario from the env's generator instead of
            ``generate_scenario(n_tasks, n_robots, **generator)`` (a mixture of sizes and
            variants, :class:`mrta.rl.mix.ScenarioMix`); its scenarios must fit ``max_tasks``
            and ``max_robots``.
        problem: the registered Problem to play (default ``collective-transport``). The
            observation reads MRTA Collective Transport's state, so only a Problem whose state
            is a ``TransportState`` is accepted (ValueError otherwise, naming it).
    """

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium's own attribute

    def __init__(
        self,
        n_tasks: int = 50,
        n_robots: int = 6,
        *,
        max_tasks: int | None = None,
        max_robots: int | None = None,
        scenarios: Sequence[Scenario] | None = None,
        generator: dict[str, Any] | None = None,
        observation: str = "v0",
        sampler: Callable[[np.random.Generator], Scenario] | None = None,
        problem: str = "collective-transport",
    ) -> None:
        if observation not in OBSERVATIONS:
            raise ValueError(
                f"observation: {observation!r} must be one of {', '.join(OBSERVATIONS)}"
            )
        self.observation_version = observation
        self.scenarios = list(scenarios) if scenarios is not None else None
        if self.scenarios is not None:
            if not self.scenarios:
                raise ValueError("scenarios: the list is empty")
            n_tasks = max(s.n_tasks for s in self.scenarios)
            n_robots = max(s.n_robots for s in self.scenarios)
        self.n_tasks, self.n_robots = int(n_tasks), int(n_robots)
        if self.n_tasks < 1 or self.n_robots < 1:
            raise ValueError(f"n_tasks, n_robots: {n_tasks}, {n_robots} must be >= 1")
        self.max_tasks = int(max_tasks or self.n_tasks)
        self.max_robots = int(max_robots or self.n_robots)
        if self.max_tasks < self.n_tasks or self.max_robots < self.n_robots:
            raise ValueError(
                f"max_tasks, max_robots: {self.max_tasks}, {self.max_robots} must "
                f"be >= the scenario size {self.n_tasks}, {self.n_robots}"
            )
        self.generator = dict(generator or {})
        self.sampler = sampler
        self.problem = self._transport_problem(problem)
        self.state: State | None = None
        self._next_scenario = 0
        t, r = self.max_tasks, self.max_robots
        self.observation_space = observation_space(t, r, observation)
        self.action_space = spaces.Discrete(1 + t)

    @staticmethod
    def _transport_problem(name: str) -> CollectiveTransport:
        """The registered Problem ``name``, if the observation can read its states."""
        from mrta import plugins

        problem = plugins.create("problem", name)
        if not isinstance(problem, CollectiveTransport):
            raise ValueError(
                f"problem: {name!r} is not collective transport (or a subclass of it): this "
                "env's observation reads MRTA Collective Transport's state"
            )
        return problem

    # ---- Gymnasium API -----------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict]:
        super().reset(seed=seed)
        self._reset_state(options)
        return self._observation(), self._info()

    def _reset_state(self, options: dict[str, Any] | None = None) -> None:
        """Start the next episode (the scenario of ``options``, the next given one, or a
        generated one from ``self.np_random``) and advance to its first decision."""
        scenario = (options or {}).get("scenario")
        if scenario is None and self.scenarios is not None:
            scenario = self.scenarios[self._next_scenario % len(self.scenarios)]
            self._next_scenario += 1
        if scenario is None:
            scenario = self._generate()
        if scenario.n_tasks > self.max_tasks or scenario.n_robots > self.max_robots:
            raise ValueError(
                f"scenario: {scenario.n_tasks} tasks / {scenario.n_robots} robots "
                f"exceed the env's {self.max_tasks} / {self.max_robots}"
            )
        self.state = self.problem.reset(scenario)
        self._advance()

    def _generate(self) -> Scenario:
        """A scenario of the env's size and generator options (or of its ``sampler``), drawn
        from ``np_random``."""
        if self.sampler is not None:
            return self.sampler(self.np_random)
        return generate_scenario(self.n_tasks, self.n_robots, seed=self.np_random, **self.generator)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict]:
        reward, terminated, invalid = self._step_state(action)
        info = self._info()
        info["invalid_action"] = invalid
        return self._observation(), reward, terminated, False, info

    def _step_state(self, action: Any) -> tuple[float, bool, bool]:
        """Apply the deciding robot's ``action`` and advance to the next decision:
        (reward, terminated, invalid: the action was replaced by the depot)."""
        if self.state is None or self.state.robot < 0:
            raise RuntimeError("step() called before reset() or after the episode ended")
        state = self.state
        action = _discrete(action)
        try:
            action = self.problem.check_action(state, state.robot, action)
            invalid = False
        except ValueError:
            action, invalid = DEPOT, True
        _, reward = self.problem.step(state, state.robot, action)
        reward += self._advance()
        return float(reward), state.robot < 0, invalid

    # ---- internals -------------------------------------------------------------------------
    def _state(self) -> State:
        if self.state is None:
            raise RuntimeError("the env has no episode: call reset() first")
        return self.state

    def _advance(self) -> float:
        """Move to the next robot with a choice, sending robots with none to the depot."""
        state, reward = self._state(), 0.0
        for robot, has_choice in self.problem.decisions(state):
            if has_choice:
                break
            reward += self.problem.step(state, robot, DEPOT)[1]
        return reward + self.problem.collect_reward(state)

    def _info(self) -> dict[str, Any]:
        state = self._state()
        return {
            "completion_rate": state.completion_rate(),
            "time": state.time,
            "n_tasks": state.n_tasks,
            "n_robots": state.n_robots,
        }

    def _observation(self) -> dict[str, np.ndarray]:
        return observation(
            self._state(), self.max_tasks, self.max_robots, version=self.observation_version
        )


def _discrete(action: Any) -> int:
    """An action of ``Discrete(1 + max_tasks)`` as an int; ValueError for a non-integer."""
    value = np.asarray(action)
    if value.shape != () or value.dtype.kind not in "iu":
        if value.shape == () and value.dtype.kind == "f" and float(value).is_integer():
            return int(value)
        raise ValueError(f"action: {action!r} must be an integer (0 = depot, i = task i)")
    return int(value)


def observation_space(max_tasks: int, max_robots: int, version: str = "v0") -> spaces.Dict:
    """The Dict observation space of a version (see the module docstring)."""
    t, r = max_tasks, max_robots
    big = np.float32(1e6)
    n_tf, n_rf = feature_sizes(version)
    keys: dict[str, spaces.Space] = {
        "task_features": spaces.Box(-big, big, (t, n_tf), np.float32),
        "task_mask": spaces.Box(0, 1, (t,), np.int8),
        "task_adjacency": spaces.Box(0.0, 1.0, (t, t), np.float32),
        "robot_features": spaces.Box(-big, big, (r, n_rf), np.float32),
        "robot_mask": spaces.Box(0, 1, (r,), np.int8),
        "robot_adjacency": spaces.Box(0.0, 1.0, (r, r), np.float32),
        "robot": spaces.Discrete(r),
        "bigraph_mask": spaces.Box(0, 1, (r, t), np.int8),
        "action_mask": spaces.Box(0, 1, (1 + t,), np.int8),
        "time": spaces.Box(0.0, big, (1,), np.float32),
    }
    if version != "v0":
        del keys["task_adjacency"], keys["robot_adjacency"]
    return spaces.Dict(keys)


def observation(
    state: State,
    max_tasks: int | None = None,
    max_robots: int | None = None,
    *,
    version: str = "v0",
) -> dict[str, np.ndarray]:
    """The padded Dict observation of ``state`` (see the module docstring)."""
    if version == "v1":
        return observation_v1(state, max_tasks, max_robots)
    if version != "v0":
        feature_sizes(version)  # the ValueError naming the versions
    n_t, n_r = state.n_tasks, state.n_robots
    t, r = max_tasks or n_t, max_robots or n_r
    tf, rf = task_features(state), robot_features(state)
    obs: dict[str, Any] = {
        "task_features": np.zeros((t, TASK_FEATURES), np.float32),
        "task_mask": np.zeros(t, np.int8),
        "task_adjacency": np.zeros((t, t), np.float32),
        "robot_features": np.zeros((r, ROBOT_FEATURES), np.float32),
        "robot_mask": np.zeros(r, np.int8),
        "robot_adjacency": np.zeros((r, r), np.float32),
        "robot": np.int64(max(state.robot, 0)),
        "bigraph_mask": np.zeros((r, t), np.int8),
        "action_mask": np.zeros(1 + t, np.int8),
        "time": np.array([state.time / TIME_SCALE], np.float32),
    }
    obs["task_features"][:n_t] = tf
    obs["task_mask"][:n_t] = 1
    obs["task_adjacency"][:n_t, :n_t] = similarity_adjacency(tf)
    obs["robot_features"][:n_r] = rf
    obs["robot_mask"][:n_r] = 1
    obs["robot_adjacency"][:n_r, :n_r] = similarity_adjacency(rf)
    obs["bigraph_mask"][:n_r, :n_t] = state.feasible
    obs["action_mask"][0] = 1
    if state.robot >= 0:
        obs["action_mask"][1 : n_t + 1] = state.feasible[state.robot]
    return obs


def empty_observation_v1(max_tasks: int, max_robots: int, n: int | None = None) -> dict[str, Any]:
    """Zeroed v1 observation arrays (with a leading batch axis of ``n`` when given)."""
    t, r = max_tasks, max_robots
    n_tf, n_rf = feature_sizes("v1")
    lead: tuple[int, ...] = () if n is None else (n,)
    return {
        "task_features": np.zeros((*lead, t, n_tf), np.float32),
        "task_mask": np.zeros((*lead, t), np.int8),
        "robot_features": np.zeros((*lead, r, n_rf), np.float32),
        "robot_mask": np.zeros((*lead, r), np.int8),
        "robot": np.zeros(lead, np.int64),
        "bigraph_mask": np.zeros((*lead, r, t), np.int8),
        "action_mask": np.zeros((*lead, 1 + t), np.int8),
        "time": np.zeros((*lead, 1), np.float32),
    }


def write_observation_v1(state: State, obs: dict[str, Any], row: int | None = None) -> None:
    """Write the v1 observation of ``state`` into the (padded) arrays of ``obs`` in place,
    at batch row ``row`` when the arrays have a batch axis. Padding stays as it was (zero)."""
    n_t, n_r = state.n_tasks, state.n_robots
    at: tuple[Any, ...] = () if row is None else (row,)
    scales = scales_v1(state)
    task_features_v1(state, obs["task_features"][(*at, slice(0, n_t))], scales)
    task_mask_v1(state, obs["task_mask"][(*at, slice(0, n_t))])
    robot_features_v1(state, obs["robot_features"][(*at, slice(0, n_r))], scales)
    obs["robot_mask"][(*at, slice(0, n_r))] = robot_mask_v1(state)
    robot = state.robot
    if row is None:
        obs["robot"] = np.int64(max(robot, 0))
    else:
        obs["robot"][row] = max(robot, 0)
    obs["bigraph_mask"][(*at, slice(0, n_r), slice(0, n_t))] = state.feasible
    action_mask = obs["action_mask"][at]
    action_mask[0] = 1
    if robot >= 0:
        action_mask[1 : n_t + 1] = state.feasible[robot]
    else:
        action_mask[1 : n_t + 1] = 0
    obs["time"][(*at, 0)] = time_v1(state, scales)


def observation_v1(
    state: State, max_tasks: int | None = None, max_robots: int | None = None
) -> dict[str, np.ndarray]:
    """The padded v1 observation of ``state`` (module docstring; docs/env.md)."""
    obs = empty_observation_v1(max_tasks or state.n_tasks, max_robots or state.n_robots)
    write_observation_v1(state, obs)
    return obs
