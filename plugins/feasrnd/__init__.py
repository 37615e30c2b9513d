"""Feas-Rnd: the deciding robot picks a feasible task uniformly at random (the depot if none)."""

from __future__ import annotations

from typing import Any

import numpy as np

from mrta.hookspecs import Register, hookimpl
from mrta.interfaces import DEPOT, DecisionState, Policy


class FeasibleRandom(Policy[DecisionState]):
    """Uniformly random feasible task; seeded by the episode's generator (or ``seed``)."""

    name = "feasrnd"
    label = "Feas-Rnd"  # how reports name it

    def __init__(self, seed: int | None = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def __repr__(self) -> str:
        return "FeasibleRandom()"

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self.rng = rng

    def decide(self, state: DecisionState, robot: int) -> int:
        tasks = np.flatnonzero(state.feasible[robot])
        if tasks.size == 0:
            return DEPOT
        return int(tasks[self.rng.integers(tasks.size)]) + 1


@hookimpl
def register_policies(register: Register) -> None:
    register("feasrnd", FeasibleRandom)
