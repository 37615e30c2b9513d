"""BiG-MRTA: the expert incentive of SPEC section 2, vectorised.

    omega_ri = max(0, l_r) * exp(-t_i^r / alpha)  on feasible edges, else 0 (no edge)
    l_r = Delta_r - (d_ri + d_i0),  alpha = 550 s,
    t_i^r = absolute time robot r reaches task i going there next (from its destination).

Matched by the hungarian matcher, this is the BiG-MRTA allocator: ``Allocator("bigmrta")``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mrta.hookspecs import hookimpl
from mrta.interfaces import IncentiveModel


class ExpertIncentive(IncentiveModel):
    """The BiG-MRTA expert incentive.

    Args:
        alpha: time constant of the exponential decay, s (paper: 550).
    """

    name = "bigmrta"

    def __init__(self, alpha: float = 550.0) -> None:
        alpha = float(alpha)
        if not np.isfinite(alpha) or alpha <= 0:
            raise ValueError(f"alpha: {alpha!r} s must be a finite number > 0")
        self.alpha = alpha
        self._buf: np.ndarray | None = None
        self._margin: np.ndarray | None = None

    def __repr__(self) -> str:
        return f"ExpertIncentive(alpha={self.alpha})"

    def weights(self, state: Any) -> np.ndarray:
        """(N_R, N_T) expert weights; 0 on infeasible edges (preallocated buffers)."""
        shape = state.feasible.shape
        if self._buf is None or self._buf.shape != shape:
            self._buf = np.empty(shape)
            self._margin = np.empty(shape)
        out, margin = self._buf, self._margin
        np.multiply(state.arrival, -1.0 / self.alpha, out=out)
        np.exp(out, out=out)
        np.maximum(state.range_margin, 0.0, out=margin)
        out *= margin
        out *= state.feasible
        return out


@hookimpl
def register_incentives(register: Any) -> None:
    register("bigmrta", ExpertIncentive)
