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

Two observation versions (:mod:`mrta.features`, docs/env.md): ``v0`` (the features above, the
depot given apart) and ``v1`` (scale-free: locations already relative to the depot, the masks
already those of the live tasks and the active robots; ``depot`` is then zero). A network's
feature widths say which it reads (:func:`mrta.features.observation_of`).

:func:`compact` drops the masked tasks and robots of a batch (live ones first, the batch
trimmed to its largest live count) and :class:`Compaction` maps results back: the networks give
the same numbers on the compact batch, at the cost of the live nodes only.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import torch

from mrta.features import (
    OBSERVATIONS,
    TIME_SCALE,
    UNITS,
    map_units_v0,
    observation_of,
    robot_features,
    robot_features_v1,
    robot_mask_v1,
    task_features,
    task_features_v1,
    task_mask_v1,
    time_v1,
)
from mrta.interfaces import TransportState


class ModelInputs(NamedTuple):
    """A batch of decision states as tensors (B = batch, T = tasks, R = robots, padded)."""

    task_features: torch.Tensor  # (B, T, 4 or 5) float32, mrta.features (v0 or v1)
    task_mask: torch.Tensor  # (B, T) bool: a real, live task
    robot_features: torch.Tensor  # (B, R, 5 or 8) float32, mrta.features (v0 or v1)
    robot_mask: torch.Tensor  # (B, R) bool: a real (v1: active) robot
    robot: torch.Tensor  # (B,) int64: the deciding robot
    bigraph_mask: torch.Tensor  # (B, R, T) bool: the feasibility mask
    action_mask: torch.Tensor  # (B, 1 + T) bool: depot, then the decider's feasible tasks
    time: torch.Tensor  # (B, 1) float32: current time / TIME_SCALE (v1: / H)
    depot: torch.Tensor  # (B, 2) float32: depot location, km (v1: zero)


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


def _mask(value: torch.Tensor) -> torch.Tensor:
    """A 0/1 mask (float from SB3's buffer, int8 or bool) as bool."""
    return value if value.dtype == torch.bool else value > 0.5


def from_observation(obs: dict[str, torch.Tensor]) -> ModelInputs:
    """Model inputs from a batch of padded observations (as SB3 hands them: float32 or int8
    tensors, the ``robot`` index as (B,) ints when collecting or (B, 1) floats from the
    buffer). The version is read off the feature widths."""
    tf = obs["task_features"].float()
    rf = obs["robot_features"].float()
    time = obs["time"].float().reshape(-1, 1)
    bigraph = _mask(obs["bigraph_mask"])
    robot = obs["robot"].reshape(-1)
    robot = robot.long() if robot.dtype in (torch.int64, torch.int32) else robot.round().long()
    if observation_of(tf.shape[-1], rf.shape[-1]) == "v1":
        return ModelInputs(
            task_features=tf,
            task_mask=_mask(obs["task_mask"]),
            robot_features=rf,
            robot_mask=_mask(obs["robot_mask"]),
            robot=robot,
            bigraph_mask=bigraph,
            action_mask=_mask(obs["action_mask"]),
            time=time,
            depot=tf.new_zeros(tf.shape[0], 2),
        )
    task_mask = live_task_mask(tf, _mask(obs["task_mask"]), time, bigraph)
    if "depot" not in obs:
        raise ValueError("observation: no 'depot' key; wrap the env in mrta.rl.envs.TrainingEnv")
    return ModelInputs(
        task_features=tf,
        task_mask=task_mask,
        robot_features=rf,
        robot_mask=_mask(obs["robot_mask"]),
        robot=robot,
        bigraph_mask=bigraph,
        action_mask=_mask(obs["action_mask"]),
        time=time,
        depot=obs["depot"].float(),
    )


def set_threads(threads: int | None) -> None:
    """Set torch's CPU threads (None: leave torch's setting); ValueError unless an integer
    >= 1 (the ``threads`` option of the learned plugins)."""
    if threads is None:
        return
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"threads: {threads!r} must be an integer >= 1")
    torch.set_num_threads(threads)


def check_units(units: str, observation: str, trained: str = "paper") -> str:
    """``units`` of a learned plugin, checked: ``"auto"`` (the units the network was trained
    in, ``trained``) or one of :data:`mrta.features.UNITS`, and ``"scenario"`` only for a v0
    network (v1 is scale-free already)."""
    if units == "auto":
        units = trained
    if units not in UNITS:
        raise ValueError(f"units: {units!r} must be 'auto' or one of {', '.join(UNITS)}")
    if units == "scenario" and observation != "v0":
        raise ValueError(
            f"units: 'scenario' maps a scenario into the paper's scales for a v0 network; this "
            f"model reads observation {observation}, which is scale-free already (docs/env.md)"
        )
    return units


def from_state(
    state: TransportState,
    robot: int | None = None,
    observation: str = "v0",
    units: str = "paper",
) -> ModelInputs:
    """Model inputs (B = 1, no padding) for the decision of ``robot`` (default
    ``state.robot``) in an MRTA Collective Transport state, in the ``observation`` version.

    ``units="scenario"`` (v0 only): positions, times and demand first scaled by
    :func:`mrta.features.units_v0`, so that a v0 network trained in the paper's units reads a
    scenario in any units (docs/env.md)."""
    if observation == "v1":
        check_units(units, observation)
        return _from_state_v1(state, robot)
    if observation != "v0":
        raise ValueError(f"observation: {observation!r} must be one of {', '.join(OBSERVATIONS)}")
    check_units(units, observation)
    robot = state.robot if robot is None else robot
    task_np, robot_np = task_features(state), robot_features(state)
    depot = np.asarray(state.depot, dtype=np.float32)
    now = state.time / TIME_SCALE
    if units == "scenario":
        length, scale = map_units_v0(state, task_np, robot_np)
        depot = depot * np.float32(length)
        now *= scale
    tf = torch.from_numpy(task_np).unsqueeze(0)
    rf = torch.from_numpy(robot_np).unsqueeze(0)
    feasible = torch.from_numpy(np.array(state.feasible, dtype=bool)).unsqueeze(0)
    time = torch.tensor([[now]], dtype=torch.float32)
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
        depot=torch.from_numpy(depot).reshape(1, 2),
    )


def _from_state_v1(state: TransportState, robot: int | None) -> ModelInputs:
    """The v1 inputs of ``state``: exactly what :func:`mrta.env.observation_v1` gives."""
    robot = state.robot if robot is None else robot
    feasible = torch.from_numpy(np.array(state.feasible, dtype=bool)).unsqueeze(0)
    action_mask = torch.ones(1, 1 + state.n_tasks, dtype=torch.bool)
    action_mask[0, 1:] = feasible[0, max(robot, 0)] if robot >= 0 else False
    return ModelInputs(
        task_features=torch.from_numpy(task_features_v1(state)).unsqueeze(0),
        task_mask=torch.from_numpy(task_mask_v1(state)).unsqueeze(0),
        robot_features=torch.from_numpy(robot_features_v1(state)).unsqueeze(0),
        robot_mask=torch.from_numpy(robot_mask_v1(state)).unsqueeze(0),
        robot=torch.tensor([max(robot, 0)], dtype=torch.int64),
        bigraph_mask=feasible,
        action_mask=action_mask,
        time=torch.tensor([[time_v1(state)]], dtype=torch.float32),
        depot=torch.zeros(1, 2),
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
    state: TransportState, robot: int | None = None, observation: str = "v0", units: str = "paper"
) -> tuple[ModelInputs, torch.Tensor]:
    """The inputs of ``state`` (B = 1) restricted to its live tasks, and their indices."""
    x = from_state(state, robot, observation, units)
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


# ---- compaction: the live nodes of a batch only ---------------------------------------------
class Compaction(NamedTuple):
    """Where the slots of a compacted batch (:func:`compact`) came from.

    ``tasks`` (B, T_c) and ``robots`` (B, R_c) are the original columns / rows of every compact
    slot (the live ones first, in their original order; the rest are masked slots);
    ``n_tasks`` and ``n_robots`` the original padded widths T and R.
    """

    tasks: torch.Tensor
    robots: torch.Tensor
    n_tasks: int
    n_robots: int

    def actions_to_full(self, scores: torch.Tensor, fill: float) -> torch.Tensor:
        """(B, 1 + T_c) scores over [depot; compact tasks] -> (B, 1 + T), ``fill`` elsewhere."""
        full = scores.new_full((scores.shape[0], 1 + self.n_tasks), fill)
        full[:, 0] = scores[:, 0]
        return full.scatter(1, 1 + self.tasks, scores[:, 1:])

    def edge_index(self) -> torch.Tensor:
        """(B, R_c * T_c) flat (R x T) index of every compact edge."""
        flat = self.robots.unsqueeze(-1) * self.n_tasks + self.tasks.unsqueeze(1)
        return flat.flatten(1)

    def edges_to_full(self, values: torch.Tensor, fill: float = 0.0) -> torch.Tensor:
        """(B, R_c, T_c) -> flat (B, R * T), ``fill`` off the compact block."""
        full = values.new_full((values.shape[0], self.n_robots * self.n_tasks), fill)
        return full.scatter(1, self.edge_index(), values.flatten(1))

    def edges_from_full(self, flat: torch.Tensor) -> torch.Tensor:
        """flat (B, R * T) -> (B, R_c, T_c): the compact block."""
        b = flat.shape[0]
        return flat.reshape(b, -1).gather(1, self.edge_index()).reshape(b, *self.shape)

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.robots.shape[1]), int(self.tasks.shape[1])


def _keep_first(mask: torch.Tensor, width: int) -> torch.Tensor:
    """(B, N) bool -> (B, width) indices: the True positions first, in order, then the rest."""
    order = torch.argsort((~mask).to(torch.int8), dim=1, stable=True)
    return order[:, :width]


def compact(x: ModelInputs, multiple: int = 1) -> tuple[ModelInputs, Compaction]:
    """The batch restricted to its live tasks and real robots, trimmed to the largest count.

    The masked nodes a network never lets influence a real one (padding, dead tasks, v1's
    inactive robots) are dropped, so the networks' outputs on the live nodes are those of the
    full batch (summed in another order, so equal to rounding), at the cost of the live nodes.
    The deciding robot is always kept. ``multiple``: round the kept widths up to a multiple
    of it (fewer distinct shapes: oneDNN's bf16 kernels are built once per shape).
    """
    b, t = x.task_mask.shape
    r = x.robot_mask.shape[1]
    rows = torch.arange(b, device=x.robot.device)
    decider = torch.zeros_like(x.robot_mask)
    decider[rows, x.robot] = True
    robot_keep = x.robot_mask | decider
    t_c = max(int(x.task_mask.sum(1).max()), 1) if b else 1
    r_c = max(int(robot_keep.sum(1).max()), 1) if b else 1
    if multiple > 1:
        t_c = min(t, -(-t_c // multiple) * multiple)
        r_c = min(r, -(-r_c // multiple) * multiple)
    tasks = _keep_first(x.task_mask, t_c)
    robots = _keep_first(robot_keep, r_c)
    where = (robots == x.robot.unsqueeze(1)).to(torch.int8).argmax(1)
    tf = x.task_features.gather(1, tasks.unsqueeze(-1).expand(-1, -1, x.task_features.shape[-1]))
    rf = x.robot_features.gather(1, robots.unsqueeze(-1).expand(-1, -1, x.robot_features.shape[-1]))
    bigraph = x.bigraph_mask.gather(1, robots.unsqueeze(-1).expand(-1, -1, t))
    bigraph = bigraph.gather(2, tasks.unsqueeze(1).expand(-1, r_c, -1))
    action = torch.cat([x.action_mask[:, :1], x.action_mask.gather(1, 1 + tasks)], 1)
    out = ModelInputs(
        task_features=tf,
        task_mask=x.task_mask.gather(1, tasks),
        robot_features=rf,
        robot_mask=x.robot_mask.gather(1, robots),
        robot=where,
        bigraph_mask=bigraph,
        action_mask=action,
        time=x.time,
        depot=x.depot,
    )
    return out, Compaction(tasks, robots, t, r)


def inputs_to(x: ModelInputs, device: torch.device | str) -> ModelInputs:
    """The batch on ``device`` (the same tensors where they are there already)."""
    return ModelInputs(*(field.to(device) for field in x))


def index_inputs(x: ModelInputs, index: torch.Tensor) -> ModelInputs:
    """The rows ``index`` of a batch of inputs."""
    return ModelInputs(*(field[index] for field in x))


def size_chunks(
    counts: torch.Tensor, max_rows: int | None = None, min_rows: int = 8, ratio: float = 1.5
) -> list[torch.Tensor]:
    """Split a batch into chunks of similar node counts (row indices per chunk).

    Rows are sorted by ``counts`` (the live tasks of each state, say); a chunk closes when the
    next count exceeds ``ratio`` times the chunk's first (and the chunk has ``min_rows`` rows)
    or at ``max_rows`` rows. Padding a state to its chunk's largest count then costs at most
    about ``ratio`` times its own, while a batch of one size stays one chunk.
    """
    order = torch.argsort(counts, stable=True)
    sorted_counts = counts[order].tolist()
    chunks: list[torch.Tensor] = []
    start = 0
    n = len(sorted_counts)
    for k in range(1, n + 1):
        full = max_rows is not None and k - start >= max_rows
        if (
            k == n
            or full
            or (k - start >= min_rows and sorted_counts[k] > ratio * max(sorted_counts[start], 1))
        ):
            chunks.append(order[start:k])
            start = k
    return chunks
