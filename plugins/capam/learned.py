"""What ``mrta train capam`` trains: the SB3 policy of CapAM and its warm-start loss.

* :class:`CapAMActorCritic`: Discrete(1 + N_T) actions; a categorical over the masked
  log-probabilities of :class:`mrta_plugins.capam.network.CapAMNet`.
* :func:`imitation`: cross-entropy on BiG-MRTA's decisions (behaviour cloning).
* :func:`learned_model`: the :class:`mrta.rl.learned.LearnedModel` the plugin registers.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from torch import nn

from mrta.nn.inputs import Compaction, ModelInputs, from_observation
from mrta.rl.expert import ExpertBatch, decision_loss
from mrta.rl.learned import LearnedModel
from mrta.rl.policies import NetworkPolicy
from mrta_plugins.capam.network import CapAMNet

#: ``mrta train capam``'s default hyperparameters (the paper's).
ARCH = {"hidden": 128, "layers": 2, "powers": 3, "hops": 2, "heads": 8}


class CapAMActorCritic(NetworkPolicy):
    """CapAM: a categorical policy over the depot and the tasks.

    The network runs on the compact batch (live tasks only, :func:`mrta.nn.inputs.compact`):
    a compact action ``k`` (1..T_c) is the env's task ``1 + where.tasks[k - 1]``.
    """

    network_class = CapAMNet

    def _evaluate(self, obs: Any) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(from_observation(obs))

    def _act(
        self, x: ModelInputs, where: Compaction, deterministic: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        logp, value = self.net(x)
        logp = logp.float()
        chosen = logp.argmax(-1) if deterministic else torch.multinomial(logp.exp(), 1).squeeze(-1)
        taken = logp.gather(-1, chosen.unsqueeze(-1)).squeeze(-1)
        task = where.tasks.gather(1, (chosen - 1).clamp_min(0).unsqueeze(-1)).squeeze(-1)
        actions = torch.where(chosen > 0, task + 1, torch.zeros_like(task))
        return actions, value, taken

    def _score(
        self, x: ModelInputs, where: Compaction, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        logp, value = self.net(x)
        logp = logp.float()
        full = where.actions_to_full(logp, -math.inf)
        taken = full.gather(-1, actions.reshape(-1, 1).long()).squeeze(-1)
        finite = torch.isfinite(logp)
        entropy = -(logp.exp() * torch.where(finite, logp, torch.zeros_like(logp))).sum(-1)
        return value, taken, entropy

    def _value(self, x: ModelInputs) -> torch.Tensor:
        return self.net(x)[1]


def imitation(net: nn.Module, batch: ExpertBatch) -> tuple[torch.Tensor, torch.Tensor]:
    """(cross-entropy of the expert's actions, (B,) values) of a warm-start batch."""
    logp, value = net(batch.inputs)
    return decision_loss(logp, batch), value


def greedy(net: nn.Module, x: ModelInputs) -> torch.Tensor:
    """(B, 1 + N_T) log-probabilities: the most probable action is CapAM's decision."""
    logp, _ = net(x)
    return logp


def learned_model() -> LearnedModel:
    """CapAM as ``mrta train`` trains it."""
    return LearnedModel(
        network=CapAMNet,
        policy=CapAMActorCritic,
        action="task",
        imitation=imitation,
        greedy=greedy,
        arch=dict(ARCH),
        description="CapAM: a policy network that picks the deciding robot's action",
    )
