"""The expert's incentive recomputed from the scale-free v1 inputs: a prior for learned models.

BiG-MRTA's incentive (docs/problem.md, section 2.1) is
``omega_ri = max(0, l_ri) exp(-t_i^r / alpha)`` with the range margin
``l_ri = Delta_r - (d_ri + d_i0)`` and ``t_i^r`` the time robot r reaches task i going there
next. Every quantity in it is a plain function of the v1 features (docs/env.md): positions are
relative to the depot in units of ``L = v H``, range in units of L, ``t_next`` in units of H and
a robot's speed in units of the fleet's mean v, so in those units

    l_ri / L = range_r - |p_r - p_i| - |p_i|
    t_i^r / H = t_next_r + |p_r - p_i| / (v_r / v)

and with ``alpha = H`` (BiG-MRTA's scale-free time scale, ``alpha="deadline"``: the latest
released deadline, the H of the observation) ``log omega_ri = log(l_ri / L) - t_i^r / H + log L``.
The constant ``log L`` does not change a matching (scaling every weight by L), so
:func:`expert_log_incentive` is, up to float rounding and the v1 range clip (a range beyond what
the robot can drive by H reads as ``v_r H``), the log of BiG-MRTA's weights with
``alpha="deadline"``.

A learned incentive that adds its output to this prior (``prior="expert"`` of BiG-CAM) starts
as the expert and learns corrections to it: residual policy learning.
"""

from __future__ import annotations

import numpy as np
import torch

from mrta.nn.inputs import ModelInputs

#: What a learned model's output is added to: nothing (the paper) or the expert.
PRIORS = ("none", "expert")
#: The smallest range margin (units of L) whose log is taken: a feasible edge with no margin
#: left gets log(1e-6) = -13.8 (the expert's weight there is ~0) instead of -inf.
MARGIN_FLOOR = 1e-6
#: The smallest speed ratio v_r / v divided by (padding and retired robots read 0).
SPEED_FLOOR = 1e-6


def expert_log_incentive(x: ModelInputs) -> torch.Tensor:
    """(B, R, T) float32: ``log`` of BiG-MRTA's incentive (``alpha = H``) up to ``log L``.

    Reads observation v1 inputs (task features ``x, y, deadline, unreserved, release``; robot
    features ``x, y, range, payload, capacity, speed, t_next, t_next - t``); finite
    everywhere, meaningful on the bigraph's edges. Computed in float32 outside autocast.
    """
    if x.task_features.shape[-1] != 5 or x.robot_features.shape[-1] != 8:
        raise ValueError(
            "expert prior: it reads observation v1 (5 task and 8 robot features), got "
            f"{x.task_features.shape[-1]} and {x.robot_features.shape[-1]}"
        )
    with torch.autocast(x.task_features.device.type, enabled=False):
        tasks = x.task_features.float()
        robots = x.robot_features.float()
        task_xy, robot_xy = tasks[..., :2], robots[..., :2]
        to_task = torch.cdist(robot_xy, task_xy, compute_mode="donot_use_mm_for_euclid_dist")
        home = torch.linalg.vector_norm(task_xy, dim=-1).unsqueeze(-2)  # (B, 1, T)
        margin = robots[..., 2:3] - to_task - home
        arrival = robots[..., 6:7] + to_task / robots[..., 5:6].clamp_min(SPEED_FLOOR)
        return torch.log(margin.clamp_min(MARGIN_FLOOR)) - arrival


def expert_actions(x: ModelInputs) -> torch.Tensor:
    """(B,) int64: the deciding robot's action under BiG-MRTA (``alpha = H``) in each state:
    1 + its task in a maximum-weight matching of ``exp(`` :func:`expert_log_incentive` ``)``
    over the bigraph's edges, or 0 (the depot) when it has no edge or is left unmatched.

    One scipy ``linear_sum_assignment`` per state (no batched solver exists), on the block of
    robots and tasks that have an edge (:func:`mrta.bigraph.edge_lines`, as the Allocator and
    the ``scipy`` matcher; the registry's matchers are a layer mrta.nn does not import).
    Robots alike (all at the depot at t = 0) make several matchings optimal: this returns one
    of them, which may not be the hungarian matcher's. No gradient flows through it (an
    input, not a parameter).
    """
    return _expert_matching(x, every_robot=False)


def expert_assignment(x: ModelInputs) -> torch.Tensor:
    """(B, R) int64: every robot's action in the matching of :func:`expert_actions` (1 + its
    task, or 0 when it has no edge or is left unmatched); the decider's column is
    :func:`expert_actions`."""
    return _expert_matching(x, every_robot=True)


def _expert_matching(x: ModelInputs, every_robot: bool) -> torch.Tensor:
    """The actions of the deciders (B,) or of every robot (B, R) in the expert's matchings."""
    from scipy.optimize import linear_sum_assignment

    from mrta.bigraph import edge_lines

    with torch.no_grad():
        edges = x.bigraph_mask & x.task_mask.unsqueeze(1) & x.robot_mask.unsqueeze(-1)
        weights = torch.exp(expert_log_incentive(x)).masked_fill(~edges, 0.0)
        w, e = weights.double().cpu().numpy(), edges.cpu().numpy()
        deciders = x.robot.cpu().numpy()
    out = np.zeros(w.shape[:2] if every_robot else w.shape[0], dtype=np.int64)
    for b in range(w.shape[0]):
        d = int(deciders[b])
        if not (e[b].any() if every_robot else e[b, d].any()):
            continue  # no edge: the depot
        rows, cols = edge_lines(e[b])
        r, c = linear_sum_assignment(w[b][np.ix_(rows, cols)], maximize=True)
        robots, tasks = rows[r], cols[c]
        positive = w[b, robots, tasks] > 0
        if every_robot:
            out[b, robots[positive]] = 1 + tasks[positive]
            continue
        hit = np.flatnonzero((robots == d) & positive)
        if hit.size:
            out[b] = 1 + tasks[hit[0]]
    return torch.from_numpy(out).to(x.robot.device)


def check_prior(model: str, prior: object, observation: str) -> None:
    """ValueError unless ``prior`` is one of :data:`PRIORS` and, for ``"expert"``, the
    network reads observation v1 (``model``: its name, for the message)."""
    if prior not in PRIORS:
        raise ValueError(
            f"{model} architecture: prior = {prior!r} must be one of {', '.join(PRIORS)}"
        )
    if prior == "expert" and observation != "v1":
        raise ValueError(
            f"{model} architecture: prior = 'expert' reads observation v1 (task_features = 5, "
            f"robot_features = 8), not {observation}"
        )
