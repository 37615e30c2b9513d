"""The inputs of the learned models, from a padded observation or straight from a state.

Both paths produce the same :class:`ModelInputs` (bit for bit on the same state), so a network
trained on the Gymnasium observations (:mod:`mrta.env`, plus the ``depot`` key that
:class:`mrta.rl.envs.TrainingEnv` adds) sees exactly the same numbers in a plugin.

Node features are those of :mod:`mrta.features` (docs/problem.md, section 1.7) with locations
taken relative to the depot (the env's observation has no depot node: the distance home, which
bounds every trip, becomes a plain function of a node's own features, and the model is
translation-invariant).

Dead tasks, those whose demand is fully reserved or whose deadline has passed (and that no robot
can still serve), are masked like padding: no decision can serve them or be helped by them, and
dropping them makes a late-episode decision cheaper.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

from mrta.features import TIME_SCALE, robot_features, task_features
from mrta.interfaces import TransportState


class ModelInputs(NamedTuple):
    """A batch of decision states as tensors (B = batch, T = tasks, R = robots, padded)."""

    task_features: torch.Tensor  # (B, T, 4) float32, mrta.features.task_features
    task_mask: torch.Tensor  # (B, T) bool: a real, live task
    robot_features: torch.Tensor  # (B, R, 5) float32, mrta.features.robot_features
    robot_mask: torch.Tensor  # (B, R) bool: a real robot
    robot: torch.Tensor  # (B,) int64: the deciding robot
    bigraph_mask: torch.Tensor  # (B, R, T) bool: the feasibility mask
    action_mask: torch.Tensor  # (B, 1 + T) bool: depot, then the decider's feasible tasks
    time: torch.Tensor  # (B, 1) float32: current time / TIME_SCALE
    depot: torch.Tensor  # (B, 2) float32: depot location, km


def live_task_mask(
    task_feats: torch.Tensor,
    task_mask: torch.Tensor,
    time: torch.Tensor,
    bigraph_mask: torch.Tensor,
) -> torch.Tensor:
    """(B, T) bool: real tasks with unreserved demand and a deadline not yet passed, or that
    some robot can still serve (a guard against rounding at the deadline)."""
    alive = (task_feats[..., 3] > 0) & (task_feats[..., 2] >= time)
    return task_mask & (alive | bigraph_mask.any(-2))


def from_observation(obs: dict[str, torch.Tensor]) -> ModelInputs:
    """Model inputs from a batch of padded observations (as SB3 hands them: float32 tensors,
    the ``robot`` index as (B,) ints when collecting or (B, 1) floats from the buffer)."""
    tf = obs["task_features"].float()
    time = obs["time"].float().reshape(-1, 1)
    bigraph = obs["bigraph_mask"] > 0.5
    task_mask = live_task_mask(tf, obs["task_mask"] > 0.5, time, bigraph)
    if "depot" not in obs:
        raise ValueError("observation: no 'depot' key; wrap the env in mrta.rl.envs.TrainingEnv")
    return ModelInputs(
        task_features=tf,
        task_mask=task_mask,
        robot_features=obs["robot_features"].float(),
        robot_mask=obs["robot_mask"] > 0.5,
        robot=obs["robot"].reshape(-1).round().long(),
        bigraph_mask=bigraph,
        action_mask=obs["action_mask"] > 0.5,
        time=time,
        depot=obs["depot"].float(),
    )


def from_state(state: TransportState, robot: int | None = None) -> ModelInputs:
    """Model inputs (B = 1, no padding) for the decision of ``robot`` (default
    ``state.robot``) in an MRTA Collective Transport state."""
    robot = state.robot if robot is None else robot
    tf = torch.from_numpy(task_features(state)).unsqueeze(0)
    rf = torch.from_numpy(robot_features(state)).unsqueeze(0)
    feasible = torch.from_numpy(np.array(state.feasible, dtype=bool)).unsqueeze(0)
    time = torch.tensor([[state.time / TIME_SCALE]], dtype=torch.float32)
    n_t, n_r = state.n_tasks, state.n_robots
    action_mask = torch.ones(1, 1 + n_t, dtype=torch.bool)
    action_mask[0, 1:] = feasible[0, max(robot, 0)] if robot >= 0 else False
    task_mask = live_task_mask(tf, torch.ones(1, n_t, dtype=torch.bool), time, feasible)
    return ModelInputs(
        task_features=tf,
        task_mask=task_mask,
        robot_features=rf,
        robot_mask=torch.ones(1, n_r, dtype=torch.bool),
        robot=torch.tensor([max(robot, 0)], dtype=torch.int64),
        bigraph_mask=feasible,
        action_mask=action_mask,
        time=time,
        depot=torch.from_numpy(np.asarray(state.depot, dtype=np.float32)).reshape(1, 2),
    )


def select(
    inputs: ModelInputs, tasks: torch.Tensor | None = None, robots: torch.Tensor | None = None
) -> ModelInputs:
    """The sub-problem of one state (B = 1) on the task and robot indices given (sorted).

    The deciding robot must be among ``robots``; its index is renumbered.
    """
    x = inputs
    if tasks is not None:
        x = x._replace(
            task_features=x.task_features[:, tasks],
            task_mask=x.task_mask[:, tasks],
            bigraph_mask=x.bigraph_mask[:, :, tasks],
            action_mask=torch.cat([x.action_mask[:, :1], x.action_mask[:, 1:][:, tasks]], 1),
        )
    if robots is not None:
        where = torch.nonzero(robots == x.robot[0]).flatten()
        if where.numel() != 1:
            raise ValueError(f"robots: the deciding robot {int(x.robot[0])} must be selected")
        x = x._replace(
            robot_features=x.robot_features[:, robots],
            robot_mask=x.robot_mask[:, robots],
            bigraph_mask=x.bigraph_mask[:, robots],
            robot=where,
        )
    return x


def task_node_features(x: ModelInputs) -> torch.Tensor:
    """(B, T, 4): task x, y relative to the depot (km), deadline, unreserved demand."""
    return torch.cat(
        [x.task_features[..., :2] - x.depot.unsqueeze(1), x.task_features[..., 2:]], -1
    )


def robot_node_features(x: ModelInputs) -> torch.Tensor:
    """(B, R, 5): robot destination relative to the depot (km), range, payload, next time."""
    return torch.cat(
        [x.robot_features[..., :2] - x.depot.unsqueeze(1), x.robot_features[..., 2:]], -1
    )


def live_inputs(
    state: TransportState, robot: int | None = None
) -> tuple[ModelInputs, torch.Tensor]:
    """The inputs of ``state`` (B = 1) restricted to its live tasks, and their indices."""
    x = from_state(state, robot)
    live = torch.nonzero(x.task_mask[0]).flatten()
    if live.numel() < state.n_tasks:
        x = select(x, tasks=live)
    return x, live


class TaskCache:
    """Re-use a task-graph encoding while the live tasks' features and the depot are unchanged
    (between decisions only the deciding robot and, when it takes a task, that task's demand
    change; at large sizes most decisions are robots waiting at the depot)."""

    def __init__(self) -> None:
        self.key: tuple[bytes, bytes, bytes] | None = None
        self.value: Any = None

    def get(self, x: ModelInputs, live: torch.Tensor, encode: Any) -> Any:
        """``encode(x)``, or its cached value for the same live tasks (B = 1 inputs)."""
        key = (live.numpy().tobytes(), x.task_features.numpy().tobytes(), x.depot.numpy().tobytes())
        if key != self.key:
            self.value, self.key = encode(x), key
        return self.value

    def clear(self) -> None:
        self.key, self.value = None, None
