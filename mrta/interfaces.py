"""The four interfaces of mrta: Problem, IncentiveModel, Matcher and Policy.

Every allocator answers one question: robot ``r`` decides now, in state ``s``: where does it go?

    state --IncentiveModel--> bigraph weights W (N_R x N_T, 0 = no edge) --Matcher--> robot->task

A direct policy answers in one step. Actions are integers: 0 is the depot, ``i`` (1..N_T) is the
task in row ``i - 1`` of the scenario.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from mrta.problems.collective_transport import State
    from mrta.scenario import Scenario

DEPOT = 0


class Problem(ABC):
    """The rules of a task-allocation problem: states, feasibility, and what a decision does.

    Nothing outside a Problem re-implements its rules: allocators read the state it hands
    them, including the feasibility mask ``state.feasible`` (N_R x N_T, bool).
    """

    name: str = ""

    @abstractmethod
    def reset(self, scenario: Scenario) -> State:
        """The state at t = 0 of an episode of ``scenario``."""

    @abstractmethod
    def next_robot(self, state: State) -> int | None:
        """Advance to the next robot that must decide (landing deliveries, retiring robots).

        Returns the robot's index, or None when every robot has retired (the episode is over).
        """

    @abstractmethod
    def step(self, state: State, robot: int, action: int) -> tuple[dict[str, Any] | None, float]:
        """Apply ``robot``'s decision ``action``; returns the trace record and the reward."""

    def has_choice(self, state: State, robot: int) -> bool:
        """False when ``robot`` has nothing to choose (the simulator then decides for it)."""
        return True


class IncentiveModel(ABC):
    """State -> bigraph weights: an (N_R, N_T) float array, >= 0, where 0 means no edge.

    Weights must be 0 wherever ``state.feasible`` is False.
    """

    name: str = ""

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:  # noqa: B027
        """Called at the start of every episode (with the episode's seeded generator)."""

    @abstractmethod
    def weights(self, state: State) -> np.ndarray:
        """The (N_R, N_T) weight matrix of the bigraph for the current state."""


class Matcher(ABC):
    """Bigraph weights -> a robot-to-task assignment."""

    name: str = ""

    def reset(self) -> None:  # noqa: B027
        """Called at the start of every episode: forget any state kept between calls.

        A matcher may also define ``prepare(n_robots, n_tasks)``: called before ``reset`` with
        the episode's size, for one-time work (loading compiled code) kept out of decisions.
        """

    @abstractmethod
    def match(self, weights: np.ndarray) -> np.ndarray:
        """A maximum-weight matching of the bigraph ``weights`` (N_R x N_T, 0 = no edge).

        Returns an (N_R,) int array: the task (0-based column) matched to each robot, -1 for a
        robot matched to no edge. Only positive-weight edges are ever matched.
        """


class Policy(ABC):
    """State, deciding robot -> action (0 = depot, i = task i)."""

    name: str = ""

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:  # noqa: B027
        """Called at the start of every episode (with the episode's seeded generator)."""

    @abstractmethod
    def decide(self, state: State, robot: int) -> int:
        """The action of ``robot``: 0 for the depot or 1..N_T for a task."""
