"""Graph capsule convolution (GCAPS; Verma & Zhang 2018), as used by CapAM and BiG-CAM.

One layer maps node features ``H`` (B, N, d_in) on a weighted graph ``A`` (B, N, N) to::

    H' = tanh( sum_{p=1..P} sum_{k=0..K} L^k (H ** p) W_{p,k} + b )        (B, N, d_out)

``H ** p`` is the element-wise power (the p-th "statistical moment" of the capsule) and
``L = I - D^-1 A`` is the random-walk normalised graph Laplacian (``D`` the degree matrix). The
sum over (p, k) equals "concatenate the P (K+1) propagated capsules, then project"; it is
computed by projecting first and propagating with Horner's rule,
``Z_0 + L (Z_1 + L (Z_2 + ...))``, which needs K matrix products of width d_out instead of
K P of width d_in (the same function, about 3x cheaper for P = 3).

Why the normalised Laplacian (the authors' code used ``D - A``): on a fully connected graph the
entries of ``D - A`` grow with N, so ``L^2`` at 500 tasks is ~100x larger than at 50 and a
network trained at 50 tasks would not transfer. ``I - D^-1 A`` has its spectrum in [0, 2] for
any N: ``L H`` is "a node minus the similarity-weighted mean of the graph".

Masked nodes (padding, dead tasks) have zero adjacency rows and columns: they never influence a
real node, and their own outputs are set to 0, so a padded batch gives exactly the embeddings
of the compact graphs.
"""

from __future__ import annotations

import itertools

import torch
from torch import nn


def similarity_adjacency(features: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, N, N) edge weights ``1 / (1 + ||f_i - f_j||)``, zero where either node is masked.

    The same formula as :func:`mrta.features.similarity_adjacency` (Euclidean norm of the
    feature difference), computed exactly (no matrix-product shortcut; under autocast, the
    bf16 training path, with it).

    Args:
        features: (B, N, F) node features.
        mask: (B, N) bool, True for a real node.
    """
    # Exact differences (no matrix-product shortcut), except in the bf16 training path, where
    # the product form's rounding (~1e-7) is far below bf16's and it is ~10x faster.
    mode = (
        "use_mm_for_euclid_dist"
        if torch.is_autocast_enabled(features.device.type)
        else "donot_use_mm_for_euclid_dist"
    )
    dist = torch.cdist(features, features, compute_mode=mode)
    if torch.is_grad_enabled() and features.requires_grad:
        m = mask.to(dist.dtype)  # cdist's backward reads its output: out of place
        return (1.0 / (1.0 + dist)) * m.unsqueeze(-1) * m.unsqueeze(-2)
    # No gradient through the weights (a decision, a rollout, an update on input features):
    # the same operations in place, the same bits, without three more (B, N, N) tensors (a
    # fifth of a CapAM decision's time at 1000 tasks).
    adjacency = dist.add_(1.0).reciprocal_()
    if not bool(mask.all()):
        m = mask.to(adjacency.dtype)
        adjacency.mul_(m.unsqueeze(-1)).mul_(m.unsqueeze(-2))
    return adjacency


def inverse_degree(adjacency: torch.Tensor) -> torch.Tensor:
    """(B, N, 1) ``1 / D_ii`` (0 for isolated, i.e. masked, nodes)."""
    degree = adjacency.sum(-1, keepdim=True)
    return torch.where(degree > 0, 1.0 / degree.clamp_min(1e-12), torch.zeros_like(degree))


class GCAPSLayer(nn.Module):
    """One graph capsule layer: moments p = 1..P, Laplacian powers k = 0..K, projected.

    Args:
        in_dim: node feature width d_in.
        out_dim: output width d_out.
        powers: P, the highest element-wise power of the features (>= 1).
        hops: K, the highest power of the Laplacian (>= 0).
    """

    def __init__(self, in_dim: int, out_dim: int, powers: int = 3, hops: int = 2) -> None:
        super().__init__()
        if powers < 1 or hops < 0:
            raise ValueError(f"powers, hops: {powers}, {hops} must be >= 1, >= 0")
        self.in_dim, self.out_dim, self.powers, self.hops = in_dim, out_dim, powers, hops
        # W_{p,k} for every (p, k), stacked: input (P d_in), output ((K + 1) d_out).
        self.linear = nn.Linear(powers * in_dim, (hops + 1) * out_dim)

    def forward(
        self,
        h: torch.Tensor,
        adjacency: torch.Tensor,
        inv_degree: torch.Tensor,
        mask: torch.Tensor,
        laplacian: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """(B, N, d_in) -> (B, N, d_out); ``adjacency`` (B, N, N) masked, ``inv_degree``
        (B, N, 1) from :func:`inverse_degree`, ``mask`` (B, N) bool. With ``laplacian``
        (B, N, N), ``L = I - D^-1 A`` formed once, each hop is one fused ``Z_k + L out``
        (the same function, rounded differently: the bf16 training path)."""
        moments = [h]
        for _ in range(self.powers - 1):
            moments.append(moments[-1] * h)
        z = self.linear(torch.cat(moments, -1) if self.powers > 1 else h)
        # unbind, not z[..., k, :]: the same values, but its gradient is one stack instead of
        # a zero-filled copy of z per hop (a fifth of a training step's time).
        parts = z.unflatten(-1, (self.hops + 1, self.out_dim)).unbind(-2)
        out = parts[self.hops]
        for k in range(self.hops - 1, -1, -1):
            if laplacian is not None:
                out = torch.baddbmm(parts[k], laplacian, out)
            else:
                # L out = out - D^-1 A out
                out = parts[k] + out - inv_degree * torch.matmul(adjacency, out)
        return torch.tanh(out) * mask.unsqueeze(-1).to(out.dtype)


class GCAPSEncoder(nn.Module):
    """A stack of GCAPS layers over a similarity graph built from the node features.

    Args:
        in_dim: node feature width.
        hidden: embedding width h (every layer's output).
        layers: number of GCAPS layers (>= 1).
        powers: P of every layer.
        hops: K of every layer.
    """

    def __init__(
        self, in_dim: int, hidden: int = 128, layers: int = 2, powers: int = 3, hops: int = 2
    ) -> None:
        super().__init__()
        if layers < 1:
            raise ValueError(f"layers: {layers} must be >= 1")
        dims = [in_dim] + [hidden] * layers
        self.layers = nn.ModuleList(
            GCAPSLayer(a, b, powers, hops) for a, b in itertools.pairwise(dims)
        )
        self.hidden = hidden

    def forward(
        self, features: torch.Tensor, mask: torch.Tensor, graph_features: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, N, F) node features, (B, N) bool mask -> (B, N, h) embeddings (0 at masked).

        ``graph_features`` (default ``features``) define the edge weights
        ``1 / (1 + ||delta_i - delta_j||)`` (the paper's Omega).
        """
        adjacency = similarity_adjacency(
            features if graph_features is None else graph_features, mask
        )
        inv_degree = inverse_degree(adjacency)
        laplacian = None
        if torch.is_autocast_enabled(features.device.type):
            # Under autocast (bf16 training) the Laplacian is formed once, in the autocast
            # dtype: mixed float32 / bfloat16 operands would promote every activation back to
            # float32 and cast it again at the next product, and each hop is one fused op.
            dtype = torch.get_autocast_dtype(features.device.type)
            eye = torch.eye(adjacency.shape[-1], dtype=adjacency.dtype, device=adjacency.device)
            laplacian = ((eye - inv_degree * adjacency) * mask.unsqueeze(-1)).to(dtype)
        h = features * mask.unsqueeze(-1).to(features.dtype)
        for layer in self.layers:
            h = layer(h, adjacency, inv_degree, mask, laplacian)
        return h


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, N, d), (B, N) bool -> (B, d): the mean over real nodes (0 when there is none)."""
    m = mask.to(x.dtype).unsqueeze(-1)
    return (x * m).sum(-2) / m.sum(-2).clamp_min(1.0)
