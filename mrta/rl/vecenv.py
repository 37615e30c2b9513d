"""Many simulators stepped together: the training VecEnv of ``mrta train`` (``--vec batched``).

:class:`BatchedEnv` is a stable-baselines3 ``VecEnv`` over ``n_envs`` episodes of MRTA-CT. Each
slot is a :class:`mrta.env.CollectiveTransportEnv` used for its rules only (its own seeded
generator, the Problem's ``check_action`` / ``step`` / ``decisions`` loop, auto-reset); what the
one-env-per-step path (``DummyVecEnv`` of :class:`mrta.rl.envs.TrainingEnv`) spends on building
a fresh observation dict per step, with the dense adjacency matrices the networks do not read,
and stacking them, is gone: every slot writes its observation straight into one preallocated
batch of arrays (v1: :func:`mrta.env.write_observation_v1`; v0: the features of
:mod:`mrta.features` and the ``depot`` key, as :class:`~mrta.rl.envs.TrainingEnv` gives them).
Two such batches alternate, because SB3 stores the previous observation in its rollout buffer
after the step that produced the next one. The policy then runs one batched forward per step
for all envs.

It matches :class:`~mrta.rl.envs.TrainingEnv` in a ``DummyVecEnv`` step for step (the same
scenarios from the same seeds, observations, rewards, dones and infos; tested), and saves and
restores every episode in progress exactly (:meth:`BatchedEnv.resume_states`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices

from mrta import plugins
from mrta.env import (
    CollectiveTransportEnv,
    empty_observation_v1,
    write_observation_v1,
)
from mrta.features import TIME_SCALE, UNITS, map_units_v0, robot_features, task_features
from mrta.interfaces import DEPOT, Matcher
from mrta.rl.envs import LOG_WEIGHT_LIMIT, restore_slot, slot_resume_state, training_space
from mrta.rl.learned import ACTION_KINDS
from mrta.rl.mix import ScenarioMix


def _empty_v0(max_tasks: int, max_robots: int, n: int) -> dict[str, np.ndarray]:
    t, r = max_tasks, max_robots
    return {
        "task_features": np.zeros((n, t, 4), np.float32),
        "task_mask": np.zeros((n, t), np.int8),
        "robot_features": np.zeros((n, r, 5), np.float32),
        "robot_mask": np.zeros((n, r), np.int8),
        "robot": np.zeros(n, np.int64),
        "bigraph_mask": np.zeros((n, r, t), np.int8),
        "action_mask": np.zeros((n, 1 + t), np.int8),
        "time": np.zeros((n, 1), np.float32),
        "depot": np.zeros((n, 2), np.float32),
    }


def _write_v0(state: Any, obs: dict[str, np.ndarray], row: int, units: str = "paper") -> None:
    """The v0 training observation of ``state`` (TrainingEnv's) into batch row ``row``;
    ``units="scenario"``: mapped into the paper's scales as a plugin's ``units="scenario"``
    reads it (:func:`mrta.features.map_units_v0`)."""
    n_t, n_r = state.n_tasks, state.n_robots
    task, robot = task_features(state), robot_features(state)
    length, scale = map_units_v0(state, task, robot) if units == "scenario" else (1.0, 1.0)
    obs["task_features"][row, :n_t] = task
    obs["task_mask"][row, :n_t] = 1
    obs["robot_features"][row, :n_r] = robot
    obs["robot_mask"][row, :n_r] = 1
    robot = state.robot
    obs["robot"][row] = max(robot, 0)
    obs["bigraph_mask"][row, :n_r, :n_t] = state.feasible
    mask = obs["action_mask"][row]
    mask[0] = 1
    mask[1 : n_t + 1] = state.feasible[robot] if robot >= 0 else 0
    obs["time"][row, 0] = state.time / TIME_SCALE * scale
    obs["depot"][row] = state.depot
    if units == "scenario":
        obs["depot"][row] *= np.float32(length)  # as from_state: in float32


class BatchedEnv(VecEnv):
    """``n_envs`` MRTA-CT episodes as one SB3 VecEnv, observations written in place.

    Args:
        n_envs: number of parallel episodes.
        n_tasks, n_robots: size of the generated scenarios (without ``mix``).
        action: ``"task"`` (Discrete(1 + T)) or ``"bigraph"`` (flat log-weights, matched by
            ``matcher`` into the deciding robot's action, as :class:`~mrta.rl.envs.TrainingEnv`).
        generator: ``generate_scenario`` options (without ``mix``).
        observation: ``"v0"`` or ``"v1"`` (docs/env.md).
        mix: draw every episode's scenario from this mixture instead (sizes padded to its
            largest).
        matcher: the registered matcher of the ``"bigraph"`` action (one per env).
        units: ``"paper"`` (default) or ``"scenario"`` (observation v0 only): every
            observation mapped into the paper's scales as a plugin's ``units="scenario"``
            reads it (docs/env.md).
    """

    def __init__(
        self,
        n_envs: int,
        n_tasks: int = 50,
        n_robots: int = 6,
        *,
        action: str = "task",
        generator: dict[str, Any] | None = None,
        observation: str = "v1",
        mix: ScenarioMix | None = None,
        matcher: str = "hungarian",
        units: str = "paper",
    ) -> None:
        if action not in ACTION_KINDS:
            raise ValueError(f"action: {action!r} must be one of {', '.join(ACTION_KINDS)}")
        if isinstance(n_envs, bool) or not isinstance(n_envs, int) or n_envs < 1:
            raise ValueError(f"n_envs: {n_envs!r} must be an integer >= 1")
        max_tasks = mix.max_tasks if mix is not None else n_tasks
        max_robots = mix.max_robots if mix is not None else n_robots
        self.mix = mix
        self.slots = [
            CollectiveTransportEnv(
                max_tasks,
                max_robots,
                generator=generator,
                observation=observation,
                sampler=mix,
            )
            for _ in range(n_envs)
        ]
        if units not in UNITS or (units != "paper" and observation != "v0"):
            raise ValueError(
                f"units: {units!r} must be 'paper', or 'scenario' with observation v0 "
                f"(this env: {observation})"
            )
        self.observation_version = observation
        self.units = units
        self.action_kind = action
        self.max_tasks, self.max_robots = max_tasks, max_robots
        self.matchers: list[Matcher] = (
            [plugins.create("matcher", matcher) for _ in range(n_envs)]
            if action == "bigraph"
            else []
        )
        self._actions: list[list[int]] = [[] for _ in range(n_envs)]
        self._buffers = [self._empty(n_envs), self._empty(n_envs)]
        self._sizes = [np.zeros((n_envs, 2), np.int64), np.zeros((n_envs, 2), np.int64)]
        self._current = 0
        self._pending: np.ndarray | None = None
        space = training_space(max_tasks, max_robots, observation)
        if action == "bigraph":
            action_space: spaces.Space = spaces.Box(
                -LOG_WEIGHT_LIMIT, LOG_WEIGHT_LIMIT, (max_robots * max_tasks,), np.float32
            )
        else:
            action_space = spaces.Discrete(1 + max_tasks)
        super().__init__(n_envs, space, action_space)

    # ---- buffers -------------------------------------------------------------------------------
    def _empty(self, n: int) -> dict[str, np.ndarray]:
        if self.observation_version == "v1":
            return cast(
                dict[str, np.ndarray], empty_observation_v1(self.max_tasks, self.max_robots, n)
            )
        return _empty_v0(self.max_tasks, self.max_robots, n)

    def _write(self, i: int, buffer: int) -> None:
        """Slot ``i``'s observation into batch ``buffer`` (its padding zeroed if it shrank)."""
        state = self.slots[i]._state()
        obs, sizes = self._buffers[buffer], self._sizes[buffer]
        size = (state.n_tasks, state.n_robots)
        if tuple(sizes[i]) != size:
            for value in obs.values():
                value[i] = 0
            sizes[i] = size
        if self.observation_version == "v1":
            write_observation_v1(state, obs, i)
        else:
            _write_v0(state, obs, i, self.units)

    def _row(self, i: int, buffer: int) -> dict[str, np.ndarray]:
        """A copy of slot ``i``'s observation in batch ``buffer`` (one env's, no batch axis)."""
        return {k: v[i].copy() for k, v in self._buffers[buffer].items()}

    # ---- the VecEnv API ------------------------------------------------------------------------
    def reset(self) -> dict[str, np.ndarray]:
        buffer = self._current
        for i, slot in enumerate(self.slots):
            gym.Env.reset(slot, seed=self._seeds[i])
            self._reset_slot(i, self._options[i] or None)
            self._write(i, buffer)
            self.reset_infos[i] = slot._info()
        self._reset_seeds()
        self._reset_options()
        return self._buffers[buffer]

    def _reset_slot(self, i: int, options: dict[str, Any] | None = None) -> None:
        self.slots[i]._reset_state(options)
        self._actions[i] = []
        if self.matchers:
            self.matchers[i].reset()

    def step_async(self, actions: np.ndarray) -> None:
        self._pending = actions

    def step_wait(self) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, list[dict]]:
        actions, self._pending = self._pending, None
        if actions is None:
            raise RuntimeError("step_wait() called without step_async()")
        n = self.num_envs
        buffer = 1 - self._current
        rewards = np.zeros(n, dtype=np.float32)
        dones = np.zeros(n, dtype=bool)
        infos: list[dict[str, Any]] = []
        for i, slot in enumerate(self.slots):
            task = self.task_action(i, actions[i]) if self.matchers else actions[i]
            reward, terminated, invalid = slot._step_state(task)
            task = int(task)
            self._actions[i].append(task)
            info = slot._info()
            info["invalid_action"] = invalid
            info["task_action"] = task
            if terminated:
                self._write(i, buffer)
                info["terminal_observation"] = self._row(i, buffer)
                self._reset_slot(i)
            self._write(i, buffer)
            rewards[i], dones[i] = reward, terminated
            infos.append(info)
        self._current = buffer
        return self._buffers[buffer], rewards, dones, infos

    def task_action(self, i: int, log_weights: Any) -> int:
        """Slot ``i``'s deciding robot's action from the log-weights (TrainingEnv's rule)."""
        state = self.slots[i]._state()
        z = np.asarray(log_weights, dtype=np.float64).reshape(self.max_robots, self.max_tasks)
        z = z[: state.n_robots, : state.n_tasks]
        weights = np.exp(np.clip(z, -LOG_WEIGHT_LIMIT, LOG_WEIGHT_LIMIT))
        weights *= state.feasible
        task = int(self.matchers[i].match(weights)[state.robot])
        return DEPOT if task < 0 else task + 1

    def observations(self) -> dict[str, np.ndarray]:
        """The current batch of observations (what the last reset or step returned)."""
        return self._buffers[self._current]

    def close(self) -> None:
        pass

    # ---- resume ----------------------------------------------------------------------------
    def resume_states(self) -> list[dict[str, Any]]:
        """A JSON-ready description of every episode in progress (and its generator)."""
        return [slot_resume_state(s, self._actions[i]) for i, s in enumerate(self.slots)]

    def restore_states(self, saved: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
        """Rebuild the episodes of :meth:`resume_states`; returns the current observations."""
        if len(saved) != self.num_envs:
            raise ValueError(f"env states: {len(saved)} saved, the VecEnv has {self.num_envs}")
        buffer = self._current
        for i, data in enumerate(saved):
            matcher = self.matchers[i] if self.matchers else None
            self._actions[i] = restore_slot(self.slots[i], data, matcher)
            self._write(i, buffer)
        return self._buffers[buffer]

    # ---- the rest of VecEnv's interface --------------------------------------------------------
    def _slots(self, indices: VecEnvIndices) -> list[int]:
        return list(self._get_indices(indices))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.slots[i], attr_name) for i in self._slots(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        for i in self._slots(indices):
            setattr(self.slots[i], attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        if method_name == "resume_state":
            return [
                slot_resume_state(self.slots[i], self._actions[i]) for i in self._slots(indices)
            ]
        return [
            getattr(self.slots[i], method_name)(*method_args, **kwargs)
            for i in self._slots(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._slots(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]
