"""BiG-CAM: the learned bigraph incentive (docs/problem.md, 2.4; Paul, Maurer & Chowdhury).

    tasks  --GCAPS (Task Graph Encoder)-->  F^T (T x h)
    robots --GCAPS (Robot Graph Encoder)--> F^R (R x h)
    mean decoder: queries F^R, keys/values F^T (8 heads)  -> U_mu    (R x T)
    std decoder:  the same structure, its own weights       -> U_sigma (R x T)
    mu = M tanh(U_mu / M),   sigma = s_min + (s_max - s_min) sigmoid(U_sigma - 2)
    W_ri ~ LogNormal(mu_ri, sigma_ri) on the feasible edges, 0 elsewhere
    value V = MLP([mean F^T, mean F^R, t])

With ``prior="expert"`` (opt-in; observation v1) the mean is a correction to the expert:
``mu = log omega_expert + M tanh(U_mu / M)`` (:func:`mrta.nn.prior.expert_log_incentive`, the
log of BiG-MRTA's weights with alpha = H up to a constant), and both decoders' score
projections start at zero, so that an untrained network has mu = the expert's log-weights and
one sigma on every edge: its deterministic matching is BiG-MRTA's (alpha = H) and PPO learns
residuals around it (docs/learned.md, "The expert prior").

``mu`` and ``sigma`` are the parameters of the underlying normal (log W ~ N(mu, sigma^2)).
A robot's glimpse attends to the tasks it can serve (its feasibility row; all live tasks if
none). The evaluation weight is the LogNormal mean ``exp(mu + sigma^2 / 2)`` (the paper: "the
mean value is used"), or its median ``exp(mu)`` on request.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

from mrta.features import ROBOT_FEATURES, TASK_FEATURES, observation_of
from mrta.nn.attention import AttentionDecoder, DecoderKeys
from mrta.nn.gcaps import GCAPSEncoder, masked_mean
from mrta.nn.inputs import ModelInputs, robot_node_features, task_node_features
from mrta.nn.prior import check_prior, expert_log_incentive
from mrta.rl.learned import check_architecture

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)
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
#: Offset of the std decoder's logit, so that an untrained model starts with sigma ~ 0.25.
_STD_OFFSET = 2.0


class BiGCAMTasks(NamedTuple):
    """The cacheable task-side encoding of BiG-CAM."""

    pooled: torch.Tensor  # (B, h)
    mean_keys: DecoderKeys
    std_keys: DecoderKeys


class BiGCAMNet(nn.Module):
    """The BiG-CAM incentive (LogNormal weight distributions) and value network.

    Args:
        hidden: embedding width h (paper: 128).
        layers, powers, hops: GCAPS layers (2), moments P (3) and Laplacian powers K (2).
        heads: attention heads (8).
        mean_clip: bound M of |mu| (log-weights in [-M, M]; 5: weights within e^+-5).
        std_min, std_max: bounds of sigma (0.01, 2).
        task_features, robot_features: the input feature widths: 4 and 5 read observation v0,
            5 and 8 read v1 (:func:`mrta.features.feature_sizes`).
        prior: "none" (the paper: mu = M tanh(U_mu / M)) or "expert" (mu = the expert's
            log-weights + M tanh(U_mu / M), starting at the expert; observation v1 only).
    """

    kind = "bigcam"

    def __init__(
        self,
        hidden: int = 128,
        layers: int = 2,
        powers: int = 3,
        hops: int = 2,
        heads: int = 8,
        mean_clip: float = 5.0,
        std_min: float = 0.01,
        std_max: float = 2.0,
        task_features: int = TASK_FEATURES,
        robot_features: int = ROBOT_FEATURES,
        prior: str = "none",
    ) -> None:
        super().__init__()
        self.arch: dict[str, object] = {
            "hidden": hidden,
            "layers": layers,
            "powers": powers,
            "hops": hops,
            "heads": heads,
            "mean_clip": mean_clip,
            "std_min": std_min,
            "std_max": std_max,
            "task_features": task_features,
            "robot_features": robot_features,
        }
        if prior != "none":  # the paper's networks keep their architecture dict as it was
            self.arch["prior"] = prior
        self.prior = prior
        check_architecture(
            "bigcam",
            self.arch,
            ARCH_LIMITS,
            {"mean_clip": (0.0, 50.0), "std_min": (0.0, 1e3), "std_max": (0.0, 1e3)},
        )
        if hidden % heads:
            raise ValueError(
                f"bigcam architecture: hidden = {hidden} must be divisible by heads = {heads}"
            )
        if std_max <= std_min:
            raise ValueError(
                f"bigcam architecture: std_max = {std_max} must be > std_min = {std_min}"
            )
        self.mean_clip, self.std_min, self.std_max = (
            float(mean_clip),
            float(std_min),
            float(std_max),
        )
        #: The observation version the network reads ("v0", "v1"; from its feature widths).
        try:
            self.observation = observation_of(task_features, robot_features)
        except ValueError as exc:
            raise ValueError(f"bigcam architecture: {exc}") from None
        check_prior("bigcam", prior, self.observation)
        self.task_encoder = GCAPSEncoder(task_features, hidden, layers, powers, hops)
        self.robot_encoder = GCAPSEncoder(robot_features, hidden, layers, powers, hops)
        self.mean_decoder = AttentionDecoder(hidden, heads)
        self.std_decoder = AttentionDecoder(hidden, heads)
        self.value_head = nn.Sequential(
            nn.Linear(2 * hidden + 1, hidden), nn.Tanh(), nn.Linear(hidden, 1)
        )
        if prior == "expert":
            # Zero score projections: the correction and the std logit start at 0 on every
            # edge (their gradients are not zero: d score / d w_q = glimpse x key).
            nn.init.zeros_(self.mean_decoder.w_q.weight)
            nn.init.zeros_(self.std_decoder.w_q.weight)

    def encode_tasks(self, x: ModelInputs) -> BiGCAMTasks:
        """The Task Graph Encoder's output and the decoders' key projections (cacheable)."""
        emb = self.task_encoder(task_node_features(x), x.task_mask)
        return BiGCAMTasks(
            masked_mean(emb, x.task_mask),
            self.mean_decoder.precompute(emb),
            self.std_decoder.precompute(emb),
        )

    def forward_encoded(
        self, x: ModelInputs, tasks: BiGCAMTasks, decider_only: bool = False
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, R, T) mu and sigma of log W, and (B,) values.

        ``decider_only``: (B, 1, T) mu and sigma of the deciding robot's row ``x.robot`` alone,
        the same numbers as that row of the full output (a robot's decoding attends to the
        tasks only, so the other rows do not enter it) at the decoders' cost of one query
        instead of R: what PPO scores under ``exploration="decider"``.
        """
        robots = self.robot_encoder(robot_node_features(x), x.robot_mask)
        queries, edges, prior_x = robots, x.bigraph_mask & x.task_mask.unsqueeze(1), x
        if decider_only:
            rows = torch.arange(robots.shape[0], device=robots.device)
            queries = robots[rows, x.robot].unsqueeze(1)  # (B, 1, h)
            edges = edges[rows, x.robot].unsqueeze(1)  # (B, 1, T)
            prior_x = x._replace(robot_features=x.robot_features[rows, x.robot].unsqueeze(1))
        glimpse = torch.where(edges.any(-1, keepdim=True), edges, x.task_mask.unsqueeze(1))
        u_mu = self.mean_decoder(queries, tasks.mean_keys, glimpse)
        u_sigma = self.std_decoder(queries, tasks.std_keys, glimpse)
        mu = self.mean_clip * torch.tanh(u_mu / self.mean_clip)
        if self.prior == "expert":
            mu = mu + expert_log_incentive(prior_x)
        sigma = self.std_min + (self.std_max - self.std_min) * torch.sigmoid(u_sigma - _STD_OFFSET)
        value = self.value_head(
            torch.cat([tasks.pooled, masked_mean(robots, x.robot_mask), x.time], -1)
        ).squeeze(-1)
        return mu, sigma, value.float()

    def forward(self, x: ModelInputs) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.forward_encoded(x, self.encode_tasks(x))

    def decider_row(self, x: ModelInputs) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, 1, T) mu and sigma of the deciding robot's row, and (B,) values."""
        return self.forward_encoded(x, self.encode_tasks(x), decider_only=True)


def edge_mask(x: ModelInputs) -> torch.Tensor:
    """(B, R, T) bool: the bigraph's edges, the feasible (robot, task) pairs."""
    return x.bigraph_mask & x.task_mask.unsqueeze(1) & x.robot_mask.unsqueeze(-1)


def log_prob(
    log_weights: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, edges: torch.Tensor
) -> torch.Tensor:
    """(B,) log-density of the weight matrix ``W = exp(log_weights)`` under independent
    LogNormal(mu, sigma) edges, summed over ``edges`` (the feasible pairs; others ignored).

    Equals ``torch.distributions.LogNormal(mu, sigma).log_prob(W)`` summed over the edges.
    """
    z = torch.where(edges, log_weights, mu)  # finite everywhere (no inf * 0)
    normal = -0.5 * ((z - mu) / sigma) ** 2 - torch.log(sigma) - _HALF_LOG_2PI
    return ((normal - z) * edges.to(mu.dtype)).sum((-2, -1))


def entropy(sigma: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """(B,) entropy of log W (the normal part), summed over the edges.

    The LogNormal's own entropy adds sum(mu), which rewards scaling every weight up; the
    matching is invariant to that scale, so the scale-free normal entropy is the bonus used.
    """
    return ((0.5 + _HALF_LOG_2PI + torch.log(sigma)) * edges.to(sigma.dtype)).sum((-2, -1))


def greedy_log_weights(mu: torch.Tensor, sigma: torch.Tensor, greedy: str = "mean") -> torch.Tensor:
    """log of the deterministic weights: the LogNormal mean (``mu + sigma^2/2``) or median."""
    if greedy == "mean":
        return mu + 0.5 * sigma * sigma
    if greedy == "median":
        return mu
    raise ValueError(f"greedy: {greedy!r} must be 'mean' or 'median'")
