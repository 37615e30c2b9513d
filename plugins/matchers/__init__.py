"""Maximum-weight bigraph matchers: ``hungarian`` (scipy) and ``networkx`` (the cross-check).

Both match only positive-weight edges (0 = no edge): a robot matched to no edge gets -1.
"""

from __future__ import annotations

from typing import Any

import networkx as nx
import numpy as np
from scipy.optimize import linear_sum_assignment

from mrta.hookspecs import hookimpl
from mrta.interfaces import Matcher


class HungarianMatcher(Matcher):
    """scipy ``linear_sum_assignment`` on the rows and columns that have an edge.

    Rectangular assignment always returns min(rows, cols) pairs, zero-weight ones included:
    those are non-edges and are dropped (SPEC section 4).
    """

    name = "hungarian"

    def __repr__(self) -> str:
        return "HungarianMatcher()"

    def match(self, weights: np.ndarray) -> np.ndarray:
        weights = np.asarray(weights, dtype=np.float64)
        assignment = np.full(weights.shape[0], -1, dtype=np.int64)
        edges = weights > 0
        rows = edges.any(axis=1).nonzero()[0]
        if rows.size == 0:
            return assignment
        cols = edges.any(axis=0).nonzero()[0]  # a column's edges are all in those rows
        if rows.size == weights.shape[0] and cols.size == weights.shape[1]:
            sub = weights  # every row and column has an edge: nothing to drop
        else:
            sub = weights[np.ix_(rows, cols)]
        r, c = linear_sum_assignment(sub, maximize=True)
        keep = sub[r, c] > 0
        assignment[rows[r[keep]]] = cols[c[keep]]
        return assignment


class NetworkxMatcher(Matcher):
    """networkx ``max_weight_matching`` (maxcardinality=False): slow, for cross-checks."""

    name = "networkx"

    def __repr__(self) -> str:
        return "NetworkxMatcher()"

    def match(self, weights: np.ndarray) -> np.ndarray:
        weights = np.asarray(weights, dtype=np.float64)
        n_r = weights.shape[0]
        graph = nx.Graph()
        for r, i in zip(*np.nonzero(weights > 0)):
            graph.add_edge(int(r), n_r + int(i), weight=float(weights[r, i]))
        assignment = np.full(n_r, -1, dtype=np.int64)
        for u, v in nx.max_weight_matching(graph, maxcardinality=False):
            r, i = (u, v) if u < n_r else (v, u)
            assignment[r] = i - n_r
        return assignment


@hookimpl
def register_matchers(register: Any) -> None:
    register("hungarian", HungarianMatcher)
    register("networkx", NetworkxMatcher)
