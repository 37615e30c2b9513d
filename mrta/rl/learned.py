"""Learned models as plugins: what ``mrta train NAME`` needs to train one.

A learned model is a torch network trained by PPO (:mod:`mrta.rl.train`). The core knows no
model by name: a plugin registers a :class:`LearnedModel` with the ``register_learned`` hook, and
``mrta train NAME``, the checkpoint loader and the expert warm start find it in the registry::

    from mrta.hookspecs import hookimpl

    def my_model() -> LearnedModel:          # called when training or loading a checkpoint
        from my_package.training import MyNet, MyActorCritic, my_loss, my_greedy
        return LearnedModel(network=MyNet, policy=MyActorCritic, action="task",
                            imitation=my_loss, greedy=my_greedy, arch={"width": 32})

    @hookimpl
    def register_learned(register):
        register("mymodel", my_model)

The same name is usually registered as an incentive (``action="bigraph"``) or a policy
(``action="task"``) too: that component plays the trained model (docs/learned.md, "Adding a
learned model"). A checkpoint names its model (``meta.model``); loading one builds the network
of the learned model registered under that name.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from mrta import plugins

if TYPE_CHECKING:
    import torch
    from torch import nn

    from mrta.nn.inputs import ModelInputs
    from mrta.rl.expert import ExpertBatch

#: The action kinds: ``"task"``, the network picks the deciding robot's action itself (a
#: Discrete(1 + N_T) env action); ``"bigraph"``, it outputs the bigraph's log-weights, which the
#: training env matches (hungarian) into the deciding robot's action (docs/learned.md).
ACTION_KINDS = ("task", "bigraph")


@dataclass
class LearnedModel:
    """What training, checkpoints and the warm start need of a learned model.

    Attributes:
        network: ``network(**arch) -> torch.nn.Module``: builds the network from its
            hyperparameters (a class, usually). The module has an ``arch`` dict attribute (its
            hyperparameters, stored in checkpoints) and must raise ValueError for a bad or
            oversized hyperparameter (see :func:`check_architecture`).
        policy: the stable-baselines3 ``ActorCriticPolicy`` subclass PPO trains, built as
            ``policy(observation_space, action_space, lr_schedule, arch=arch, **options)``;
            its ``net`` attribute is the network (:class:`mrta.rl.policies.NetworkPolicy` does
            all but the distribution). Observations are :class:`mrta.rl.envs.TrainingEnv`'s.
        action: ``"task"`` or ``"bigraph"`` (:data:`ACTION_KINDS`).
        imitation: the warm-start loss (``mrta train --init-from-expert``):
            ``imitation(net, batch) -> (loss, values)``, the imitation loss of BiG-MRTA's
            decisions (``"task"``) or weights (``"bigraph"``) on an
            :class:`mrta.rl.expert.ExpertBatch`, and the network's (B,) value predictions
            (fitted to the expert's returns). None: the model has no warm start.
        greedy: ``greedy(net, inputs) -> tensor``: the deterministic output the warm-start
            report scores against the expert: (B, 1 + N_T) action scores (``"task"``: the
            argmax is the action) or (B, R, T) bigraph weights > 0 on the edges
            (``"bigraph"``: the hungarian matching picks the action). None: no agreement score.
        arch: the hyperparameters ``mrta train`` uses unless told otherwise (``--hidden ...``,
            ``--arch KEY=VALUE``).
        policy_options: the :class:`mrta.rl.train.TrainConfig` fields passed to ``policy`` as
            keyword options (BiG-CAM: ``exploration``, ``epsilon``, ``greedy``).
        description: one line for ``mrta train --help``.
        name: the registered name (filled in by the registry).
    """

    network: Callable[..., nn.Module]
    policy: type[Any]
    action: str
    imitation: Callable[[nn.Module, ExpertBatch], tuple[torch.Tensor, torch.Tensor]] | None = None
    greedy: Callable[[nn.Module, ModelInputs], torch.Tensor] | None = None
    arch: dict[str, Any] = field(default_factory=dict)
    policy_options: tuple[str, ...] = ()
    description: str = ""
    name: str = ""

    def __post_init__(self) -> None:
        if self.action not in ACTION_KINDS:
            raise ValueError(f"action: {self.action!r} must be one of {', '.join(ACTION_KINDS)}")
        if not callable(self.network):
            raise ValueError(f"network: {self.network!r} is not callable")
        if not isinstance(self.policy, type):
            raise ValueError(f"policy: {self.policy!r} is not a class")
        for key in ("imitation", "greedy"):
            value = getattr(self, key)
            if value is not None and not callable(value):
                raise ValueError(f"{key}: {value!r} is not callable")
        if not isinstance(self.arch, dict):
            raise ValueError(f"arch: {self.arch!r} must be a dict of hyperparameters")
        self.policy_options = tuple(self.policy_options)


def learned_model(name: str) -> LearnedModel:
    """The learned model registered as ``name``; ValueError naming what is installed otherwise."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"model: {name!r} must be the name of a learned model")
    try:
        model = plugins.registry().create("learned", name)
    except ValueError as exc:
        raise ValueError(f"model: {exc}") from None
    if not isinstance(model, LearnedModel):
        raise ValueError(
            f"model: learned {name!r} registered {type(model).__name__}, not a LearnedModel"
        )
    model.name = name
    return model


def learned_names() -> list[str]:
    """The names of the installed learned models, sorted."""
    return sorted(plugins.registry().entries["learned"])


def check_architecture(
    name: str,
    arch: Mapping[str, Any],
    ints: Mapping[str, tuple[int, int]],
    floats: Mapping[str, tuple[float, float]] | None = None,
) -> None:
    """ValueError naming the first hyperparameter that is not a number in its range.

    Hyperparameters come from checkpoint files and ``config.json``: a network checks every
    size before it allocates anything, so that a file asking for an absurd width is refused
    instead of allocating it.

    Args:
        name: the model's name, for the message.
        arch: the hyperparameters.
        ints: integer hyperparameters: name -> (lowest, highest) allowed.
        floats: real hyperparameters: name -> (low, highest): ``low < value <= highest``.
    """
    for key, (low, high) in ints.items():
        value = arch[key]
        if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
            raise ValueError(
                f"{name} architecture: {key} = {value!r} must be an integer from {low} to {high}"
            )
    for key, (low_f, high_f) in (floats or {}).items():
        value = arch[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or not math.isfinite(value)
            or not low_f < value <= high_f
        ):
            raise ValueError(
                f"{name} architecture: {key} = {value!r} must be a number > {low_f:g} "
                f"and <= {high_f:g}"
            )
