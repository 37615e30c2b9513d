"""stable-baselines3 actor-critic policies of CapAM and BiG-CAM.

Both read the padded Dict observations of :class:`mrta.rl.envs.TrainingEnv` (masks included)
through :func:`mrta.nn.inputs.from_observation`, share one network between actor and critic
(the value head sits on pooled embeddings) and bypass SB3's feature extractor and MLP.

* :class:`CapAMPolicy`: Discrete(1 + N_T) actions; a categorical over the masked
  log-probabilities of :class:`mrta.nn.capam.CapAMNet`.
* :class:`BiGCAMPolicy`: the action is the bigraph's log-weight matrix (flattened); every
  feasible edge's ``log W`` is drawn from N(mu, sigma^2), i.e. ``W ~ LogNormal(mu, sigma)``;
  infeasible edges carry 0 and are ignored. The log-probability is the LogNormal log-density
  summed over the feasible edges (:func:`mrta.nn.bigcam.log_prob`), exact for
  ``exploration="sample"``. ``exploration="epsilon"`` is the paper's epsilon-greedy (each edge
  sampled with probability epsilon, else its mean): the action then has no density, and the
  LogNormal density of the action taken is used as the paper's surrogate (biased).
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from mrta.nn import bigcam as bigcam_net
from mrta.nn.bigcam import BiGCAMNet
from mrta.nn.capam import CapAMNet
from mrta.nn.inputs import from_observation

EXPLORATION = ("sample", "epsilon")


class _NetworkPolicy(ActorCriticPolicy):
    """An ActorCriticPolicy whose whole model is ``self.net`` (built in ``_build``)."""

    network_class: type[torch.nn.Module]

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Any,
        arch: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        self.arch = dict(arch or {})
        kwargs["ortho_init"] = False
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        self.net = self.network_class(**self.arch)
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["arch"] = self.arch
        return data

    def predict_values(self, obs: Any) -> torch.Tensor:
        return self._evaluate(obs)[-1].unsqueeze(-1)

    def get_distribution(self, obs: Any) -> Any:
        raise NotImplementedError(f"{type(self).__name__}: use forward / evaluate_actions")


class CapAMPolicy(_NetworkPolicy):
    """CapAM: a categorical policy over the depot and the tasks."""

    network_class = CapAMNet

    def _evaluate(self, obs: Any) -> tuple[torch.Tensor, torch.Tensor]:
        return self.net(from_observation(obs))

    def forward(
        self, obs: Any, deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        logp, value = self._evaluate(obs)
        actions = logp.argmax(-1) if deterministic else torch.multinomial(logp.exp(), 1).squeeze(-1)
        return actions, value.unsqueeze(-1), logp.gather(-1, actions.unsqueeze(-1)).squeeze(-1)

    def evaluate_actions(
        self, obs: Any, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        logp, value = self._evaluate(obs)
        actions = actions.reshape(-1).long()
        taken = logp.gather(-1, actions.unsqueeze(-1)).squeeze(-1)
        finite = torch.isfinite(logp)
        p = logp.exp()
        entropy = -(p * torch.where(finite, logp, torch.zeros_like(logp))).sum(-1)
        return value.unsqueeze(-1), taken, entropy

    def _predict(self, observation: Any, deterministic: bool = False) -> torch.Tensor:
        return self.forward(observation, deterministic)[0]


class BiGCAMPolicy(_NetworkPolicy):
    """BiG-CAM: a LogNormal policy over the feasible bigraph weights.

    Extra keyword arguments: ``exploration`` ("sample" or "epsilon"), ``epsilon`` (0.2),
    ``greedy`` ("mean" or "median": the deterministic weights).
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
        **kwargs: Any,
    ) -> None:
        if exploration not in EXPLORATION:
            raise ValueError(
                f"exploration: {exploration!r} must be one of {', '.join(EXPLORATION)}"
            )
        if not (isinstance(epsilon, (int, float)) and 0.0 <= epsilon <= 1.0):
            raise ValueError(f"epsilon: {epsilon!r} must be a probability in [0, 1]")
        bigcam_net.greedy_log_weights(torch.zeros(1), torch.ones(1), greedy)  # validates
        self.exploration, self.epsilon, self.greedy = exploration, float(epsilon), greedy
        self.max_robots, self.max_tasks = observation_space["bigraph_mask"].shape
        super().__init__(observation_space, action_space, lr_schedule, arch=arch, **kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(exploration=self.exploration, epsilon=self.epsilon, greedy=self.greedy)
        return data

    def _evaluate(self, obs: Any) -> tuple[torch.Tensor, ...]:
        x = from_observation(obs)
        mu, sigma, value = self.net(x)
        return mu, sigma, bigcam_net.edge_mask(x), value

    def forward(
        self, obs: Any, deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mu, sigma, edges, value = self._evaluate(obs)
        greedy = bigcam_net.greedy_log_weights(mu, sigma, self.greedy)
        if deterministic:
            z = greedy
        else:
            z = mu + sigma * torch.randn_like(mu)
            if self.exploration == "epsilon":
                z = torch.where(torch.rand_like(mu) < self.epsilon, z, greedy)
        z = z.masked_fill(~edges, 0.0)
        logp = bigcam_net.log_prob(z, mu, sigma, edges)
        return z.flatten(1), value.unsqueeze(-1), logp

    def evaluate_actions(
        self, obs: Any, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mu, sigma, edges, value = self._evaluate(obs)
        z = actions.reshape(mu.shape)
        return (
            value.unsqueeze(-1),
            bigcam_net.log_prob(z, mu, sigma, edges),
            bigcam_net.entropy(sigma, edges),
        )

    def _predict(self, observation: Any, deterministic: bool = False) -> torch.Tensor:
        return self.forward(observation, deterministic)[0]


POLICIES: dict[str, type[_NetworkPolicy]] = {"capam": CapAMPolicy, "bigcam": BiGCAMPolicy}
#: The env action kind of each model.
ACTION_KIND = {"capam": "task", "bigcam": "bigraph"}
