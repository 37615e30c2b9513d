"""CapAM: the capsule-attention policy network (docs/problem.md, 2.3; Paul et al., ICRA 2022).

    tasks --GCAPS--> F^T (T x h)        depot: a learned key e_0
    deciding robot: e_d = W_r delta_d;  peers: MHA(e_d over every robot's W_r delta_r)
    context c = W_c [mean F^T, e_d, peers, t]
    pointer: glimpse of c over [e_0; F^T] (8 heads, masked to the feasible actions), then
    logits u_j = C tanh(<W_q g, W_k k_j> / sqrt(h)), infeasible -> -inf, log-softmax
    value V = MLP([mean F^T, c, t])

Output: masked log-probabilities over the 1 + N_T actions (0 = depot, i = task i).

With ``prior="expert"`` (opt-in; observation v1) the logits get a bonus on the expert's action
(:func:`mrta.nn.prior.expert_actions`: the decider's task in BiG-MRTA's matching, alpha = H):
``u_a* += log(n) + g`` with n the decider's feasible tasks and g a learned gain (init 2), and
the pointer's score projection starts at zero, so that an untrained network gives the expert's
action probability sigmoid(g) = 0.88 at any size (the rest shared by the other actions) and
PPO learns corrections (docs/learned.md, "The expert prior").

With ``distance_prior`` (opt-in) the task logits get a learned ``-g log(d / mean d)``; with
``peer_share`` (opt-in) the decider's log-probabilities get ``b`` times its share of each task
among every robot's own distribution (:func:`peer_share`; docs/learned.md).
"""

from __future__ import annotations

import math
from typing import ClassVar, NamedTuple

import torch
from torch import nn

from mrta.features import ROBOT_FEATURES, TASK_FEATURES, observation_of
from mrta.nn.attention import AttentionDecoder, DecoderKeys, MultiHeadAttention
from mrta.nn.gcaps import GCAPSEncoder, masked_mean
from mrta.nn.inputs import ModelInputs, robot_node_features, task_node_features
from mrta.nn.prior import check_prior, expert_actions, expert_assignment
from mrta.rl.learned import check_architecture

#: The range of each integer hyperparameter: a sanity bound, checked before anything is
#: allocated (loading a checkpoint also checks, on torch's meta device, that the network these
#: describe is exactly the one the file's weights fill: mrta.rl.checkpoint.build_network).
ARCH_LIMITS = {
    "hidden": (1, 4096),
    "layers": (1, 32),
    "powers": (1, 8),
    "hops": (0, 8),
    "heads": (1, 64),
    "task_features": (1, 64),
    "robot_features": (1, 64),
}
#: The initial gain g of the expert prior: the expert's action starts at sigmoid(2) = 0.88.
PRIOR_GAIN = 2.0
#: The largest initial gain of the distance prior (``distance_prior``).
MAX_DISTANCE_PRIOR = 100.0
#: The largest output scale of the distance prior's context head (``distance_head``).
MAX_DISTANCE_HEAD = 100.0
#: The largest initial gain of the peer share (``peer_share``).
MAX_PEER_SHARE = 10.0


def check_gain(key: str, value: float, top: float, *, positive: bool = False) -> float:
    """An opt-in architecture number (a gain or a scale) as a float, checked: from 0 (above 0
    if ``positive``) up to ``top``; a ValueError naming ``key`` otherwise."""
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not (value > 0.0 if positive else value >= 0.0) or not value <= top:
        bound = "above 0, up to" if positive else "from 0 to"
        raise ValueError(f"capam architecture: {key} = {value!r} must be a number {bound} {top:g}")
    return float(value)


def peer_share(own: torch.Tensor, every: torch.Tensor, gain: torch.Tensor) -> torch.Tensor:
    """The decider's task log-probabilities with its share of each task over the robots.

    ``own + gain * (own - log sum_r exp(every_r))`` on the tasks (the depot as it is), i.e.
    ``log p_d(i) + gain * log(p_d(i) / sum_r p_r(i))``: a task no other robot wants keeps its
    log-probability, one that k robots want as much as the decider loses ``gain * log(k +
    1)``. One column normalisation of the robots x tasks probabilities (half a Sinkhorn step),
    with no matching solved.

    Args:
        own: (B, 1 + T) the decider's log-probabilities (-inf where infeasible).
        every: (B, R, 1 + T) every robot's, each read as the decider (-inf where infeasible;
            the decider's own row is replaced by ``own``).
        gain: () the gain, >= 0.

    Returns (B, 1 + T) logits (-inf where ``own`` is), to be normalised.
    """
    tasks = own[:, 1:]
    feasible = torch.isfinite(tasks)
    others = every[..., 1:]
    # finite stand-ins for -inf, so that no gradient is 0 * nan (a column no robot can serve)
    others = others.masked_fill(~torch.isfinite(others), -1e9)
    column = torch.logsumexp(others, dim=1)  # (B, T): >= the decider's own where feasible
    safe = tasks.masked_fill(~feasible, 0.0)
    share = (safe - column).masked_fill(~feasible, 0.0)
    shared = (safe + gain * share).masked_fill(~feasible, -math.inf)
    return torch.cat([own[:, :1], shared], -1)


def distance_bias(
    robot_xy: torch.Tensor, task_xy: torch.Tensor, feasible: torch.Tensor, gain: torch.Tensor
) -> torch.Tensor:
    """The distance prior on the task logits: -gain * log(d / m), (..., T).

    d is each task's distance from the deciding robot's destination, m the mean d over the
    robot's feasible tasks: a task at the mean distance gets 0 (as the depot always does),
    a nearer one more, a farther one less. The ratio makes it independent of the units: a
    scenario scaled by any factor gets the same bias.

    Args:
        robot_xy: (..., 2) the deciding robots' destinations, any length unit.
        task_xy: (..., T, 2) the tasks' locations, the same unit.
        feasible: (..., T) bool, the robots' feasible tasks (m is their mean).
        gain: the gain: () or one per robot, (..., 1).
    """
    d = torch.linalg.vector_norm(task_xy - robot_xy.unsqueeze(-2), dim=-1)
    f = feasible.to(d.dtype)
    m = (d * f).sum(-1, keepdim=True) / f.sum(-1, keepdim=True).clamp_min(1.0)
    tiny = 1e-12  # 0 / 0 (every feasible task at the robot) reads as the mean: no bias
    return -gain * torch.log((d + 1e-3 * m + tiny) / (m * (1.0 + 1e-3) + tiny))


class CapAMTasks(NamedTuple):
    """The cacheable task-side encoding of CapAM (depends only on the tasks and the depot)."""

    pooled: torch.Tensor  # (B, h) mean of the live tasks' embeddings
    keys: DecoderKeys  # pointer keys over [depot; tasks]


class CapAMNet(nn.Module):
    """The CapAM policy and value network.

    Args:
        hidden: embedding width h (paper: 128).
        layers: GCAPS layers (2).
        powers: GCAPS moments P (3).
        hops: GCAPS Laplacian powers K (2).
        heads: attention heads (8).
        clip: tanh clipping C of the pointer logits (10, as Kool et al.).
        task_features, robot_features: the input feature widths: 4 and 5 read observation v0,
            5 and 8 read v1 (:func:`mrta.features.feature_sizes`).
        prior: "none" (the paper) or "expert" (a bonus on BiG-MRTA's action, starting as the
            expert; observation v1 only).
        distance_prior: None (the paper) or the initial gain g >= 0 of a distance prior: the
            task logits get :func:`distance_bias` with a learned gain that starts at g (the
            weight ``distance_gain``), so that a policy trained on few tasks per trip still
            keeps to a robot's neighbourhood where tasks are many (docs/training.md, session
            26). The architecture records the initial gain; the weights hold the learned one.
        distance_head: None (a gain that is the same in every state) or a scale K > 0 of a
            state-dependent gain (needs ``distance_prior``): the decider's gain is
            ``distance_gain * exp(K * w . c)`` with c the decider's context and w, a linear
            head (``distance_head``), starting at zero, so that a graft plays exactly as the
            network it was grafted on. The scalar gain moves by about the learning rate per
            optimizer step (Adam); the head's weights move the log-gain by up to h times as
            much, and with the context (docs/learned.md, "The distance prior").
        peer_share: None (the paper) or the initial gain b >= 0 of the peer share: the
            decider's task logits get ``b`` times its log-share of each task among the
            robots (:func:`peer_share`; every robot read as the decider, as in
            :meth:`forward_robots`), a learned gain (the weight ``peer_gain``) starting at b;
            b = 0 decides as the network without it (docs/learned.md, "The peer share").
    """

    kind = "capam"
    #: Architecture keys ``mrta train --init-from`` may add to a trained network, and the
    #: weights each adds (mrta.rl.train.init_checkpoint).
    GRAFTS: ClassVar[dict[str, tuple[str, ...]]] = {
        "distance_prior": ("distance_gain",),
        "distance_head": ("distance_head.weight", "distance_head.bias"),
        "peer_share": ("peer_gain",),
    }
    #: Decision-time settings a checkpoint may record for the CapAM policy (no weights:
    #: mrta.rl.checkpoint.decision_settings; the plugin option of the same name overrides).
    DECISIONS: ClassVar[tuple[str, ...]] = ("expert_bonus", "expert_bonus_min_trip")

    def __init__(
        self,
        hidden: int = 128,
        layers: int = 2,
        powers: int = 3,
        hops: int = 2,
        heads: int = 8,
        clip: float = 10.0,
        task_features: int = TASK_FEATURES,
        robot_features: int = ROBOT_FEATURES,
        prior: str = "none",
        distance_prior: float | None = None,
        distance_head: float | None = None,
        peer_share: float | None = None,
    ) -> None:
        super().__init__()
        self.arch: dict[str, object] = {
            "hidden": hidden,
            "layers": layers,
            "powers": powers,
            "hops": hops,
            "heads": heads,
            "clip": clip,
            "task_features": task_features,
            "robot_features": robot_features,
        }
        check_architecture("capam", self.arch, ARCH_LIMITS, {"clip": (0.0, 1e3)})
        if prior != "none":  # the paper's networks keep their architecture dict as it was
            self.arch["prior"] = prior
        if distance_prior is not None:
            self.arch["distance_prior"] = check_gain(
                "distance_prior", distance_prior, MAX_DISTANCE_PRIOR
            )
            self.distance_gain = nn.Parameter(torch.tensor(float(distance_prior)))
        self.distance_prior = distance_prior is not None
        #: The output scale K of the distance prior's context head (0: no head).
        self.distance_head_scale = 0.0
        if distance_head is not None:
            scale = check_gain("distance_head", distance_head, MAX_DISTANCE_HEAD, positive=True)
            if distance_prior is None:
                raise ValueError(
                    "capam architecture: distance_head needs distance_prior (the gain it scales)"
                )
            self.arch["distance_head"] = scale
            self.distance_head_scale = scale
            self.distance_head = nn.Linear(hidden, 1)
            nn.init.zeros_(self.distance_head.weight)
            nn.init.zeros_(self.distance_head.bias)
        if peer_share is not None:
            self.arch["peer_share"] = check_gain("peer_share", peer_share, MAX_PEER_SHARE)
            self.peer_gain = nn.Parameter(torch.tensor(float(peer_share)))
        self.peer_share = peer_share is not None
        self.prior = prior
        if hidden % heads:
            raise ValueError(
                f"capam architecture: hidden = {hidden} must be divisible by heads = {heads}"
            )
        #: The observation version the network reads ("v0", "v1"; from its feature widths).
        try:
            self.observation = observation_of(task_features, robot_features)
        except ValueError as exc:
            raise ValueError(f"capam architecture: {exc}") from None
        check_prior("capam", prior, self.observation)
        self.clip = float(clip)
        self.task_encoder = GCAPSEncoder(task_features, hidden, layers, powers, hops)
        self.depot_key = nn.Parameter(torch.randn(hidden) / math.sqrt(hidden))
        self.robot_embed = nn.Linear(robot_features, hidden)
        self.peers = MultiHeadAttention(hidden, heads)
        self.context = nn.Linear(3 * hidden + 1, hidden)
        self.decoder = AttentionDecoder(hidden, heads)
        self.value_head = nn.Sequential(
            nn.Linear(2 * hidden + 1, hidden), nn.Tanh(), nn.Linear(hidden, 1)
        )
        if prior == "expert":
            # The pointer's scores start at 0 (their gradient does not: d score / d w_q =
            # glimpse x key); the expert's bonus carries the untrained policy.
            nn.init.zeros_(self.decoder.w_q.weight)
            self.prior_gain = nn.Parameter(torch.tensor(PRIOR_GAIN))

    def encode_tasks(self, x: ModelInputs) -> CapAMTasks:
        """The task graph encoding (cache it while the live tasks' features do not change)."""
        emb = self.task_encoder(task_node_features(x), x.task_mask)
        depot = self.depot_key.expand(emb.shape[0], 1, -1)
        return CapAMTasks(
            masked_mean(emb, x.task_mask), self.decoder.precompute(torch.cat([depot, emb], 1))
        )

    def forward_encoded(
        self, x: ModelInputs, tasks: CapAMTasks
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 1 + T) log-probabilities (-inf on infeasible actions) and (B,) values."""
        robots = self.robot_embed(robot_node_features(x))  # (B, R, h)
        rows = torch.arange(robots.shape[0], device=x.robot.device)
        decider = robots[rows, x.robot]  # (B, h)
        peers = self.peers(decider.unsqueeze(1), robots, x.robot_mask).squeeze(1)
        context = self.context(torch.cat([tasks.pooled, decider, peers, x.time], -1))
        scores = self.decoder(context.unsqueeze(1), tasks.keys, x.action_mask).squeeze(1)
        logits = self.clip * torch.tanh(scores)
        if self.prior == "expert":
            logits = logits + self._expert_bonus(x, logits.dtype)
        if self.distance_prior:
            here = x.robot_features[rows, x.robot, :2]
            bias = self._distance_bias(here, x, x.action_mask[:, 1:], context)
            logits = torch.cat([logits[:, :1], logits[:, 1:] + bias.to(logits.dtype)], -1)
        logits = logits.masked_fill(~x.action_mask, -math.inf)
        value = self.value_head(torch.cat([tasks.pooled, context, x.time], -1)).squeeze(-1)
        logp = torch.log_softmax(logits, -1)
        if self.peer_share:
            every = self.forward_robots(x, tasks)  # (B, R, 1 + T)
            decider = torch.zeros(every.shape[:2], dtype=torch.bool, device=every.device)
            decider[rows, x.robot] = True
            every = torch.where(decider.unsqueeze(-1), logp.unsqueeze(1), every)
            shared = peer_share(logp.float(), every.float(), self.peer_gain.float())
            logp = torch.log_softmax(shared, -1).to(logp.dtype)
        return logp, value.float()

    def forward_robots(
        self, x: ModelInputs, tasks: CapAMTasks, robots: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, Q, 1 + T) log-probabilities of the actions of the robots ``robots`` (Q indices;
        None: all R), each read as the decider of the same state (the row of ``x.robot`` is
        :meth:`forward_encoded`'s output, equal to rounding): one batched pass, the robots
        as the queries of the peer attention and the pointer. A robot's actions are the depot
        and its feasible tasks (``x.bigraph_mask``); one with no feasible task has the depot
        only."""
        embedded = self.robot_embed(robot_node_features(x))  # (B, R, h)
        feasible = x.bigraph_mask
        if robots is not None:
            queries, feasible = embedded[:, robots], feasible[:, robots]
        else:
            queries = embedded
        n_q = queries.shape[1]
        peers = self.peers(queries, embedded, x.robot_mask)  # (B, Q, h)
        pooled = tasks.pooled.unsqueeze(1).expand(-1, n_q, -1)
        now = x.time.unsqueeze(1).expand(-1, n_q, -1)
        context = self.context(torch.cat([pooled, queries, peers, now], -1))
        mask = torch.cat([torch.ones_like(feasible[..., :1]), feasible], -1)  # (B, Q, 1 + T)
        logits = self.clip * torch.tanh(self.decoder(context, tasks.keys, mask))
        if self.prior == "expert":
            actions = expert_assignment(x)
            if robots is not None:
                actions = actions[:, robots]
            logits = logits + self._expert_bonus_robots(actions, mask, logits.dtype)
        if self.distance_prior:
            here = x.robot_features[..., :2] if robots is None else x.robot_features[:, robots, :2]
            bias = self._distance_bias(here, x, feasible, context)
            logits = torch.cat([logits[..., :1], logits[..., 1:] + bias.to(logits.dtype)], -1)
        return torch.log_softmax(logits.masked_fill(~mask, -math.inf), -1)

    def _distance_bias(
        self, robot_xy: torch.Tensor, x: ModelInputs, feasible: torch.Tensor, context: torch.Tensor
    ) -> torch.Tensor:
        """:func:`distance_bias` of the robots at ``robot_xy`` ((B, 2) or (B, Q, 2)), float32,
        ``context`` ((B, h) or (B, Q, h)) their contexts (read by the ``distance_head``)."""
        task_xy = x.task_features[..., :2].float()
        if robot_xy.dim() == 3:
            task_xy = task_xy.unsqueeze(1)
        gain = self.distance_gain.float()
        if self.distance_head_scale:
            log_gain = self.distance_head(context).float() * self.distance_head_scale
            gain = gain * torch.exp(log_gain)  # (..., 1): one gain per robot
        return distance_bias(robot_xy.float(), task_xy, feasible, gain)

    def _expert_bonus_robots(
        self, actions: torch.Tensor, mask: torch.Tensor, dtype: torch.dtype
    ) -> torch.Tensor:
        """(B, Q, 1 + T): :meth:`_expert_bonus` for several robots, ``actions`` (B, Q) their
        actions in the expert's matching (n: each robot's own feasible tasks)."""
        feasible = mask[..., 1:].sum(-1).clamp_min(1).to(torch.float32)
        gain = (torch.log(feasible) + self.prior_gain.float()).unsqueeze(-1)
        bonus = torch.zeros(mask.shape, dtype=torch.float32, device=mask.device)
        bonus.scatter_(-1, actions.to(mask.device).unsqueeze(-1), gain)
        return bonus.to(dtype)

    def _expert_bonus(self, x: ModelInputs, dtype: torch.dtype) -> torch.Tensor:
        """(B, 1 + T): log(n) + g on the expert's action, 0 elsewhere (n: feasible tasks)."""
        actions = expert_actions(x).unsqueeze(1)  # the decider: one query
        return self._expert_bonus_robots(actions, x.action_mask.unsqueeze(1), dtype).squeeze(1)

    def forward(self, x: ModelInputs) -> tuple[torch.Tensor, torch.Tensor]:
        return self.forward_encoded(x, self.encode_tasks(x))
