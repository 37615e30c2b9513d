"""The MDP state as arrays for learning (docs/problem.md, section 1.7: what a robot sees).

Two observation versions (docs/env.md): ``v0`` below, the paper's features scaled by the
paper's constants, and ``v1`` (:func:`task_features_v1` ...), scale-free and variant-aware.

Task node features ``[x_i, y_i, tau_i, w_i^t]`` and robot node features
``[x_r, y_r, Delta_r, c_r, t_r^next]``, normalised; both graphs fully connected with edge weights
``Omega_ij = 1 / (1 + ||delta_i - delta_j||)`` (Euclidean norm of the feature difference).
Shared by the Gymnasium env and the learned plugins, so both see exactly the same inputs.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: Scale of times (deadlines, next decision times), s: the paper's largest deadline.
TIME_SCALE = 550.0
#: Scale of demand, units: the paper's largest demand.
DEMAND_SCALE = 10.0
TASK_FEATURES = 4
ROBOT_FEATURES = 5


def task_features(state: Any) -> np.ndarray:
    """(N_T, 4) float32: x, y (km), deadline / TIME_SCALE, unreserved demand / DEMAND_SCALE.

    A task not released yet (docs/problem.md, section 3) is all zeros: nothing of it may be
    seen, and with no demand and a passed deadline the networks mask it out.
    """
    out = np.empty((state.n_tasks, TASK_FEATURES), dtype=np.float32)
    out[:, 0:2] = state.task_xy
    out[:, 2] = state.deadline / TIME_SCALE
    out[:, 3] = state.task_unreserved / DEMAND_SCALE
    released = getattr(state, "task_released", None)
    if released is not None and not released.all():
        out[~released] = 0.0
    return out


def robot_features(state: Any) -> np.ndarray:
    """(N_R, 5) float32: destination x, y (km), range / its range_max, payload / its
    capacity, next decision time / TIME_SCALE."""
    scenario = state.scenario
    out = np.empty((state.n_robots, ROBOT_FEATURES), dtype=np.float32)
    out[:, 0:2] = state.robot_xy
    out[:, 2] = state.robot_range / scenario.robot_range  # of each robot's own, so a mixed
    out[:, 3] = state.robot_payload / scenario.robot_capacity  # fleet reads as fractions
    out[:, 4] = state.robot_next_time / TIME_SCALE
    return out


def similarity_adjacency(features: np.ndarray) -> np.ndarray:
    """(N, N) float32 edge weights 1 / (1 + ||f_i - f_j||) of a fully connected graph."""
    diff = features[:, None, :] - features[None, :, :]
    return (1.0 / (1.0 + np.sqrt(np.einsum("ijk,ijk->ij", diff, diff)))).astype(np.float32)


# ---- observation v1: scale-free, variant-aware (docs/env.md) --------------------------------
#: The observation versions: ``"v0"`` (the paper's features, scaled by the paper's constants)
#: and ``"v1"`` (scale-free, with per-robot capacity and speed and task release times).
OBSERVATIONS = ("v0", "v1")
#: v1 task features: x, y (relative to the depot, / L), deadline / H, unreserved / C, release / H.
TASK_FEATURES_V1 = 5
#: v1 robot features: x, y (/ L), range, payload, capacity, speed, next time / H, wait / H.
ROBOT_FEATURES_V1 = 8
#: v1 clips every ratio that has no natural bound (a capacity or a demand many times the
#: fleet's mean, a next decision time far past the horizon) to this.
CLIP = 10.0


def feature_sizes(observation: str) -> tuple[int, int]:
    """(task, robot) feature widths of an observation version; ValueError for another."""
    if observation == "v0":
        return TASK_FEATURES, ROBOT_FEATURES
    if observation == "v1":
        return TASK_FEATURES_V1, ROBOT_FEATURES_V1
    raise ValueError(f"observation: {observation!r} must be one of {', '.join(OBSERVATIONS)}")


def observation_of(task_features: int, robot_features: int) -> str:
    """The observation version whose feature widths are these; ValueError for none."""
    for version in OBSERVATIONS:
        if feature_sizes(version) == (task_features, robot_features):
            return version
    raise ValueError(
        f"feature sizes: {task_features} task and {robot_features} robot features match no "
        f"observation version ({', '.join(OBSERVATIONS)})"
    )


def horizon(state: Any) -> float:
    """H, s: the largest deadline of the tasks released by now (known information only;
    constant for a scenario without releases). 1.0 when no task is released yet."""
    deadline = state.deadline
    released = getattr(state, "task_released", None)
    if released is not None and not released.all():
        if not released.any():
            return 1.0
        deadline = deadline[released]
    return float(deadline.max())


def fleet_scales(scenario: Any) -> tuple[float, float]:
    """(mean speed v, km/s; mean capacity C, units) of the fleet: public constants."""
    speed, capacity = scenario.robot_speed, scenario.robot_capacity
    return float(speed.sum()) / speed.size, float(capacity.sum()) / capacity.size


#: How a v0 network reads a scenario's numbers (``units`` of the learned plugins, docs/env.md):
#: ``"paper"`` as km, s and demand units (as trained), ``"scenario"`` mapped into the paper's
#: scales by :func:`units_v0` first.
UNITS = ("paper", "scenario")
#: The paper's mean depot-task distance, km: the mean distance of two uniform points of the
#: unit square, (2 + sqrt 2 + 5 ln(1 + sqrt 2)) / 15.
PAPER_DISTANCE = (2.0 + np.sqrt(2.0) + 5.0 * np.log(1.0 + np.sqrt(2.0))) / 15.0
#: The paper's robot capacity, units.
PAPER_CAPACITY = 6.0


def units_v0(state: Any) -> tuple[float, float, float]:
    """(length, time, demand) factors that put a state's scenario in the paper's scales, for a
    v0 network trained there (``units="scenario"``): lengths x ``PAPER_DISTANCE / d`` with d
    the mean distance of the released tasks to the depot, times x ``TIME_SCALE / H``
    (:func:`horizon`), demand x ``PAPER_CAPACITY / C`` (:func:`fleet_scales`). Known
    information only; constant for a scenario without releases. A length of 1.0 when no task
    is released yet or all lie at the depot.

    The length and the time are scaled apart: the paper's area (1 km) and horizon (550 s) are
    what the network knows; an instance's travel times relative to its horizon are not the
    paper's either way (the VRPLIB instances' clients are ~1-5 % of the horizon from the
    depot, the paper's ~10 %), and mapping the spatial extent measured better (docs/env.md).
    """
    released = getattr(state, "task_released", None)
    xy = state.task_xy - state.depot
    if released is not None and not released.all():
        xy = xy[released]
    mean = float(np.hypot(xy[:, 0], xy[:, 1]).mean()) if len(xy) else 0.0
    length = PAPER_DISTANCE / mean if mean > 0 else 1.0
    _, capacity = fleet_scales(state.scenario)
    return length, TIME_SCALE / horizon(state), PAPER_CAPACITY / capacity


def map_units_v0(state: Any, task: np.ndarray, robot: np.ndarray) -> tuple[float, float]:
    """Scale v0 task and robot features (:func:`task_features`, :func:`robot_features`, in
    place) by :func:`units_v0`; returns (length, time) factors for the depot and the clock.
    What ``units="scenario"`` reads, at play (:func:`mrta.nn.inputs.from_state`) and in
    training (``mrta train --units scenario``)."""
    length, scale, demand = units_v0(state)
    task[:, 0:2] *= length
    task[:, 2] *= scale
    task[:, 3] *= demand
    robot[:, 0:2] *= length
    robot[:, 4] *= scale
    return length, scale


def scales_v1(state: Any) -> tuple[float, float, float]:
    """(H s, v km/s, C units): :func:`horizon` and :func:`fleet_scales` of a state."""
    return (horizon(state), *fleet_scales(state.scenario))


def task_features_v1(
    state: Any, out: np.ndarray | None = None, scales: tuple[float, float, float] | None = None
) -> np.ndarray:
    """(N_T, 5) float32, scale-free: with H = :func:`horizon`, v, C = :func:`fleet_scales` and
    L = v H (km a robot of mean speed covers in the horizon):

    ``(x - x_depot) / L, (y - y_depot) / L, deadline / H, unreserved / C, release / H``

    (ratios clipped to [0, CLIP]). A task not released yet is all zeros (and masked:
    :func:`task_mask_v1`). Written into ``out`` when given; ``scales``: :func:`scales_v1`.
    """
    scenario = state.scenario
    h, speed, capacity = scales or scales_v1(state)
    length = speed * h
    if out is None:
        out = np.empty((state.n_tasks, TASK_FEATURES_V1), dtype=np.float32)
    out[:, 0:2] = (state.task_xy - state.depot) / length
    out[:, 2] = state.deadline / h
    out[:, 3] = np.minimum(state.task_unreserved / capacity, CLIP)
    out[:, 4] = scenario.task_release / h
    released = getattr(state, "task_released", None)
    if released is not None and not released.all():
        out[~released] = 0.0
    return out


def robot_features_v1(
    state: Any, out: np.ndarray | None = None, scales: tuple[float, float, float] | None = None
) -> np.ndarray:
    """(N_R, 8) float32, scale-free (H, L, v, C as :func:`task_features_v1`):

    ``(x - x_depot) / L, (y - y_depot) / L`` of the destination, ``min(range, v_r H) / L``
    (range beyond what the robot can drive by the horizon never binds: an imported instance's
    unlimited range reads ``v_r / v``), ``payload / C``, ``capacity / C``, ``v_r / v``,
    ``t_next / H`` and ``(t_next - t) / H`` (ratios clipped to [0, CLIP]). A robot that has
    retired or failed is all zeros (and masked: :func:`robot_mask_v1`).
    """
    scenario = state.scenario
    h, speed, capacity = scales or scales_v1(state)
    length = speed * h
    robot_speed = scenario.robot_speed
    if out is None:
        out = np.empty((state.n_robots, ROBOT_FEATURES_V1), dtype=np.float32)
    out[:, 0:2] = (state.robot_xy - state.depot) / length
    out[:, 2] = np.minimum(state.robot_range, robot_speed * h) / length
    out[:, 3] = np.minimum(state.robot_payload / capacity, CLIP)
    out[:, 4] = np.minimum(scenario.robot_capacity / capacity, CLIP)
    out[:, 5] = np.minimum(robot_speed / speed, CLIP)
    next_time = state.robot_next_time
    out[:, 6] = np.minimum(next_time / h, CLIP)
    out[:, 7] = np.clip((next_time - state.time) / h, 0.0, CLIP)
    gone = ~robot_mask_v1(state)
    if gone.any():
        out[gone] = 0.0
    return out


def task_mask_v1(state: Any, out: np.ndarray | None = None) -> np.ndarray:
    """(N_T,) bool: the live tasks, those released with unreserved demand and a deadline not
    yet passed, or that some robot can still serve. Everything else (unreleased, fully
    reserved, expired) is masked like padding."""
    live = state.task_unreserved > 0
    live &= state.deadline >= state.time
    released = getattr(state, "task_released", None)
    if released is not None:
        live &= released
    live |= state.feasible.any(0)
    if out is not None:
        out[:] = live
        return out
    return live


def robot_mask_v1(state: Any) -> np.ndarray:
    """(N_R,) bool: the robots still active (neither retired nor failed)."""
    active = ~state.robot_retired
    failed = getattr(state, "robot_failed", None)
    if failed is not None:
        active &= ~failed
    return active


def time_v1(state: Any, scales: tuple[float, float, float] | None = None) -> float:
    """The current time / H (:func:`horizon`)."""
    return float(state.time) / (scales[0] if scales else horizon(state))
