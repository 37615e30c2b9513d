"""An exact maximum-weight bigraph matching that warm-starts from the previous call.

Between two decisions of an episode the bigraph changes by little: the robot that decided last
has a new row, and a task that became fully reserved loses its column. Solving each bigraph
from scratch (scipy's ``linear_sum_assignment``) costs O(N_R^2 N_T) per decision in the dense
phase of large episodes. This solver keeps the optimal assignment *and its dual variables*
from the previous call, frees only the rows and columns that changed, restores dual
feasibility for them and re-augments: a few shortest augmenting paths, O(N_R N_T) each
(the "dynamic Hungarian algorithm", Mills-Tettey, Stentz and Dias, CMU-RI-TR-07-27, 2007).

The problem is solved as a square min-cost assignment of size n = max(N_R, N_T): cost
``-w`` on the real robot-task pairs and 0 on the padding rows or columns, which is exactly
"maximum weight, robots and tasks may stay unmatched" because every weight is >= 0.
The shortest augmenting path is the Jonker-Volgenant / Crouse scheme (the one scipy's
solver implements too), written here with numba because it is a loop over columns that
numpy cannot vectorise. Ties between equally short paths go to a free column, then to the
lowest column index, so the result is deterministic given the sequence of inputs.

Invariants kept between calls (``IncrementalSolver``), with reduced cost ``c[i, j] - u[i] - v[j]``:
every reduced cost is >= 0, and it is 0 on every assigned pair. Any matching with such duals
is optimal, whatever path led to it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_INF = np.inf


@njit(cache=True, nogil=True)
def _cost(w: np.ndarray, i: int, j: int) -> float:
    """Square min-cost of pair (i, j): -w on real pairs, 0 on padding."""
    if i < w.shape[0] and j < w.shape[1]:
        return -w[i, j]
    return 0.0


@njit(cache=True, nogil=True)
def _augment(w, u, v, row4col, col4row, start, dist, path, scanned_rows, scanned_cols):
    """One shortest augmenting path from the free row ``start`` (Dijkstra on reduced costs).

    Updates the duals and the assignment in place. Square problem: a free column always
    exists when a free row does, so the path always ends.
    """
    n = u.shape[0]
    for j in range(n):
        dist[j] = _INF
        path[j] = -1
        scanned_cols[j] = False
    n_rows = 0
    i = start
    min_val = 0.0
    sink = -1
    while sink < 0:
        scanned_rows[n_rows] = i
        n_rows += 1
        best = _INF
        best_j = -1
        for j in range(n):
            if scanned_cols[j]:
                continue
            r = min_val + _cost(w, i, j) - u[i] - v[j]
            if r < dist[j]:
                dist[j] = r
                path[j] = i
            d = dist[j]
            if d < best or (d == best and row4col[j] < 0 <= best_j and row4col[best_j] >= 0):
                best = d
                best_j = j
        if best_j < 0:  # only NaN or +-inf left: never with finite weights (checked before)
            raise ValueError("bigraph weights must be finite")
        min_val = best
        scanned_cols[best_j] = True
        if row4col[best_j] < 0:
            sink = best_j
        else:
            i = row4col[best_j]
    # Dual update keeps every reduced cost >= 0 and makes the path's edges tight.
    u[start] += min_val
    for k in range(1, n_rows):
        r = scanned_rows[k]
        u[r] += min_val - dist[col4row[r]]
    for j in range(n):
        if scanned_cols[j]:
            v[j] -= min_val - dist[j]
    # Flip the path.
    j = sink
    while True:
        i = path[j]
        row4col[j] = i
        prev = col4row[i]
        col4row[i] = j
        if i == start:
            break
        j = prev


@njit(cache=True, nogil=True)
def _solve(w, u, v, row4col, col4row, free_rows, n_free, dist, path, scanned_rows, scanned_cols):
    """Augment every row of ``free_rows[:n_free]`` (their duals already feasible)."""
    for k in range(n_free):
        _augment(w, u, v, row4col, col4row, free_rows[k], dist, path, scanned_rows, scanned_cols)


@njit(cache=True, nogil=True)
def _unassign(row4col, col4row, i, j, free_rows, n_free):
    """Break the pair (i, j) if both are assigned (to each other); return the free count."""
    if i < 0 or j < 0:
        return n_free
    row4col[j] = -1
    col4row[i] = -1
    free_rows[n_free] = i
    return n_free + 1


@njit(cache=True, nogil=True)
def _free_and_repair(w, u, v, row4col, col4row, rows, cols, free_rows):
    """Free changed ``rows`` and ``cols``, restore dual feasibility; return the free count.

    A changed column loses its row (which becomes free) and gets v[j] = min over the
    still-assigned rows of c[i, j] - u[i]; every free row then gets u[i] = min over all
    columns of c[i, j] - v[j]. Afterwards every reduced cost is >= 0 and assigned pairs stay
    tight, so the shortest augmenting paths that follow are valid.
    """
    n = u.shape[0]
    n_free = 0
    for i in rows:
        n_free = _unassign(row4col, col4row, i, col4row[i], free_rows, n_free)
    for j in cols:
        n_free = _unassign(row4col, col4row, row4col[j], j, free_rows, n_free)
    for j in cols:
        best = _INF
        for i in range(n):
            if col4row[i] >= 0:
                best = min(best, _cost(w, i, j) - u[i])
        v[j] = 0.0 if best == _INF else best
    for k in range(n_free):
        i = free_rows[k]
        best = _INF
        for j in range(n):
            best = min(best, _cost(w, i, j) - v[j])
        u[i] = best
    return n_free


class IncrementalSolver:
    """The warm state of an exact maximum-weight matching of (N_R, N_T) weights >= 0.

    ``match(weights)`` returns, per row, its matched column or -1 (no positive-weight edge).
    A call whose bigraph differs from the previous call's in at most ``max_changed_fraction``
    x min(N_R, N_T) rows plus columns re-solves only those; any other call (a new shape, or
    larger changes) solves from scratch, or, with ``cold=False``, returns None and leaves the
    solving to the caller: the next call that changes little then solves from scratch.
    """

    def __init__(self, max_changed_fraction: float = 0.25) -> None:
        self.max_changed_fraction = max_changed_fraction
        self._w: np.ndarray | None = None  # the previous call's bigraph
        self._solved = False  # whether the assignment and duals below are optimal for _w
        self.warm_calls = 0
        self.cold_calls = 0
        self.skipped_calls = 0

    def reset(self) -> None:
        """Forget the warm state (the next call solves cold)."""
        self._w = None
        self._solved = False

    def _remember(self, weights: np.ndarray) -> None:
        """Keep a copy of ``weights`` (and buffers of its size) as the previous bigraph."""
        if self._w is None or self._w.shape != weights.shape:
            n = max(weights.shape)
            self._w = np.empty(weights.shape)
            self._u, self._v = np.zeros(n), np.zeros(n)
            self._row4col = np.empty(n, dtype=np.int64)
            self._col4row = np.empty(n, dtype=np.int64)
            self._free = np.empty(n, dtype=np.int64)
            self._dist, self._path = np.empty(n), np.empty(n, dtype=np.int64)
            self._scanned_rows = np.empty(n, dtype=np.int64)
            self._scanned_cols = np.empty(n, dtype=np.bool_)
        np.copyto(self._w, weights)

    def _cold(self, weights: np.ndarray) -> None:
        """Solve from scratch: every row free, duals seeded by row minima."""
        self._remember(weights)
        n = self._u.shape[0]
        self._row4col[:] = -1
        self._col4row[:] = -1
        self._free[:] = np.arange(n)
        _seed_duals(self._w, self._u, self._v)
        _solve(
            self._w,
            self._u,
            self._v,
            self._row4col,
            self._col4row,
            self._free,
            n,
            self._dist,
            self._path,
            self._scanned_rows,
            self._scanned_cols,
        )
        self._solved = True
        self.cold_calls += 1

    def match(self, weights: np.ndarray, *, cold: bool = True) -> np.ndarray | None:
        """Per row, its matched column or -1; ``weights`` float64 (N_R, N_T), >= 0.

        With ``cold`` False, None when the bigraph changed too much to re-solve warm.
        """
        found = None
        if self._w is not None and self._w.shape == weights.shape:
            limit = max(1, int(self.max_changed_fraction * min(weights.shape)))
            found = _changes(self._w, weights, limit)
        if found is None and not cold:
            self._remember(weights)
            self._solved = False
            self.skipped_calls += 1
            return None
        if found is None or not self._solved:
            self._cold(weights)
        elif found[0].size or found[1].size:
            self._warm(weights, *found)
        n_r, n_t = weights.shape
        assert self._w is not None
        out = self._col4row[:n_r].copy()
        out[out >= n_t] = -1  # matched to a padding column: unmatched
        idx = (out >= 0).nonzero()[0]
        out[idx[self._w[idx, out[idx]] <= 0]] = -1  # a zero-weight pair is no edge
        return out

    def _warm(self, weights: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> None:
        """Take the changed ``rows`` and ``cols`` of ``weights``, free them and re-augment."""
        w = self._w
        assert w is not None
        if rows.size:
            w[rows] = weights[rows]
        if cols.size:
            w[:, cols] = weights[:, cols]
        n_free = _free_and_repair(
            w, self._u, self._v, self._row4col, self._col4row, rows, cols, self._free
        )
        _solve(
            w,
            self._u,
            self._v,
            self._row4col,
            self._col4row,
            self._free,
            n_free,
            self._dist,
            self._path,
            self._scanned_rows,
            self._scanned_cols,
        )
        self.warm_calls += 1


@njit(cache=True, nogil=True)
def _seed_duals(w, u, v):
    """Cold-start duals: v = 0, u[i] = min_j c[i, j] (all rows free, all feasible)."""
    n = u.shape[0]
    for j in range(n):
        v[j] = 0.0
    for i in range(n):
        best = 0.0
        if i < w.shape[0]:
            for j in range(w.shape[1]):
                best = min(best, -w[i, j])
        u[i] = best


def _changes(old: np.ndarray, new: np.ndarray, limit: int) -> tuple[np.ndarray, np.ndarray] | None:
    """A small set of rows and columns covering every entry where ``new`` differs from ``old``.

    Greedy cover: repeatedly take the row or column with the most uncovered changes. Returns
    None when more than ``limit`` lines would be needed (then a cold solve is cheaper).
    """
    diff = old != new
    per_row = diff.sum(axis=1)
    per_col = diff.sum(axis=0)
    rows: list[int] = []
    cols: list[int] = []
    while True:
        i = int(per_row.argmax())
        j = int(per_col.argmax())
        if per_row[i] == 0:
            break
        if len(rows) + len(cols) >= limit:
            return None
        if per_row[i] >= per_col[j]:
            rows.append(i)
            per_col -= diff[i]
            diff[i] = False
            per_row[i] = 0
        else:
            cols.append(j)
            per_row -= diff[:, j]
            diff[:, j] = False
            per_col[j] = 0
    return np.array(rows, dtype=np.int64), np.array(cols, dtype=np.int64)


def load() -> None:
    """Load (or, the first time ever, compile and cache) the solver's machine code now.

    numba does it at the first call of each function, ~1 s per process (~2 s when it compiles);
    calling this before an episode keeps that one-time cost out of the first decision's time.
    """
    solver = IncrementalSolver(max_changed_fraction=1.0)
    weights = np.array([[1.0, 2.0, 0.5], [2.0, 1.0, 0.5]])
    solver.match(weights)  # cold
    weights[0, 2] = 3.0
    solver.match(weights)  # warm: one changed row
