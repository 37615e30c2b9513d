"""Maximum-weight bigraph matchers: ``hungarian`` (the default), ``scipy``, ``dynamic`` and
``networkx`` (the cross-check).

All match only positive-weight edges (0 = no edge): a robot matched to no edge gets -1. All are
exact; they differ in speed and in how they break ties between equally heavy matchings.

* ``scipy``: ``linear_sum_assignment`` on the rows and columns that have an edge, solved from
  scratch at every call.
* ``dynamic``: the warm-started solver of :mod:`mrta_plugins.matchers.incremental`. It keeps the
  previous call's optimal assignment and duals and re-solves only the rows and columns that
  changed (one robot's row, one task's column between two decisions): O(N_R N_T) per decision
  instead of O(N_R^2 N_T). Among identical rows (robots with the same weights, e.g. waiting
  together at the depot) the matched columns go in ascending order to the rows in ascending
  order, whatever the history.
* ``hungarian``: on bigraphs of at least ``DYNAMIC_MIN_PAIRS`` robot-task pairs with at least
  ``DYNAMIC_MIN_SIDE`` rows and columns, ``dynamic``'s warm re-solve when the bigraph changed
  little since the previous call and scipy otherwise (both with the identical-rows order);
  ``scipy`` on the smaller bigraphs. The rule was measured on whole episodes
  (docs/performance.md): scipy's cost grows as rows^2 x columns and a warm re-solve's as
  rows x columns, so it pays on large bigraphs with many robots that change by a row or a
  column per decision (BiG-MRTA's); a learned incentive whose every weight moves at each
  decision (BiG-CAM's) gets scipy.
"""

from __future__ import annotations

from typing import Any

import networkx as nx
import numpy as np
from scipy.optimize import linear_sum_assignment

from mrta.bigraph import edge_lines
from mrta.hookspecs import Register, hookimpl
from mrta.interfaces import Matcher

#: Bigraphs (as handed to the matcher) with at least this many robot-task pairs and at least
#: DYNAMIC_MIN_SIDE rows and columns go to the warm-started solver, the others to scipy
#: (measured on whole BiG-MRTA episodes: docs/performance.md).
DYNAMIC_MIN_PAIRS = 10000
DYNAMIC_MIN_SIDE = 40


class ScipyMatcher(Matcher):
    """scipy ``linear_sum_assignment`` on the rows and columns that have an edge.

    Rectangular assignment always returns min(rows, cols) pairs, zero-weight ones included:
    those are non-edges and are dropped (docs/problem.md, section 2.1).
    """

    name = "scipy"

    def __repr__(self) -> str:
        return "ScipyMatcher()"

    def match(self, weights: np.ndarray) -> np.ndarray:
        weights = _checked(self.name, weights)
        assignment = np.full(weights.shape[0], -1, dtype=np.int64)
        rows, cols = edge_lines(weights > 0)
        if rows.size == 0:
            return assignment
        if rows.size == weights.shape[0] and cols.size == weights.shape[1]:
            sub = weights  # every row and column has an edge: nothing to drop
        else:
            sub = weights[np.ix_(rows, cols)]
        r, c = linear_sum_assignment(sub, maximize=True)
        keep = sub[r, c] > 0
        assignment[rows[r[keep]]] = cols[c[keep]]
        return assignment


class DynamicMatcher(Matcher):
    """The warm-started exact solver (numba); identical rows get their columns in order.

    Args:
        max_changed_fraction: above this fraction of min(N_R, N_T) changed rows plus columns
            since the previous call, solve from scratch instead.
    """

    name = "dynamic"

    def __init__(self, max_changed_fraction: float = 0.25) -> None:
        max_changed_fraction = float(max_changed_fraction)
        if not 0 < max_changed_fraction <= 1:
            raise ValueError(f"max_changed_fraction: {max_changed_fraction!r} must be in (0, 1]")
        self.max_changed_fraction = max_changed_fraction
        self._solver: Any = None

    def __repr__(self) -> str:
        return f"DynamicMatcher(max_changed_fraction={self.max_changed_fraction})"

    def reset(self) -> None:
        """Forget the warm state: the next call solves from scratch."""
        if self._solver is not None:
            self._solver.reset()

    def prepare(self, n_robots: int, n_tasks: int) -> None:
        """Before an episode: load the compiled solver now, not during the first decision."""
        if self._solver is None:
            from mrta_plugins.matchers.incremental import load

            load()
            self._make_solver()

    def _make_solver(self) -> Any:
        """The solver, made at first need (numba is imported only then)."""
        if self._solver is None:
            from mrta_plugins.matchers.incremental import IncrementalSolver

            self._solver = IncrementalSolver(self.max_changed_fraction)
        return self._solver

    def match(self, weights: np.ndarray) -> np.ndarray:
        assignment = self.match_warm(weights, cold=True)
        assert assignment is not None
        return assignment

    def match_warm(self, weights: np.ndarray, *, cold: bool = False) -> np.ndarray | None:
        """``match``, except that with ``cold`` False a bigraph that changed too much since
        the previous call is not solved here: None (the caller solves it its own way)."""
        solver = self._make_solver()
        weights = np.ascontiguousarray(_checked(self.name, weights))
        if weights.size == 0:
            return np.full(weights.shape[0], -1, dtype=np.int64)
        assignment = solver.match(weights, cold=cold)
        if assignment is None:
            return None
        return _ascending_among_identical_rows(weights, assignment)


class HungarianMatcher(Matcher):
    """The default: ``scipy`` on small bigraphs, ``dynamic`` on large ones (measured rule).

    Args:
        dynamic_min_pairs, dynamic_min_side: the rule's thresholds (defaults
            ``DYNAMIC_MIN_PAIRS``, ``DYNAMIC_MIN_SIDE``).
    """

    name = "hungarian"

    def __init__(
        self, dynamic_min_pairs: int = DYNAMIC_MIN_PAIRS, dynamic_min_side: int = DYNAMIC_MIN_SIDE
    ) -> None:
        for field, value in (
            ("dynamic_min_pairs", dynamic_min_pairs),
            ("dynamic_min_side", dynamic_min_side),
        ):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise ValueError(f"{field}: {value!r} must be an integer >= 0")
        self.dynamic_min_pairs = int(dynamic_min_pairs)
        self.dynamic_min_side = int(dynamic_min_side)
        self._scipy = ScipyMatcher()
        self._dynamic = DynamicMatcher()

    def __repr__(self) -> str:
        return (
            f"HungarianMatcher(dynamic_min_pairs={self.dynamic_min_pairs}, "
            f"dynamic_min_side={self.dynamic_min_side})"
        )

    def reset(self) -> None:
        """Forget the warm state of the dynamic solver."""
        self._dynamic.reset()

    def prepare(self, n_robots: int, n_tasks: int) -> None:
        """Before an episode: if its bigraph is large enough for the warm start, load the
        compiled solver now (about 1 s, once per process) rather than in a decision."""
        if (
            n_robots * n_tasks >= self.dynamic_min_pairs
            and min(n_robots, n_tasks) >= self.dynamic_min_side
        ):
            self._dynamic.prepare(n_robots, n_tasks)

    def match(self, weights: np.ndarray) -> np.ndarray:
        weights = np.asarray(weights, dtype=np.float64)
        if weights.size >= self.dynamic_min_pairs and min(weights.shape) >= self.dynamic_min_side:
            assignment = self._dynamic.match_warm(weights)
            if assignment is None:  # changed too much since the last call: scipy's turn
                assignment = _ascending_among_identical_rows(weights, self._scipy.match(weights))
            return assignment
        return self._scipy.match(weights)


def _checked(matcher: str, weights: np.ndarray) -> np.ndarray:
    """``weights`` as a float64 (N_R, N_T) array; ValueError if not 2-D or not finite."""
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim != 2:
        raise ValueError(
            f"matcher {matcher!r}: weights must be a 2-D (N_R, N_T) array, got "
            f"shape {weights.shape}"
        )
    if not np.isfinite(weights).all():  # NaN or +-inf: no exact matching is defined
        raise ValueError(f"matcher {matcher!r}: weights contain NaN or infinite values")
    return weights


def _ascending_among_identical_rows(weights: np.ndarray, assignment: np.ndarray) -> np.ndarray:
    """Reorder the columns matched to identical rows: ascending columns to ascending rows.

    Swapping the columns of two identical rows keeps the matching's weight, so this only fixes
    which of several interchangeable robots takes which task. Rows are grouped by their largest
    weight (exact: identical rows share it) and then compared entry by entry.
    """
    if assignment.size < 2:
        return assignment
    key = weights.max(axis=1)
    order = np.argsort(key, kind="stable")  # equal keys stay in ascending row order
    sorted_key = key[order]
    breaks = np.flatnonzero(sorted_key[1:] != sorted_key[:-1]) + 1
    starts = np.concatenate(([0], breaks))
    ends = np.concatenate((breaks, [key.size]))
    multi = ends - starts >= 2
    for start, end in zip(starts[multi].tolist(), ends[multi].tolist(), strict=False):
        rest = order[start:end]
        while rest.size >= 2:
            same = (weights[rest] == weights[rest[0]]).all(axis=1)
            group, rest = rest[same], rest[~same]
            cols = assignment[group]
            matched = np.sort(cols[cols >= 0])
            cols = np.full(group.size, -1, dtype=np.int64)
            cols[: matched.size] = matched
            assignment[group] = cols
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
        for r, i in zip(*np.nonzero(weights > 0), strict=False):
            graph.add_edge(int(r), n_r + int(i), weight=float(weights[r, i]))
        assignment = np.full(n_r, -1, dtype=np.int64)
        for u, v in nx.max_weight_matching(graph, maxcardinality=False):
            r, i = (u, v) if u < n_r else (v, u)
            assignment[r] = i - n_r
        return assignment


@hookimpl
def register_matchers(register: Register) -> None:
    register("hungarian", HungarianMatcher)
    register("scipy", ScipyMatcher)
    register("dynamic", DynamicMatcher)
    register("networkx", NetworkxMatcher)
