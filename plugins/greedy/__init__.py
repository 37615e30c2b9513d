"""Greedy: the deciding robot takes the feasible task it reaches first (the depot if none).

A greedy baseline beyond the paper (docs/problem.md, 2.2b): no incentive, no matching, no
learning; a robot's earliest arrival (``arrival``, from its destination at its speed), ties
to the lowest task number. Where tasks lie in tight clusters with deadlines laid along routes
it is hard to beat (docs/training.md, "Session 27"); on the paper's scenarios it knows nothing
of deadlines or of the other robots.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mrta.hookspecs import Register, hookimpl
from mrta.interfaces import DEPOT, Policy, TransportState


class Greedy(Policy[TransportState]):
    """The feasible task with the earliest arrival; deterministic (no generator is drawn)."""

    name = "greedy"
    label = "Greedy"  # how reports name it

    def __repr__(self) -> str:
        return "Greedy()"

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        pass

    def decide(self, state: TransportState, robot: int) -> int:
        feasible = state.feasible[robot]
        if not feasible.any():
            return DEPOT
        arrival = np.where(feasible, state.arrival[robot], np.inf)
        return int(np.argmin(arrival)) + 1  # argmin: the first of equal arrivals


@hookimpl
def register_policies(register: Register) -> None:
    register("greedy", Greedy)
