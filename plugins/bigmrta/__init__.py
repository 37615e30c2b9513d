"""BiG-MRTA: the expert incentive (docs/problem.md, section 2.1), vectorised and incremental.

    omega_ri = max(0, l_r) * exp(-t_i^r / alpha)  on feasible edges, else 0 (no edge)
    l_r = Delta_r - (d_ri + d_i0),  alpha = 550 s,
    t_i^r = absolute time robot r reaches task i going there next (from its destination).

Matched by the hungarian matcher, this is the BiG-MRTA allocator: ``Allocator("bigmrta")``.

The weights depend on the state only through ``arrival``, ``range_margin`` and ``feasible``,
and between two decisions of an episode only the deciding robot's row (and a task's column,
once fully reserved) of those changes. So the incentive keeps its weight matrix from one call
to the next and recomputes only what the state reports as changed (``State.changed_since``);
any other state (a new episode, a copy, a state without change stamps) is computed in full,
and so are small bigraphs (under ``INCREMENTAL_MIN_PAIRS`` robot-task pairs), where the
bookkeeping costs more than it saves (docs/performance.md). Each entry is computed by the same
element-wise operations either way, so the result is bit-identical to a full recomputation
(tests/test_speed_invariants.py checks this).
"""

from __future__ import annotations

import weakref
from typing import Literal

import numpy as np

from mrta.features import horizon
from mrta.hookspecs import Register, hookimpl
from mrta.interfaces import IncentiveModel, TransportState, check_unmatched

#: Bigraphs with fewer robot-task pairs are recomputed in full at every call (measured: at
#: 100/24 a full recomputation is ~2 us per decision cheaper, at 250/30 ~12 us dearer).
INCREMENTAL_MIN_PAIRS = 5000


class ExpertIncentive(IncentiveModel[TransportState]):
    """The BiG-MRTA expert incentive.

    Args:
        alpha: time constant of the exponential decay, s (paper: 550, the paper's latest
            deadline), or ``"deadline"``: the scenario's own time scale, the latest deadline of
            the tasks released by the decision (docs/optimality.md, "The time scale"); it never
            reads an unreleased task's deadline.
        unmatched: what the Allocator does with a decider the matching leaves unmatched:
            ``"depot"`` (the paper's: it goes to, or waits at, the depot) or ``"best"`` (it
            takes its highest-incentive task; docs/learned.md, "CapAM matched").

    ``weights`` returns the incentive's own (N_R, N_T) buffer as a read-only array: it is
    overwritten by the next call, so copy it to keep it.
    """

    name = "bigmrta"
    problems = ("collective-transport",)
    label = "BiG-MRTA"  # how reports name it

    def __init__(
        self,
        alpha: float | Literal["deadline"] = 550.0,
        unmatched: Literal["depot", "best"] = "depot",
    ) -> None:
        #: What an unmatched decider does (the Allocator's rule unless it is given another).
        self.unmatched: str = check_unmatched(unmatched)
        #: True when alpha follows the scenario (``alpha="deadline"``).
        self.by_deadline = alpha == "deadline"
        if self.by_deadline:
            alpha = 550.0  # replaced at each decision by the latest released deadline
        elif isinstance(alpha, str):
            raise ValueError(f"alpha: {alpha!r} must be a number of seconds > 0 or 'deadline'")
        alpha = float(alpha)
        if not np.isfinite(alpha) or alpha <= 0:
            raise ValueError(f"alpha: {alpha!r} s must be a finite number > 0")
        self.alpha = alpha
        self._buf: np.ndarray | None = None
        self._margin: np.ndarray | None = None
        self._view: np.ndarray | None = None  # the read-only view of _buf handed out
        # What the buffer holds: the weights of _state (weakly held) at _version, for _alpha.
        self._state: weakref.ref[TransportState] | None = None
        self._version = -1
        self._alpha = alpha

    def __repr__(self) -> str:
        alpha = "deadline" if self.by_deadline else self.alpha
        rule = f", unmatched={self.unmatched!r}" if self.unmatched != "depot" else ""
        return f"ExpertIncentive(alpha={alpha!r}{rule})"

    def _deadline_scale(self, state: TransportState) -> float:
        """The latest deadline among the tasks released by now, s (``alpha="deadline"``):
        :func:`mrta.features.horizon`, the scale the v1 observation uses too."""
        if not state.task_released.any():
            return self.alpha  # nothing released: no edge, any scale gives the same weights
        return horizon(state)

    def weights(self, state: TransportState) -> np.ndarray:
        """(N_R, N_T) expert weights; 0 on infeasible edges (preallocated, incremental)."""
        if self.by_deadline:
            self.alpha = self._deadline_scale(state)
        shape = state.feasible.shape
        if self._buf is None or self._buf.shape != shape:
            self._buf, self._margin = np.empty(shape), np.empty(shape)
            self._view = self._buf.view()
            self._view.flags.writeable = False
            self._state = None
        assert self._view is not None
        if self._buf.size < INCREMENTAL_MIN_PAIRS:
            self._fill(state, slice(None))
            return self._view
        version = getattr(state, "version", None)
        if (
            version is not None
            and self._state is not None
            and self._state() is state
            and self._alpha == self.alpha
            and version >= self._version
        ):
            if version != self._version:
                rows, cols = state.changed_since(self._version)
                for r in rows.tolist():
                    self._fill(state, r)
                if cols.size:
                    # A column changes alone when its task is fully reserved (its weights are
                    # 0) or, with the variants, when it is released or demand comes back to it
                    # (feasibility grows again: its weights are computed anew).
                    again = cols[state.task_unreserved[cols] > 0]
                    self._buf[:, cols[state.task_unreserved[cols] == 0]] = 0.0
                    if again.size:
                        self._fill_columns(state, again)
        else:
            self._fill(state, slice(None))
            self._alpha = self.alpha
            try:
                self._state = weakref.ref(state)
            except TypeError:  # an object that cannot be weakly referenced: never cached
                self._state = None
        self._version = -1 if version is None else version
        return self._view

    def _fill_columns(self, state: TransportState, cols: np.ndarray) -> None:
        """Compute the weights of the task columns ``cols`` for every robot (as ``_fill``)."""
        assert self._buf is not None
        out = np.exp(state.arrival[:, cols] * (-1.0 / self.alpha))
        out *= np.maximum(state.range_margin[:, cols], 0.0)
        out *= state.feasible[:, cols]
        self._buf[:, cols] = out

    def _fill(self, state: TransportState, rows: int | slice) -> None:
        """Compute the weights of ``rows`` (one robot, or all) into the buffer."""
        assert self._buf is not None and self._margin is not None
        out, margin = self._buf[rows], self._margin[rows]
        np.multiply(state.arrival[rows], -1.0 / self.alpha, out=out)
        np.exp(out, out=out)
        np.maximum(state.range_margin[rows], 0.0, out=margin)
        out *= margin
        out *= state.feasible[rows]


@hookimpl
def register_incentives(register: Register) -> None:
    register("bigmrta", ExpertIncentive)
