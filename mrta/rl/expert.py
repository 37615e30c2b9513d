"""Warm start from the expert (``--init-from-expert``): fit a network on BiG-MRTA's states.

:func:`collect_expert_states` plays BiG-MRTA (``Allocator("bigmrta")``, the expert incentive
matched by the hungarian matcher) on generated scenarios and records, at every decision that
has a choice, the training env's observation, the expert's action, its weight matrix
(``Allocator("bigmrta").weights(state)``) and the return that followed (the completion still to
come). :func:`warm_start` then fits, on the first episodes (the last ones are held out):

* CapAM: the expert's choices (cross-entropy, i.e. behaviour cloning);
* BiG-CAM: the expert's weights and its matching: the log of the deterministic weight the
  matcher will see (the LogNormal mean ``mu + sigma^2 / 2``) regressed on
  ``log max(w_expert, floor)`` over the feasible edges, plus a structured hinge loss that makes
  the expert's matching win under the learned weights (:func:`matching_hinge`: the regression
  alone is ~3 % accurate yet flips many close decisions), and ``log sigma`` pulled towards
  ``log std_target`` so PPO starts from the expert with a set amount of exploration;
* both: the value head on the expert's returns (PPO's critic starts calibrated).

The report gives the agreement with the expert's decisions on the held-out states (CapAM: the
argmax action; BiG-CAM: the deciding robot's match under the learned mean weights, through the
same hungarian matcher): ``agreement`` counts an action that is one of the expert's optimal
choices (robots alike make ties common, see :func:`expert_optimal`), ``agreement_exact`` the
expert's own action, ``agreement_random`` the agreement of a uniformly random feasible task.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import nn

from mrta import plugins
from mrta.allocator import Allocator
from mrta.interfaces import DEPOT
from mrta.nn import bigcam as bigcam_net
from mrta.nn.inputs import ModelInputs, from_observation
from mrta.rl.envs import TrainingEnv

#: Expert weights below this are regressed as this (log 0 is -inf), weight units.
WEIGHT_FLOOR = 1e-2


@dataclass
class ExpertData:
    """Decision states of expert episodes (arrays stacked over states)."""

    observations: dict[str, np.ndarray]  # each (N, ...) as TrainingEnv returns them
    actions: np.ndarray  # (N,) int: the expert's action
    weights: np.ndarray  # (N, R, T) float32: the expert's weights
    returns: np.ndarray  # (N,) float32: reward still to come in the episode
    episode: np.ndarray  # (N,) int: episode index
    matching: np.ndarray  # (N, R) int: the expert's matching (task column, -1 unmatched)

    def __len__(self) -> int:
        return int(self.actions.size)

    def subset(self, index: np.ndarray) -> ExpertData:
        return ExpertData(
            {k: v[index] for k, v in self.observations.items()},
            self.actions[index],
            self.weights[index],
            self.returns[index],
            self.episode[index],
            self.matching[index],
        )

    def inputs(self, index: np.ndarray | slice | None = None) -> ModelInputs:
        index = slice(None) if index is None else index
        return from_observation(
            {k: torch.from_numpy(np.asarray(v[index])) for k, v in self.observations.items()}
        )


def collect_expert_states(
    n_tasks: int = 50,
    n_robots: int = 6,
    episodes: int = 100,
    seed: int = 0,
    generator: dict[str, Any] | None = None,
) -> ExpertData:
    """Play ``episodes`` BiG-MRTA episodes on generated scenarios (seeded) and record them."""
    if episodes < 2:
        raise ValueError(f"episodes: {episodes} must be >= 2 (one is held out)")
    env = TrainingEnv(n_tasks, n_robots, action="task", generator=generator)
    expert = Allocator("bigmrta", check=False)
    obs_list: list[dict[str, np.ndarray]] = []
    actions, weights, returns, episode, matching = [], [], [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed + ep)
        rewards: list[float] = []
        terminated = env.state.robot < 0
        while not terminated:
            state = env.state
            w = expert.weights(state)
            action = expert.decide(state, state.robot)
            obs_list.append(obs)
            actions.append(action)
            weights.append(w.astype(np.float32))
            matching.append(expert.matcher.match(w))
            episode.append(ep)
            obs, reward, terminated, _, _ = env.step(action)
            rewards.append(reward)
        returns.extend(np.cumsum(rewards[::-1])[::-1].tolist())
    stacked = {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}
    return ExpertData(
        stacked,
        np.asarray(actions, np.int64),
        np.stack(weights),
        np.asarray(returns, np.float32),
        np.asarray(episode, np.int64),
        np.stack(matching).astype(np.int64),
    )


def matching_hinge(
    weights: torch.Tensor, data: ExpertData, index: np.ndarray, matcher: Any, margin: float
) -> torch.Tensor:
    """Structured hinge loss of the learned weights against the expert's matching.

    For each state: ``max_M [W(M) + margin [M gives the decider another task]] - W(M*)``
    with ``M*`` the expert's matching, the max found by the hungarian matcher on the
    margin-augmented weights. It is 0 only when the expert's matching wins (by the margin
    against any matching that changes the decider's task), so it trains the decisions.
    """
    total = weights.new_zeros(())
    w_np = weights.detach().double().numpy()
    for j, k in enumerate(index):
        robot = int(data.observations["robot"][k])
        expert = data.matching[k]
        augmented = w_np[j].copy()
        edges = augmented[robot] > 0
        augmented[robot, edges] += margin
        action = int(data.actions[k])
        if action != DEPOT and edges[action - 1]:
            augmented[robot, action - 1] -= margin
        found = matcher.match(augmented)
        rows = np.flatnonzero(found >= 0)
        value = weights[j][torch.from_numpy(rows), torch.from_numpy(found[rows])].sum()
        changed = found[robot] >= 0 and found[robot] + 1 != action
        rows_e = np.flatnonzero(expert >= 0)
        value_e = weights[j][torch.from_numpy(rows_e), torch.from_numpy(expert[rows_e])].sum()
        total = total + torch.clamp(value + margin * changed - value_e, min=0.0)
    return total / max(len(index), 1)


def _losses(
    net: nn.Module,
    x: ModelInputs,
    data: ExpertData,
    index: np.ndarray,
    std_target: float,
    hinge: float = 0.0,
    matcher: Any = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(imitation loss, value loss) of a batch."""
    returns = torch.from_numpy(data.returns[index])
    if net.kind == "capam":
        logp, value = net(x)
        target = torch.from_numpy(data.actions[index])
        imitation = -logp.gather(-1, target.unsqueeze(-1)).mean()
    else:
        mu, sigma, value = net(x)
        edges = bigcam_net.edge_mask(x)
        target = torch.log(torch.from_numpy(data.weights[index]).clamp_min(WEIGHT_FLOOR))
        fitted = bigcam_net.greedy_log_weights(mu, sigma, "mean")
        m = edges.float()
        count = m.sum().clamp_min(1.0)
        imitation = (((fitted - target) ** 2) * m).sum() / count
        imitation = imitation + (((torch.log(sigma) - np.log(std_target)) ** 2) * m).sum() / count
        if hinge > 0:
            imitation = imitation + matching_hinge(
                torch.exp(fitted) * m, data, index, matcher, hinge
            )
    return imitation, ((value - returns) ** 2).mean()


@torch.no_grad()
def predicted_actions(net: nn.Module, data: ExpertData, batch: int = 256) -> np.ndarray:
    """The network's deterministic action on every state of ``data``.

    CapAM: the most probable action; BiG-CAM: the deciding robot's match under the mean
    weights by the registered hungarian matcher (the depot when unmatched).
    """
    net.eval()
    matcher = plugins.create("matcher", "hungarian") if net.kind == "bigcam" else None
    out = np.empty(len(data), np.int64)
    for start in range(0, len(data), batch):
        index = np.arange(start, min(len(data), start + batch))
        x = data.inputs(index)
        if net.kind == "capam":
            logp, _ = net(x)
            out[index] = logp.argmax(-1).numpy()
            continue
        mu, sigma, _ = net(x)
        w = torch.exp(bigcam_net.greedy_log_weights(mu, sigma, "mean"))
        w = (w * bigcam_net.edge_mask(x)).double().numpy()
        for j, k in enumerate(index):
            task = int(matcher.match(w[j])[int(x.robot[j])])
            out[k] = DEPOT if task < 0 else task + 1
    return out


def _matching_value(matcher: Any, weights: np.ndarray) -> float:
    assignment = matcher.match(weights)
    rows = np.flatnonzero(assignment >= 0)
    return float(weights[rows, assignment[rows]].sum())


def expert_optimal(data: ExpertData, index: int, matcher: Any) -> np.ndarray:
    """(1 + T,) bool: the actions of the deciding robot that keep the expert's matching optimal.

    The expert's choice is one of several equally good ones whenever robots are alike (every
    robot at the depot at t = 0, for instance): an action is *expert-optimal* when the best
    matching of the expert's weights in which the decider takes it (the depot: no task) is as
    heavy as the unconstrained best matching (relative tolerance 1e-9).
    """
    w = data.weights[index].astype(np.float64)
    robot = int(data.observations["robot"][index])
    mask = data.observations["action_mask"][index].astype(bool)
    best = _matching_value(matcher, w)
    out = np.zeros(mask.size, dtype=bool)
    for action in np.flatnonzero(mask):
        forced = w.copy()
        forced[robot] = 0.0
        value = 0.0
        if action != DEPOT:
            value = w[robot, action - 1]
            forced[:, action - 1] = 0.0
        out[action] = value + _matching_value(matcher, forced) >= best - 1e-9 * max(1.0, best)
    return out


def agreement(actions: np.ndarray, data: ExpertData) -> dict[str, float]:
    """How often ``actions`` agree with the expert on the states of ``data``.

    ``agreement``: the action is expert-optimal (:func:`expert_optimal`); ``exact``: it is the
    expert's own action; ``random``: the expected ``agreement`` of a uniformly random feasible
    task (Feas-Rnd).
    """
    matcher = plugins.create("matcher", "hungarian")
    hit, chance = np.zeros(len(data)), np.zeros(len(data))
    for k in range(len(data)):
        optimal = expert_optimal(data, k, matcher)
        hit[k] = optimal[actions[k]]
        feasible = data.observations["action_mask"][k, 1:].astype(bool)
        chance[k] = optimal[1:][feasible].mean() if feasible.any() else optimal[0]
    return {
        "agreement": float(hit.mean()),
        "exact": float((actions == data.actions).mean()),
        "random": float(chance.mean()),
    }


def warm_start(
    net: nn.Module,
    data: ExpertData,
    *,
    epochs: int = 20,
    lr: float = 1e-3,
    batch_size: int = 64,
    holdout: float = 0.2,
    std_target: float = 0.25,
    value_coef: float = 0.5,
    hinge: float = 0.3,
    seed: int = 0,
    log: Any = None,
) -> dict[str, Any]:
    """Fit ``net`` (in place) on the expert's states; returns the report (JSON-ready).

    Args:
        net: a CapAMNet or BiGCAMNet.
        data: from :func:`collect_expert_states`.
        epochs, lr, batch_size: the Adam fit.
        holdout: fraction of the episodes held out for the agreement (the last ones).
        std_target: BiG-CAM's sigma after the warm start (log-space std of the weights).
        hinge: BiG-CAM's margin of :func:`matching_hinge` (weight units; 0: regression only).
        value_coef: weight of the value loss.
        seed: seeds the minibatch order.
        log: callable(str) for one line per epoch (None: quiet).
    """
    start_time = time.perf_counter()
    episodes = np.unique(data.episode)
    n_held = max(1, round(holdout * episodes.size))
    if n_held >= episodes.size:
        raise ValueError(f"holdout: {holdout} leaves no episode to fit on")
    held = np.isin(data.episode, episodes[-n_held:])
    fit_index, held_index = np.flatnonzero(~held), np.flatnonzero(held)
    optimizer = torch.optim.Adam(net.parameters(), lr=lr)
    matcher = plugins.create("matcher", "hungarian")
    rng = np.random.default_rng(seed)
    losses = []
    for epoch in range(epochs):
        net.train()
        order = rng.permutation(fit_index)
        total, count = 0.0, 0
        for s in range(0, order.size, batch_size):
            index = order[s : s + batch_size]
            imitation, value = _losses(
                net, data.inputs(index), data, index, std_target, hinge, matcher
            )
            loss = imitation + value_coef * value
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            optimizer.step()
            total += float(imitation.detach()) * index.size
            count += index.size
        losses.append(total / max(count, 1))
        if log is not None:
            log(f"warm start epoch {epoch + 1}/{epochs}: imitation loss {losses[-1]:.4f}")
    held_data = data.subset(held_index)
    scores = agreement(predicted_actions(net, held_data), held_data)
    net.eval()
    return {
        "states": len(data),
        "fit_states": int(fit_index.size),
        "heldout_states": int(held_index.size),
        "episodes": int(episodes.size),
        "heldout_episodes": n_held,
        "epochs": epochs,
        "lr": lr,
        "hinge": hinge,
        "std_target": std_target,
        "imitation_loss": losses[-1] if losses else None,
        "agreement": scores["agreement"],
        "agreement_exact": scores["exact"],
        "agreement_random": scores["random"],
        "seconds": time.perf_counter() - start_time,
    }
