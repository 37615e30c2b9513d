"""Bigraph helpers shared by the Allocator and the matchers (written once, used twice).

A bigraph is an (N_R, N_T) weight matrix, 0 = no edge. Rows or columns without an edge take no
part in any maximum-weight matching, so leaving them out changes no optimal matching; two layers
do so for different reasons, with the one function here:

- the Allocator, on the feasibility mask of a large sparse bigraph, so that it never masks or
  scans the full matrix when few robots and tasks are left (``mrta.allocator``);
- the ``scipy`` matcher, on the positive weights, because ``linear_sum_assignment`` on a
  rectangular matrix always returns min(N_R, N_T) pairs, zero-weight non-edges included
  (docs/performance.md, "Practical notes").
"""

from __future__ import annotations

import numpy as np


def edge_lines(edges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, columns) of the bool matrix ``edges`` that hold at least one True, sorted.

    Every edge lies in those rows and columns, so ``edges[np.ix_(rows, cols)]`` keeps them all.
    """
    rows = np.flatnonzero(edges.any(axis=1))
    if rows.size == 0:
        return rows, rows
    return rows, np.flatnonzero(edges.any(axis=0))
