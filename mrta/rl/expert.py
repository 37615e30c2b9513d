"""Warm start from the expert (``--init-from-expert``): fit a network on BiG-MRTA's states.

:func:`collect_expert_states` plays BiG-MRTA (``Allocator("bigmrta")``, the expert incentive
matched by the hungarian matcher) on generated scenarios and records, at every decision that
has a choice, the training env's observation, the expert's action, its weight matrix
(``Allocator("bigmrta").weights(state)``) and the return that followed (the completion still to
come). :func:`warm_start` then fits, on the first episodes (the last ones are held out), the
learned model's own imitation loss (``LearnedModel.imitation``, on an :class:`ExpertBatch`) and
the value head on the expert's returns (PPO's critic starts calibrated). The building blocks
of those losses are here:

* :func:`decision_loss`: cross-entropy on the expert's choices (behaviour cloning; CapAM's),
  or on a learned teacher's whole action distribution where the states record it
  (``soft=True``: distillation with soft targets);
* :func:`expert_log_weights`: ``log max(w_expert, WEIGHT_FLOOR)``, the regression target of a
  model that outputs weights (BiG-CAM's, with its ``std_target``);
* :func:`matching_hinge`: a structured hinge loss that makes the expert's matching win under
  the learned weights (a regression alone is ~3 % accurate yet flips many close decisions).

The report gives the agreement with the expert's decisions on the held-out states (``"task"``
models: the argmax of ``LearnedModel.greedy``; ``"bigraph"`` models: the deciding robot's match
under its weights, through the same hungarian matcher): ``agreement`` counts an action that is
one of the expert's optimal choices (robots alike make ties common, see
:func:`expert_optimal`), ``agreement_exact`` the expert's own action, ``agreement_random`` the
agreement of a uniformly random feasible task.

States are stored at their own scenario's size (a mix of 50- and 250-task scenarios is not
padded to 250 in memory) and padded per minibatch; the fit draws minibatches of similar sizes
(shuffled, then sorted by size within blocks of 32 minibatches, in shuffled order).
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
from mrta.interfaces import DEPOT, Matcher
from mrta.nn.inputs import ModelInputs, from_observation, inputs_to
from mrta.progress import progress as progress_report
from mrta.rl.envs import TrainingEnv
from mrta.rl.learned import LearnedModel, learned_model

#: Expert weights below this are regressed as this (log 0 is -inf), weight units.
WEIGHT_FLOOR = 1e-2


def _trim(obs: dict[str, np.ndarray], n_tasks: int, n_robots: int) -> dict[str, np.ndarray]:
    """One training observation cut to its scenario's size (no padding), copied."""
    out = {}
    for key, value in obs.items():
        if key in ("task_features", "task_mask"):
            value = value[:n_tasks]
        elif key in ("robot_features", "robot_mask"):
            value = value[:n_robots]
        elif key == "bigraph_mask":
            value = value[:n_robots, :n_tasks]
        elif key == "action_mask":
            value = value[: 1 + n_tasks]
        out[key] = np.array(value)
    return out


def _pad_stack(arrays: list[np.ndarray]) -> np.ndarray:
    """Stack arrays of one rank, zero-padded to the largest along every axis."""
    if not arrays:
        raise ValueError("no states to stack")
    shape = tuple(max(a.shape[k] for a in arrays) for k in range(arrays[0].ndim))
    out = np.zeros((len(arrays), *shape), dtype=arrays[0].dtype)
    for j, a in enumerate(arrays):
        where: tuple[int | slice, ...] = (j, *(slice(0, n) for n in a.shape))
        out[where] = a
    return out


@dataclass
class ExpertData:
    """Decision states of expert episodes, each at its own scenario's size.

    Attributes:
        observations: per state, the training env's observation cut to its scenario's size.
        actions: (N,) int: the expert's action.
        weights: per state, (n_robots, n_tasks) float32: the expert's weights.
        returns: (N,) float32: reward still to come in the episode.
        episode: (N,) int: episode index.
        matching: per state, (n_robots,) int: the expert's matching (task column, -1 none).
        teacher: the teacher that played instead of BiG-MRTA (its repr), None for BiG-MRTA:
            :func:`agreement` then scores the teacher's own actions.
        targets: per state, (1 + n_tasks,) float32: the teacher's probability of every action
            (0 where infeasible), recorded with ``soft=True``; None: the actions alone.
    """

    observations: list[dict[str, np.ndarray]]
    actions: np.ndarray
    weights: list[np.ndarray]
    returns: np.ndarray
    episode: np.ndarray
    matching: list[np.ndarray]
    teacher: str | None = None
    targets: list[np.ndarray] | None = None

    def __len__(self) -> int:
        return int(self.actions.size)

    def subset(self, index: np.ndarray) -> ExpertData:
        return ExpertData(
            [self.observations[int(k)] for k in index],
            self.actions[index],
            [self.weights[int(k)] for k in index],
            self.returns[index],
            self.episode[index],
            [self.matching[int(k)] for k in index],
            self.teacher,
            None if self.targets is None else [self.targets[int(k)] for k in index],
        )

    def sizes(self) -> np.ndarray:
        """(N,) the robot-task pairs of every state (its cost in a network)."""
        return np.array([w.size for w in self.weights], dtype=np.int64)

    def stacked(self, index: np.ndarray | slice | None = None) -> dict[str, np.ndarray]:
        """The observations of ``index`` stacked, padded to the largest of them."""
        if index is None or isinstance(index, slice):
            rows: Any = range(len(self))[index if index is not None else slice(None)]
        else:
            rows = np.asarray(index).reshape(-1)
        picked = [self.observations[int(k)] for k in rows]
        return {key: _pad_stack([o[key] for o in picked]) for key in picked[0]}

    def inputs(self, index: np.ndarray | slice | None = None) -> ModelInputs:
        return from_observation({k: torch.from_numpy(v) for k, v in self.stacked(index).items()})

    def weight_batch(self, index: np.ndarray) -> np.ndarray:
        """(B, R, T) float32: the expert's weights of ``index``, zero-padded as :meth:`inputs`."""
        return _pad_stack([self.weights[int(k)] for k in index])

    def target_batch(self, index: np.ndarray) -> np.ndarray | None:
        """(B, 1 + T) float32: the teacher's action probabilities of ``index``, zero-padded as
        :meth:`inputs`; None without soft targets."""
        if self.targets is None:
            return None
        return _pad_stack([self.targets[int(k)] for k in index])


@dataclass
class ExpertBatch:
    """A minibatch of expert states: what a learned model's warm-start loss fits.

    Attributes:
        inputs: the states as model inputs (B = the minibatch).
        data: all the expert's states; ``index`` the minibatch's rows of it.
        matcher: the registered hungarian matcher (for structured losses).
        std_target: the log-space std a stochastic-weight model should start PPO with.
        hinge: the margin of :func:`matching_hinge`, weight units (0: no hinge).
    """

    inputs: ModelInputs
    data: ExpertData
    index: np.ndarray
    matcher: Matcher
    std_target: float = 0.25
    hinge: float = 0.0

    @property
    def device(self) -> torch.device:
        """Where the inputs are (the network's device): every target is put there too."""
        return self.inputs.task_features.device

    @property
    def actions(self) -> torch.Tensor:
        """(B,) int64: the expert's actions."""
        return torch.from_numpy(self.data.actions[self.index]).to(self.device)

    @property
    def weights(self) -> torch.Tensor:
        """(B, R, T) float32: the expert's weights (padded as ``inputs``)."""
        return torch.from_numpy(self.data.weight_batch(self.index)).to(self.device)

    @property
    def targets(self) -> torch.Tensor | None:
        """(B, 1 + T) float32: the teacher's action probabilities, or None (actions only)."""
        found = self.data.target_batch(self.index)
        return None if found is None else torch.from_numpy(found).to(self.device)

    @property
    def returns(self) -> torch.Tensor:
        """(B,) float32: the reward still to come after each state."""
        return torch.from_numpy(self.data.returns[self.index]).to(self.device)


def decision_loss(logp: torch.Tensor, batch: ExpertBatch) -> torch.Tensor:
    """Cross-entropy of the expert's actions under (B, 1 + N_T) log-probabilities; with soft
    targets (:attr:`ExpertData.targets`), of the teacher's whole action distribution
    (``-sum_a p_teacher(a) log p(a)``, the KL to the teacher up to its entropy)."""
    targets = batch.targets
    if targets is None:
        return -logp.gather(-1, batch.actions.unsqueeze(-1)).mean()
    targets = targets.to(logp.dtype)
    taken = torch.where(targets > 0, logp, torch.zeros_like(logp))
    return -(targets * taken).sum(-1).mean()


def expert_log_weights(batch: ExpertBatch) -> torch.Tensor:
    """(B, R, T) ``log max(w_expert, WEIGHT_FLOOR)``: a regression target for weights."""
    return torch.log(batch.weights.clamp_min(WEIGHT_FLOOR))


def collect_expert_states(
    n_tasks: int = 50,
    n_robots: int = 6,
    episodes: int = 100,
    seed: int = 0,
    generator: dict[str, Any] | None = None,
    *,
    observation: str = "v0",
    mix: Any = None,
    teacher: Allocator | None = None,
    units: str = "paper",
    soft: bool = False,
    player: Allocator | None = None,
    progress: bool = False,
) -> ExpertData:
    """Play ``episodes`` BiG-MRTA episodes on generated scenarios (seeded) and record them.

    ``observation``: the training observation recorded (docs/env.md); ``mix``: draw the
    scenarios from this :class:`mrta.rl.mix.ScenarioMix` instead of the size and generator;
    ``units``: ``"scenario"`` records v0 observations mapped into the paper's scales, as a run
    with ``--units scenario`` trains on them (:class:`mrta.rl.envs.TrainingEnv`).

    ``teacher``: play and record this allocator's decisions instead (e.g.
    ``Allocator("rollout")``, reset at every episode with a generator seeded by the episode's
    seed): its actions and the returns of its episodes. The weights stay BiG-MRTA's (the
    regression target of a bigraph model) and the matching is BiG-MRTA's heaviest one in
    which the decider takes the teacher's action (:func:`forced_matching`; BiG-MRTA's own
    where the two agree), the target of :func:`matching_hinge`.

    ``soft``: also record the teacher's probability of every action
    (:attr:`ExpertData.targets`, from its policy's ``log_probs(state, robot)``: a learned
    teacher such as ``Allocator("capam")``), which :func:`decision_loss` then fits.

    ``player``: this allocator plays the episodes instead (reset at every episode, as the
    teacher) while the teacher (or BiG-MRTA) only labels the states it visits: the states,
    returns and episodes are the player's, the actions, targets, weights and matchings the
    teacher's. With the student as the player this is one round of DAgger (Ross et al.,
    2011): the student is fitted on the states its own decisions lead to, where a student
    fitted on the teacher's states alone goes astray.

    ``progress``: report the episodes played on stderr (a bar on a terminal, plain lines in
    a log; :func:`mrta.progress.progress`).
    """
    if episodes < 2:
        raise ValueError(f"episodes: {episodes} must be >= 2 (one is held out)")
    log_probs = getattr(getattr(teacher, "policy", None), "log_probs", None)
    if soft and log_probs is None:
        raise ValueError(
            f"soft: soft targets need a teacher whose policy gives log-probabilities (a "
            f"learned one, e.g. capam); {'BiG-MRTA' if teacher is None else repr(teacher)} "
            "gives none"
        )
    env = TrainingEnv(
        n_tasks,
        n_robots,
        action="task",
        generator=generator,
        observation=observation,
        mix=mix,
        units=units,
    )
    expert = Allocator("bigmrta", check=False)
    expert_matcher = expert.matcher
    if expert_matcher is None:
        raise ValueError("expert: Allocator('bigmrta') has no matcher")
    labeller = expert if teacher is None else teacher
    obs_list: list[dict[str, np.ndarray]] = []
    actions, returns, episode = [], [], []
    weights: list[np.ndarray] = []
    matching: list[np.ndarray] = []
    targets: list[np.ndarray] = []
    for ep in progress_report(
        range(episodes), desc="warm start", unit="episode", disable=not progress
    ):
        obs, _ = env.reset(seed=seed + ep)
        if teacher is not None:
            teacher.reset(env.state.scenario, np.random.default_rng(seed + ep))
        if player is not None:
            player.reset(env.state.scenario, np.random.default_rng([seed + ep, 1]))
        rewards: list[float] = []
        terminated = env.state.robot < 0
        while not terminated:
            state = env.state
            w = expert.weights(state)
            action = labeller.decide(state, state.robot)
            played = action if player is None else player.decide(state, state.robot)
            if soft and log_probs is not None:
                targets.append(np.exp(log_probs(state, state.robot)).astype(np.float32))
            obs_list.append(_trim(obs, state.n_tasks, state.n_robots))
            actions.append(action)
            weights.append(w.astype(np.float32))
            found = np.asarray(expert_matcher.match(w), dtype=np.int64)
            if teacher is not None and found[state.robot] + 1 != action:
                found = forced_matching(expert_matcher, w, state.robot, action)
            matching.append(found)
            episode.append(ep)
            obs, reward, terminated, _, _ = env.step(played)
            rewards.append(reward)
        returns.extend(np.cumsum(rewards[::-1])[::-1].tolist())
    return ExpertData(
        obs_list,
        np.asarray(actions, np.int64),
        weights,
        np.asarray(returns, np.float32),
        np.asarray(episode, np.int64),
        matching,
        None if teacher is None else repr(teacher),
        targets if soft else None,
    )


def forced_matching(matcher: Any, weights: np.ndarray, robot: int, action: int) -> np.ndarray:
    """(R,) int: the heaviest matching of ``weights`` (positive edges) in which ``robot``
    takes ``action`` (0: the depot, no task; else task ``action - 1``): the others matched
    without that robot's row and that task's column (-1: unmatched)."""
    rest = np.array(weights, dtype=np.float64)
    rest[robot] = 0.0
    if action != DEPOT:
        rest[:, action - 1] = 0.0
    found = np.asarray(matcher.match(rest), dtype=np.int64)
    found[robot] = action - 1 if action != DEPOT else -1
    return found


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
    w_np = weights.detach().double().cpu().numpy()
    for j, k in enumerate(index):
        robot = int(data.observations[k]["robot"])
        expert = data.matching[k]
        augmented = w_np[j].copy()
        edges = augmented[robot] > 0
        augmented[robot, edges] += margin
        action = int(data.actions[k])
        if action != DEPOT and edges[action - 1]:
            augmented[robot, action - 1] -= margin
        found = matcher.match(augmented)
        rows = np.flatnonzero(found >= 0)
        value = weights[j][_on(rows, weights), _on(found[rows], weights)].sum()
        changed = found[robot] >= 0 and found[robot] + 1 != action
        rows_e = np.flatnonzero(expert >= 0)
        value_e = weights[j][_on(rows_e, weights), _on(expert[rows_e], weights)].sum()
        total = total + torch.clamp(value + margin * changed - value_e, min=0.0)
    return total / max(len(index), 1)


def _on(index: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    """An index array as a tensor on ``like``'s device."""
    return torch.from_numpy(index).to(like.device)


@torch.no_grad()
def predicted_actions(
    net: nn.Module, data: ExpertData, model: LearnedModel, batch: int = 256
) -> np.ndarray:
    """The network's deterministic action on every state of ``data``.

    ``"task"`` models: the argmax of ``model.greedy``; ``"bigraph"`` models: the deciding
    robot's match under ``model.greedy``'s weights by the registered hungarian matcher (the
    depot when unmatched).
    """
    if model.greedy is None:
        raise ValueError(f"model {model.name!r}: its LearnedModel gives no greedy output")
    net.eval()
    matcher = plugins.create("matcher", "hungarian") if model.action == "bigraph" else None
    out = np.empty(len(data), np.int64)
    device = _device_of(net)
    for start in range(0, len(data), batch):
        index = np.arange(start, min(len(data), start + batch))
        x = inputs_to(data.inputs(index), device)
        if matcher is None:
            out[index] = model.greedy(net, x).argmax(-1).cpu().numpy()
            continue
        w = model.greedy(net, x).double().cpu().numpy()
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
    robot = int(data.observations[index]["robot"])
    mask = data.observations[index]["action_mask"].astype(bool)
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

    States of a teacher (``data.teacher``): ``agreement`` is ``exact``, the teacher's own
    action (BiG-MRTA's optimal ones do not say what the teacher would do, and finding them
    takes a matching per feasible action: minutes at 500 tasks), and ``random`` the chance that
    a uniformly random feasible task is the teacher's.
    """
    exact = float((actions == data.actions).mean())
    if data.teacher is not None:
        odds = np.zeros(len(data))
        for k, (obs, action) in enumerate(zip(data.observations, data.actions, strict=True)):
            feasible = obs["action_mask"][1:].astype(bool)
            if not feasible.any():  # a random choice has only the depot
                odds[k] = float(action == DEPOT)
            elif action != DEPOT and feasible[action - 1]:
                odds[k] = 1.0 / feasible.sum()
        return {"agreement": exact, "exact": exact, "random": float(odds.mean())}
    matcher = plugins.create("matcher", "hungarian")
    hit, chance = np.zeros(len(data)), np.zeros(len(data))
    for k in range(len(data)):
        optimal = expert_optimal(data, k, matcher)
        hit[k] = optimal[actions[k]]
        feasible = data.observations[k]["action_mask"][1:].astype(bool)
        chance[k] = optimal[1:][feasible].mean() if feasible.any() else optimal[0]
    return {
        "agreement": float(hit.mean()),
        "exact": exact,
        "random": float(chance.mean()),
    }


def _device_of(net: nn.Module) -> torch.device:
    """Where ``net``'s weights are (the CPU for a network without any)."""
    return next((p.device for p in net.parameters()), torch.device("cpu"))


def _size_batches(
    rng: np.random.Generator, index: np.ndarray, sizes: np.ndarray, batch_size: int
) -> list[np.ndarray]:
    """Minibatches of ``index`` in random order, each of states of similar sizes: shuffled,
    sorted by size within blocks of 32 minibatches, cut, and the minibatches shuffled. With a
    single size it is a plain shuffled split."""
    order = rng.permutation(index)
    if np.unique(sizes[index]).size > 1:
        block = 32 * batch_size
        parts = [order[s : s + block] for s in range(0, order.size, block)]
        order = np.concatenate([p[np.argsort(sizes[p], kind="stable")] for p in parts])
        batches = [order[s : s + batch_size] for s in range(0, order.size, batch_size)]
        return [batches[k] for k in rng.permutation(len(batches))]
    return [order[s : s + batch_size] for s in range(0, order.size, batch_size)]


#: What a warm start fits: the imitation loss and the value, or the value alone.
WARM_START_FITS = ("all", "value")


def warm_start(
    net: nn.Module,
    data: ExpertData,
    *,
    model: str | LearnedModel,
    epochs: int = 20,
    lr: float = 1e-3,
    batch_size: int = 64,
    holdout: float = 0.2,
    std_target: float = 0.25,
    value_coef: float = 0.5,
    hinge: float = 0.3,
    seed: int = 0,
    log: Any = None,
    precision: str = "fp32",
    fit: str = "all",
) -> dict[str, Any]:
    """Fit ``net`` (in place) on the expert's states; returns the report (JSON-ready).

    Args:
        net: the network of ``model``.
        data: from :func:`collect_expert_states`.
        model: the learned model (or its registered name): its ``imitation`` loss is fitted.
        epochs, lr, batch_size: the Adam fit.
        holdout: fraction of the episodes held out for the agreement (the last ones).
        std_target: the sigma a stochastic-weight model starts PPO with (log-space std of the
            weights; :attr:`ExpertBatch.std_target`).
        hinge: the margin of :func:`matching_hinge` (weight units; 0: regression only).
        value_coef: weight of the value loss.
        seed: seeds the minibatch order.
        log: callable(str) for one line per epoch (None: quiet).
        precision: ``"fp32"``, or ``"bf16"`` for the forward passes under CPU autocast
            (bfloat16 matrix products, as in PPO with ``--precision bf16``; the losses, the
            weights and Adam stay float32).
        fit: ``"all"``: the imitation loss and the value; ``"value"``: the value alone (the
            critic is calibrated on the expert's returns and the policy's output is left as it
            is: for a network that starts as the expert, ``prior="expert"``).
    """
    if precision not in ("fp32", "bf16"):
        raise ValueError(f"precision: {precision!r} must be 'fp32' or 'bf16'")
    if fit not in WARM_START_FITS:
        raise ValueError(f"fit: {fit!r} must be one of {', '.join(WARM_START_FITS)}")
    learned = learned_model(model) if isinstance(model, str) else model
    if learned.imitation is None:
        raise ValueError(
            f"model {learned.name!r} has no warm start (its LearnedModel gives no imitation loss)"
        )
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
    sizes = data.sizes()
    device = _device_of(net)
    for epoch in range(epochs):
        net.train()
        total, count = 0.0, 0
        for index in _size_batches(rng, fit_index, sizes, batch_size):
            inputs = inputs_to(data.inputs(index), device)
            batch = ExpertBatch(inputs, data, index, matcher, std_target, hinge)
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=precision == "bf16"):
                imitation, values = learned.imitation(net, batch)
            imitation, values = imitation.float(), values.float()
            value = ((values - batch.returns) ** 2).mean()
            loss = value_coef * value if fit == "value" else imitation + value_coef * value
            optimizer.zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            optimizer.step()
            total += float(imitation.detach()) * index.size
            count += index.size
        losses.append(total / max(count, 1))
        if log is not None:
            per_epoch = (time.perf_counter() - start_time) / (epoch + 1)
            left = (epochs - epoch - 1) * per_epoch
            log(
                f"warm start epoch {epoch + 1}/{epochs}: imitation loss {losses[-1]:.4f} "
                f"({per_epoch / 60:.1f} min per epoch, ~{left / 60:.0f} min left)"
            )
    held_data = data.subset(held_index)
    scores: dict[str, float | None] = {"agreement": None, "exact": None, "random": None}
    if learned.greedy is not None:
        scores.update(agreement(predicted_actions(net, held_data, learned), held_data))
    net.eval()
    return {
        "states": len(data),
        "fit_states": int(fit_index.size),
        "heldout_states": int(held_index.size),
        "episodes": int(episodes.size),
        "heldout_episodes": n_held,
        "epochs": epochs,
        "lr": lr,
        "precision": precision,
        "fit": fit,
        "hinge": hinge,
        "std_target": std_target,
        "imitation_loss": losses[-1] if losses else None,
        "agreement": scores["agreement"],
        "agreement_exact": scores["exact"],
        "agreement_random": scores["random"],
        "seconds": time.perf_counter() - start_time,
    }
