"""The stable-baselines3 glue shared by the learned models: a policy that is one network.

:class:`NetworkPolicy` is an SB3 ``ActorCriticPolicy`` whose whole model is ``self.net``, built
from ``network_class(**arch)``: actor and critic share the network (the value head sits on its
pooled embeddings), and SB3's feature extractor and MLP are bypassed. A learned model's plugin
subclasses it and says how the network's outputs make a distribution over the env's actions,
in one of two ways:

* the batched way (CapAM's and BiG-CAM's, ``mrta_plugins.capam.learned``,
  ``mrta_plugins.bigcam.learned``): define ``_act(x, where, deterministic)`` -> (actions,
  values, log-probabilities), ``_score(x, where, actions)`` -> (values, log-probabilities,
  entropy) and ``_value(x)`` -> values on :class:`mrta.nn.inputs.ModelInputs`. The base class
  reads the observations (:func:`mrta.nn.inputs.from_observation`), splits a batch into chunks
  of similar sizes (a mix of 50- and 250-task states is not padded to 250), drops the masked
  tasks and robots of each chunk (:func:`mrta.nn.inputs.compact`; ``where`` maps compact
  slots back to the env's action layout), runs the network under ``torch.inference_mode`` when
  no gradient is wanted (collecting rollouts) and, with ``precision="bf16"``, under CPU
  autocast (bfloat16 matrix products: AMX / AVX-512 BF16 units);
* the plain way (a third party's, tests/test_learned_plugin.py): override ``forward(obs,
  deterministic)`` and ``evaluate_actions(obs, actions)`` as SB3's, and ``_evaluate(obs)``
  whose last output is the (B,) values.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy

from mrta.nn.inputs import (
    Compaction,
    ModelInputs,
    compact,
    from_observation,
    index_inputs,
    size_chunks,
)

#: The precisions of the network's matrix products while training.
PRECISIONS = ("fp32", "bf16")


def identity_compaction(x: ModelInputs) -> Compaction:
    """The :class:`Compaction` of an uncompacted batch (every slot where it is)."""
    b, t = x.task_mask.shape
    r = x.robot_mask.shape[1]
    device = x.task_mask.device
    tasks = torch.arange(t, device=device).expand(b, t)
    return Compaction(tasks, torch.arange(r, device=device).expand(b, r), t, r)


class NetworkPolicy(ActorCriticPolicy):
    """An ActorCriticPolicy whose whole model is ``self.net`` (built in ``_build``).

    Args:
        observation_space, action_space, lr_schedule: as SB3's.
        arch: the network's hyperparameters (``network_class(**arch)``).
        precision: ``"fp32"`` or ``"bf16"`` (CPU autocast of the matrix products; the weights,
            the optimizer and every distribution stay float32).
        compact: drop masked tasks and robots before the network (the same function, cheaper).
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
        precision: str = "fp32",
        compact: bool = True,
        **kwargs: Any,
    ) -> None:
        if precision not in PRECISIONS:
            raise ValueError(f"precision: {precision!r} must be one of {', '.join(PRECISIONS)}")
        self.arch = dict(arch or {})
        self.precision = precision
        self.compact = bool(compact)
        kwargs["ortho_init"] = False
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build(self, lr_schedule: Any) -> None:
        self.net = self.network_class(**self.arch)
        optimizer: Callable[..., torch.optim.Optimizer] = self.optimizer_class
        self.optimizer = optimizer(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(arch=self.arch, precision=self.precision, compact=self.compact)
        return data

    # ---- the batched way -------------------------------------------------------------------
    def _act(
        self, x: ModelInputs, where: Compaction, deterministic: bool
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(actions in the env's layout, (B,) values, (B,) log-probabilities)."""
        raise NotImplementedError(f"{type(self).__name__}: define _act or forward")

    def _score(
        self, x: ModelInputs, where: Compaction, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """((B,) values, (B,) log-probabilities, (B,) entropies) of ``actions`` (env layout)."""
        raise NotImplementedError(f"{type(self).__name__}: define _score or evaluate_actions")

    def _value(self, x: ModelInputs) -> torch.Tensor:
        """(B,) values."""
        raise NotImplementedError(f"{type(self).__name__}: define _value or _evaluate")

    def _batched(self) -> bool:
        return type(self)._act is not NetworkPolicy._act

    @contextlib.contextmanager
    def _mode(self) -> Iterator[None]:
        """Inference mode without gradients (rollouts), autocast with ``precision="bf16"``."""
        with contextlib.ExitStack() as stack:
            if not torch.is_grad_enabled():
                stack.enter_context(torch.inference_mode())
            if self.precision == "bf16":
                stack.enter_context(torch.autocast(self.device.type, dtype=torch.bfloat16))
            yield

    def _chunks(self, x: ModelInputs) -> list[torch.Tensor] | None:
        """Row chunks of similar live-task counts (None: the batch is one chunk)."""
        if not self.compact or x.task_mask.shape[0] < 2:
            return None
        chunks = size_chunks(x.task_mask.sum(1))
        return None if len(chunks) == 1 else chunks

    def _prepare(self, x: ModelInputs) -> tuple[ModelInputs, Compaction]:
        if not self.compact:
            return x, identity_compaction(x)
        # bf16: widths rounded up to multiples of 8, so that oneDNN builds few kernels.
        return compact(x, 8 if self.precision == "bf16" else 1)

    def _map(self, x: ModelInputs, fn: Callable[..., tuple], *per_row: torch.Tensor) -> tuple:
        """``fn(x_chunk, where, *rows_chunk)`` over the size chunks, outputs back in order."""
        chunks = self._chunks(x)
        if chunks is None:
            xc, where = self._prepare(x)
            return fn(xc, where, *per_row)
        parts = []
        for index in chunks:
            xc, where = self._prepare(index_inputs(x, index))
            parts.append(fn(xc, where, *(t[index] for t in per_row)))
        order = torch.cat(chunks)
        out: list[torch.Tensor | None] = []
        for k, first in enumerate(parts[0]):
            if first is None:
                out.append(None)
                continue
            pieces = [p[k] for p in parts]
            if pieces[0].dim() > 1 and len({p.shape[1:] for p in pieces}) > 1:
                raise ValueError("chunked outputs must have the env's fixed layout")
            merged = torch.empty(
                (x.task_mask.shape[0], *pieces[0].shape[1:]),
                dtype=pieces[0].dtype,
                device=pieces[0].device,
            )
            merged[order] = torch.cat(pieces)
            out.append(merged)
        return tuple(out)

    def forward(
        self, obs: Any, deterministic: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if not self._batched():
            raise NotImplementedError(f"{type(self).__name__}: define _act or forward")
        x = from_observation(obs)
        with self._mode():
            actions, values, logp = self._map(
                x, lambda xc, where: self._act(xc, where, deterministic)
            )
        return actions, values.float().unsqueeze(-1), logp.float()

    def evaluate_actions(
        self, obs: Any, actions: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        if not self._batched():
            raise NotImplementedError(f"{type(self).__name__}: define _score or evaluate_actions")
        x = from_observation(obs)
        actions = actions.reshape(actions.shape[0], -1)
        with self._mode():
            values, logp, entropy = self._map(x, self._score, actions)
        return values.float().unsqueeze(-1), logp.float(), entropy

    def state_sizes(self, obs: Any) -> torch.Tensor | None:
        """(B,) the live tasks of each state (the micro-batches' sort key), None for a policy
        of the plain way."""
        if not self._batched():
            return None
        with torch.no_grad():
            return from_observation(obs).task_mask.sum(1)

    # ---- the plain way ---------------------------------------------------------------------
    def _evaluate(self, obs: Any) -> tuple[torch.Tensor, ...]:
        """The network's outputs on ``obs``, the (B,) values last."""
        raise NotImplementedError(f"{type(self).__name__}: define _evaluate")

    def predict_values(self, obs: Any) -> torch.Tensor:
        if type(self)._value is NetworkPolicy._value:
            return self._evaluate(obs)[-1].unsqueeze(-1)
        x = from_observation(obs)
        with self._mode():
            (values,) = self._map(x, lambda xc, where: (self._value(xc),))
        return values.float().unsqueeze(-1)

    def get_distribution(self, obs: Any) -> Any:
        raise NotImplementedError(f"{type(self).__name__}: use forward / evaluate_actions")

    def _predict(self, observation: Any, deterministic: bool = False) -> torch.Tensor:
        return self.forward(observation, deterministic)[0]
