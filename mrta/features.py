"""The MDP state as arrays for learning (docs/problem.md, section 1.7: what a robot sees).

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
