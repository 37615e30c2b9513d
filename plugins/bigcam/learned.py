"""What ``mrta train bigcam`` trains: the SB3 policy of BiG-CAM and its warm-start loss.

* :class:`BiGCAMActorCritic`: the action is the bigraph's log-weight matrix (flattened); every
  feasible edge's ``log W`` is drawn from N(mu, sigma^2), i.e. ``W ~ LogNormal(mu, sigma)``;
  infeasible edges carry 0 and are ignored. The log-probability is the LogNormal log-density
  summed over the feasible edges (:func:`mrta_plugins.bigcam.network.log_prob`), exact for
  ``exploration="sample"``. ``exploration="epsilon"`` is the paper's epsilon-greedy (each edge
  sampled with probability epsilon, else its mean): the action then has no density, and the
  LogNormal density of the action taken is used as the paper's surrogate (biased).
  ``exploration="decider"`` samples the deciding robot's row alone (the other rows at their
  deterministic weights): the action is then that row, its log-probability the density over
  the decider's feasible edges, and the other rows are the robots' bids as the env sees them.
* :func:`imitation`: the warm start on BiG-MRTA's weights and matching (docs/learned.md).
* :func:`learned_model`: the :class:`mrta.rl.learned.LearnedModel` the plugin registers.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from mrta.nn.inputs import Compaction, ModelInputs, from_observation
from mrta.rl.expert import ExpertBatch, expert_log_weights, matching_hinge
from mrta.rl.learned import LearnedModel
from mrta.rl.policies import NetworkPolicy
from mrta_plugins.bigcam import network as bigcam_net
from mrta_plugins.bigcam.network import BiGCAMNet

EXPLORATION = ("sample", "epsilon", "decider")
#: ``mrta train bigcam``'s default hyperparameters (the paper's).
ARCH = {"hidden": 128, "layers": 2, "powers": 3, "hops": 2, "heads": 8}


class BiGCAMActorCritic(NetworkPolicy):
    """BiG-CAM: a LogNormal policy over the feasible bigraph weights.

    Extra keyword arguments: ``exploration`` ("sample", "epsilon" or "decider"), ``epsilon`` (0.2),
    ``greedy`` ("mean" or "median": the deterministic weights), ``log_prob`` ("sum": the
    LogNormal log-density summed over the feasible edges; "mean": divided by their number,
    so that PPO's ratio is the geometric mean of the per-edge ratios, and the entropy too).
    """

    network_class = BiGCAMNet

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Any,
        arch: dict[str, Any] | None = None,
        exploration: str = "sample",
        epsilon: float = 0.2,
        greedy: str = "mean",
        log_prob: str = "sum",
        **kwargs: Any,
    ) -> None:
        if exploration not in EXPLORATION:
            raise ValueError(
                f"exploration: {exploration!r} must be one of {', '.join(EXPLORATION)}"
            )
        if not (isinstance(epsilon, (int, float)) and 0.0 <= epsilon <= 1.0):
            raise ValueError(f"epsilon: {epsilon!r} must be a probability in [0, 1]")
        bigcam_net.greedy_log_weights(torch.zeros(1), torch.ones(1), greedy)  # validates
        if log_prob not in ("sum", "mean"):
            raise ValueError(f"log_prob: {log_prob!r} must be 'sum' or 'mean'")
        self.log_prob = log_prob
        self.exploration, self.epsilon, self.greedy = exploration, float(epsilon), greedy
        robots, tasks = cast(spaces.Dict, observation_space)["bigraph_mask"].shape or (0, 0)
        self.max_robots, self.max_tasks = robots, tasks
        super().__init__(observation_space, action_space, lr_schedule, arch=arch, **kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            exploration=self.exploration,
            epsilon=self.epsilon,
            greedy=self.greedy,
            log_prob=self.log_prob,
        )
        return data

    def _evaluate(self, obs: Any) -> tuple[torch.Tensor, ...]:
        x = from_observation(obs)
        mu, sigma, value = self.net(x)
        return mu, sigma, bigcam_net.edge_mask(x), value

    def _act(
        self, x: ModelInputs, where: Compaction, deterministic: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mu, sigma, value = self.net(x)
        mu, sigma = mu.float(), sigma.float()
        edges = bigcam_net.edge_mask(x)
        greedy = bigcam_net.greedy_log_weights(mu, sigma, self.greedy)
        if deterministic:
            z = greedy
        else:
            z = mu + sigma * torch.randn_like(mu)
            if self.exploration == "epsilon":
                z = torch.where(torch.rand_like(mu) < self.epsilon, z, greedy)
            elif self.exploration == "decider":
                z = torch.where(decider_rows(x, mu.shape), z, greedy)
        z = z.masked_fill(~edges, 0.0)
        edges = self._stochastic(x, edges)
        logp = self._per_edge(bigcam_net.log_prob(z, mu, sigma, edges), edges)
        return where.edges_to_full(z), value, logp

    def _score(
        self, x: ModelInputs, where: Compaction, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        z = where.edges_from_full(actions.float())
        if self.exploration == "decider":
            # Only the decider's row is drawn: decode that row alone (one query, not R).
            mu, sigma, value = cast(BiGCAMNet, self.net).decider_row(x)
            rows = torch.arange(z.shape[0], device=z.device)
            z = z[rows, x.robot].unsqueeze(1)
            edges = bigcam_net.edge_mask(x)[rows, x.robot].unsqueeze(1)
        else:
            mu, sigma, value = self.net(x)
            edges = bigcam_net.edge_mask(x)
        mu, sigma = mu.float(), sigma.float()
        return (
            value,
            self._per_edge(bigcam_net.log_prob(z, mu, sigma, edges), edges),
            self._per_edge(bigcam_net.entropy(sigma, edges), edges),
        )

    def _stochastic(self, x: ModelInputs, edges: torch.Tensor) -> torch.Tensor:
        """The edges the action draws (all, or the decider's row for ``"decider"``)."""
        if self.exploration != "decider":
            return edges
        return edges & decider_rows(x, edges.shape)

    def _per_edge(self, total: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
        """``total`` (B,) as is (``log_prob="sum"``) or per feasible edge (``"mean"``)."""
        if self.log_prob == "sum":
            return total
        return total / edges.sum((-2, -1)).clamp_min(1).to(total.dtype)

    def _value(self, x: ModelInputs) -> torch.Tensor:
        return self.net(x)[2]


def decider_rows(x: ModelInputs, shape: torch.Size) -> torch.Tensor:
    """(B, R, T) bool: True on the deciding robot's row."""
    rows = torch.arange(shape[-2], device=x.robot.device) == x.robot.unsqueeze(-1)
    return rows.unsqueeze(-1).expand(shape)


def imitation(net: nn.Module, batch: ExpertBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """(imitation loss, (B,) values) of a warm-start batch.

    The log of the deterministic weight the matcher will see (the LogNormal mean
    ``mu + sigma^2 / 2``) regressed on ``log max(w_expert, floor)`` over the feasible edges,
    ``log sigma`` pulled towards ``log batch.std_target``, plus ``batch.hinge`` times
    :func:`mrta.rl.expert.matching_hinge` (the expert's matching must win under the learned
    weights).
    """
    x = batch.inputs
    mu, sigma, value = net(x)
    edges = bigcam_net.edge_mask(x)
    target = expert_log_weights(batch)
    fitted = bigcam_net.greedy_log_weights(mu, sigma, "mean")
    m = edges.float()
    count = m.sum().clamp_min(1.0)
    loss = (((fitted - target) ** 2) * m).sum() / count
    loss = loss + (((torch.log(sigma) - np.log(batch.std_target)) ** 2) * m).sum() / count
    if batch.hinge > 0:
        loss = loss + matching_hinge(
            torch.exp(fitted) * m, batch.data, batch.index, batch.matcher, batch.hinge
        )
    return loss, value


def greedy(net: nn.Module, x: ModelInputs) -> torch.Tensor:
    """(B, R, T) the LogNormal mean weights on the edges, 0 elsewhere."""
    mu, sigma, _ = net(x)
    w = torch.exp(bigcam_net.greedy_log_weights(mu, sigma, "mean"))
    return w * bigcam_net.edge_mask(x)


def learned_model() -> LearnedModel:
    """BiG-CAM as ``mrta train`` trains it."""
    return LearnedModel(
        network=BiGCAMNet,
        policy=BiGCAMActorCritic,
        action="bigraph",
        imitation=imitation,
        greedy=greedy,
        arch=dict(ARCH),
        policy_options=("exploration", "epsilon", "greedy", "log_prob"),
        description="BiG-CAM: an incentive network giving the bigraph weights",
    )
