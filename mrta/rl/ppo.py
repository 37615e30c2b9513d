"""PPO (stable-baselines3) with micro-batched gradient accumulation.

The paper's minibatch of 10 000 decision states does not fit in memory in one backward pass of
the graph networks on a CPU machine. :class:`MicroBatchPPO` computes the very same clipped PPO
loss of a minibatch, but in chunks of ``micro_batch_size`` states whose gradients add up to the
minibatch's (each chunk's loss is its share of the minibatch mean; the advantage normalisation
uses the whole minibatch). Everything else is SB3's PPO, unchanged.

The states of a minibatch are put in order of size (their live tasks, when the policy says:
``NetworkPolicy.state_sizes``) before they are cut into micro-batches, so that each
micro-batch holds states of similar sizes and the compacted network
(:func:`mrta.nn.inputs.compact`) pads little: on a mix of 50- and 250-task scenarios a
micro-batch is not padded to 250 tasks. The minibatch's gradient is a sum over its states, so
the order changes it only by rounding.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import explained_variance


def _chunk(data: Any, start: int, stop: int) -> Any:
    if isinstance(data, dict):
        return {k: v[start:stop] for k, v in data.items()}
    return data[start:stop]


def _reorder(data: Any, order: torch.Tensor) -> Any:
    """A rollout-buffer sample (a NamedTuple of tensors / dicts of tensors) in ``order``."""
    fields = []
    for value in data:
        if isinstance(value, dict):
            fields.append({k: v[order] for k, v in value.items()})
        else:
            fields.append(value[order])
    return type(data)(*fields)


class MicroBatchPPO(PPO):
    """SB3 PPO whose minibatch gradient is accumulated over micro-batches.

    Args:
        micro_batch_size: states per backward pass (None: the whole minibatch at once).
        *args, **kwargs: those of ``stable_baselines3.PPO``.
    """

    def __init__(self, *args: Any, micro_batch_size: int | None = None, **kwargs: Any) -> None:
        if micro_batch_size is not None and micro_batch_size < 1:
            raise ValueError(f"micro_batch_size: {micro_batch_size} must be >= 1")
        self.micro_batch_size = micro_batch_size
        #: Called as ``hook(epoch, minibatch)`` after every optimiser step (progress display).
        self.update_hook: Any = None
        super().__init__(*args, **kwargs)

    def train(self) -> None:
        """One PPO update on the rollout buffer (SB3's algorithm, micro-batched)."""
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        # SB3 turns both into schedules in _setup_model.
        clip_range = cast(Schedule, self.clip_range)(self._current_progress_remaining)
        clip_range_vf = (
            cast(Schedule, self.clip_range_vf)(self._current_progress_remaining)
            if self.clip_range_vf is not None
            else None
        )
        entropy_losses, pg_losses, value_losses, clip_fractions = [], [], [], []
        approx_kl_divs: list[float] = []
        loss_value = 0.0
        continue_training = True
        for epoch in range(self.n_epochs):
            approx_kl_divs = []
            for data in self.rollout_buffer.get(self.batch_size):
                sizes = getattr(self.policy, "state_sizes", None)
                key = sizes(data.observations) if sizes is not None else None
                if key is not None and self.micro_batch_size is not None:
                    data = _reorder(data, torch.argsort(key, stable=True))
                n = len(data.advantages)
                advantages = data.advantages
                if self.normalize_advantage and n > 1:
                    advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
                step = self.micro_batch_size or n
                self.policy.optimizer.zero_grad()
                sums = {"pg": 0.0, "vf": 0.0, "ent": 0.0, "clip": 0.0, "kl": 0.0, "loss": 0.0}
                for start in range(0, n, step):
                    stop = min(n, start + step)
                    actions = _chunk(data.actions, start, stop)
                    if isinstance(self.action_space, spaces.Discrete):
                        actions = actions.long().flatten()
                    values, log_prob, entropy = self.policy.evaluate_actions(
                        _chunk(data.observations, start, stop), actions
                    )
                    values = values.flatten()
                    adv = advantages[start:stop]
                    old_log_prob = data.old_log_prob[start:stop]
                    ratio = torch.exp(log_prob - old_log_prob)
                    surrogate = torch.min(
                        adv * ratio, adv * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)
                    )
                    policy_loss = -surrogate.sum() / n
                    if clip_range_vf is None:
                        values_pred = values
                    else:
                        old = data.old_values[start:stop]
                        values_pred = old + torch.clamp(values - old, -clip_range_vf, clip_range_vf)
                    value_loss = ((data.returns[start:stop] - values_pred) ** 2).sum() / n
                    entropy_loss = (log_prob.sum() if entropy is None else -entropy.sum()) / n
                    loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                    loss.backward()
                    with torch.no_grad():
                        log_ratio = log_prob - old_log_prob
                        sums["kl"] += float(((torch.exp(log_ratio) - 1) - log_ratio).sum())
                        sums["clip"] += float((torch.abs(ratio - 1) > clip_range).float().sum())
                    sums["pg"] += policy_loss.item()
                    sums["vf"] += value_loss.item()
                    sums["ent"] += entropy_loss.item()
                    sums["loss"] += loss.item()
                pg_losses.append(sums["pg"])
                value_losses.append(sums["vf"])
                entropy_losses.append(sums["ent"])
                clip_fractions.append(sums["clip"] / n)
                approx_kl = sums["kl"] / n
                approx_kl_divs.append(approx_kl)
                loss_value = sums["loss"]
                if self.target_kl is not None and approx_kl > 1.5 * self.target_kl:
                    continue_training = False
                    if self.verbose >= 1:
                        print(
                            f"Early stopping at step {epoch} due to reaching max kl: "
                            f"{approx_kl:.2f}"
                        )
                    self.policy.optimizer.zero_grad()
                    break
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
                if self.update_hook is not None:
                    self.update_hook(epoch, len(pg_losses))
            self._n_updates += 1
            if not continue_training:
                break
        explained_var = explained_variance(
            self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten()
        )
        record = self.logger.record
        record("train/entropy_loss", float(np.mean(entropy_losses)) if entropy_losses else 0.0)
        record("train/policy_gradient_loss", float(np.mean(pg_losses)) if pg_losses else 0.0)
        record("train/value_loss", float(np.mean(value_losses)) if value_losses else 0.0)
        record("train/approx_kl", float(np.mean(approx_kl_divs)) if approx_kl_divs else 0.0)
        record("train/clip_fraction", float(np.mean(clip_fractions)) if clip_fractions else 0.0)
        record("train/loss", loss_value)
        record("train/explained_variance", float(explained_var))
        record("train/n_updates", self._n_updates, exclude="tensorboard")
        record("train/clip_range", clip_range)
