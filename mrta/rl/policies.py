"""The stable-baselines3 glue shared by the learned models: a policy that is one network.

:class:`NetworkPolicy` is an SB3 ``ActorCriticPolicy`` whose whole model is ``self.net``, built
from ``network_class(**arch)``: actor and critic share the network (the value head sits on its
pooled embeddings), and SB3's feature extractor and MLP are bypassed. A learned model's plugin
subclasses it and says how the network's outputs make a distribution over the env's actions:

* ``network_class``: the network (its ``arch`` attribute holds its hyperparameters);
* ``_evaluate(obs)``: the network's outputs on the padded Dict observations of
  :class:`mrta.rl.envs.TrainingEnv` (read them with :func:`mrta.nn.inputs.from_observation`),
  the value last;
* ``forward(obs, deterministic)`` -> (actions, values (B, 1), log-probabilities) and
  ``evaluate_actions(obs, actions)`` -> (values (B, 1), log-probabilities, entropy), as SB3's.

CapAM's (``mrta_plugins.capam.learned``) and BiG-CAM's (``mrta_plugins.bigcam.learned``) are the
examples: a categorical over the depot and the tasks, and a LogNormal over the bigraph weights.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy


class NetworkPolicy(ActorCriticPolicy):
    """An ActorCriticPolicy whose whole model is ``self.net`` (built in ``_build``).

    Args:
        observation_space, action_space, lr_schedule: as SB3's.
        arch: the network's hyperparameters (``network_class(**arch)``).
        **kwargs: SB3's ``ActorCriticPolicy`` options (``ortho_init`` is always off: the
            network initialises itself).
    """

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
        optimizer: Callable[..., torch.optim.Optimizer] = self.optimizer_class
        self.optimizer = optimizer(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["arch"] = self.arch
        return data

    def _evaluate(self, obs: Any) -> tuple[torch.Tensor, ...]:
        """The network's outputs on ``obs``, the (B,) values last."""
        raise NotImplementedError(f"{type(self).__name__}: define _evaluate")

    def predict_values(self, obs: Any) -> torch.Tensor:
        return self._evaluate(obs)[-1].unsqueeze(-1)

    def get_distribution(self, obs: Any) -> Any:
        raise NotImplementedError(f"{type(self).__name__}: use forward / evaluate_actions")

    def _predict(self, observation: Any, deterministic: bool = False) -> torch.Tensor:
        return self.forward(observation, deterministic)[0]
