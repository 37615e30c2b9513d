"""Masked multi-head attention and the attention (pointer) decoder of CapAM and BiG-CAM.

The decoder follows Kool et al. (2019), "Attention, learn to solve routing problems!": a query
first takes a *glimpse* of the keys by multi-head attention (8 heads), then a single-head
compatibility ``u_qn = <W_q g_q, W_k k_n> / sqrt(d)`` between the glimpse and every key gives
one score per (query, key) pair. CapAM has one query (the deciding robot's context) and keys
depot + tasks; BiG-CAM has one query per robot and the tasks as keys, so a decoder outputs an
(N_R, N_T) matrix.

Under CPU autocast (``mrta train --precision bf16``) the encoders and the glimpse run in
bfloat16 and the decoder's final scores in float32.

Masks are additive (-1e9 on masked keys), never -inf: a query whose keys are all masked gets a
uniform (finite) glimpse instead of NaN; callers mask the scores they use.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

#: Additive attention mask value for masked keys.
MASKED = -1e9


def additive_mask(mask: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """bool mask (True = attend) -> float additive mask (0 or MASKED)."""
    return torch.zeros(mask.shape, dtype=dtype, device=mask.device).masked_fill(~mask, MASKED)


class MultiHeadAttention(nn.Module):
    """Multi-head attention of queries (B, Q, d) over keys/values (B, N, d_k).

    Args:
        dim: query and output width d (divisible by ``heads``).
        heads: number of heads.
        key_dim: key/value input width (default ``dim``).
    """

    def __init__(self, dim: int, heads: int = 8, key_dim: int | None = None) -> None:
        super().__init__()
        if dim % heads:
            raise ValueError(f"dim: {dim} must be divisible by heads = {heads}")
        key_dim = key_dim or dim
        self.dim, self.heads = dim, heads
        self.w_q = nn.Linear(dim, dim, bias=False)
        self.w_k = nn.Linear(key_dim, dim, bias=False)
        self.w_v = nn.Linear(key_dim, dim, bias=False)
        self.w_o = nn.Linear(dim, dim)

    def project_keys(self, keys: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, d_k) -> per-head keys and values (B, H, N, d / H): cacheable."""
        split = (self.heads, self.dim // self.heads)
        k = self.w_k(keys).unflatten(-1, split).transpose(1, 2)
        v = self.w_v(keys).unflatten(-1, split).transpose(1, 2)
        return k, v

    def attend(
        self, query: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor | None
    ) -> torch.Tensor:
        """Attention with projected keys; ``mask`` (B, N) or (B, Q, N) bool, True = attend."""
        q = self.w_q(query).unflatten(-1, (self.heads, self.dim // self.heads)).transpose(1, 2)
        bias = None
        if mask is not None:
            bias = additive_mask(mask if mask.dim() == 3 else mask.unsqueeze(1), q.dtype)
            bias = bias.unsqueeze(1)  # (B, 1, Q or 1, N): same mask for every head
        if torch.is_autocast_enabled(q.device.type):
            # bf16 training: PyTorch's CPU attention kernel is slow in bfloat16 (its backward
            # ~10x the products'); the same attention from two products and a softmax.
            scores = torch.matmul(q * (1.0 / math.sqrt(q.shape[-1])), k.transpose(-1, -2))
            if bias is not None:
                scores = scores + bias.to(scores.dtype)
            out = torch.matmul(torch.softmax(scores, -1), v)
        else:
            out = F.scaled_dot_product_attention(q, k, v, attn_mask=bias)
        return self.w_o(out.transpose(1, 2).flatten(-2))

    def forward(
        self, query: torch.Tensor, keys: torch.Tensor, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        k, v = self.project_keys(keys)
        return self.attend(query, k, v, mask)


class DecoderKeys(NamedTuple):
    """The key-side projections of an :class:`AttentionDecoder` (cache them per task graph)."""

    glimpse_k: torch.Tensor  # (B, H, N, d/H)
    glimpse_v: torch.Tensor  # (B, H, N, d/H)
    logit_k: torch.Tensor  # (B, N, d)


class AttentionDecoder(nn.Module):
    """Glimpse by multi-head attention, then single-head compatibility scores.

    Args:
        dim: embedding width d.
        heads: glimpse heads (paper: 8).
    """

    def __init__(self, dim: int, heads: int = 8) -> None:
        super().__init__()
        self.glimpse = MultiHeadAttention(dim, heads)
        self.w_q = nn.Linear(dim, dim, bias=False)
        self.w_k = nn.Linear(dim, dim, bias=False)
        self.scale = 1.0 / math.sqrt(dim)

    def precompute(self, keys: torch.Tensor) -> DecoderKeys:
        """(B, N, d) key embeddings -> the cacheable projections."""
        k, v = self.glimpse.project_keys(keys)
        return DecoderKeys(k, v, self.w_k(keys))

    def forward(
        self, query: torch.Tensor, keys: DecoderKeys, mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        """(B, Q, d) queries -> (B, Q, N) raw compatibility scores (unmasked values).

        ``mask`` (B, N) or (B, Q, N) bool restricts the glimpse to the keys a query may use.
        """
        g = self.glimpse.attend(query, keys.glimpse_k, keys.glimpse_v, mask)
        if torch.is_autocast_enabled(query.device.type):
            # Under autocast (bf16 training) the scores, which become log-probabilities, are
            # computed in float32 from the (bf16) glimpse and keys; without it, as written.
            with torch.autocast(query.device.type, enabled=False):
                q = self.w_q(g.float())
                return torch.matmul(q, keys.logit_k.float().transpose(-1, -2)) * self.scale
        return torch.matmul(self.w_q(g), keys.logit_k.transpose(-1, -2)) * self.scale
