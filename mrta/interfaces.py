"""The interfaces of mrta: Problem, IncentiveModel, Matcher and Policy, and the state contract.

Every allocator answers one question: robot ``r`` decides now, in state ``s``: where does it go?

    state --IncentiveModel--> bigraph weights W (N_R x N_T, 0 = no edge) --Matcher--> robot->task

A direct policy answers in one step. Actions are integers: 0 is the depot, ``i`` (1..N_T) is the
task in row ``i - 1`` of the scenario.

What an allocator may read of a state is a contract, not a class: :class:`DecisionState` is what
every Problem's state offers (the deciding robot, the time, the sizes, the feasibility mask);
:class:`TransportState` adds what MRTA Collective Transport's state offers (positions, ranges,
payloads, arrival times; docs/problem.md). Plugins type against these Protocols, never against
a Problem's concrete state class, and a plugin that needs the transport fields says so by
subclassing ``IncentiveModel[TransportState]`` (or ``Policy[TransportState]``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from typing import TYPE_CHECKING, Any, Generic, Protocol, TypeVar, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from mrta.scenario import Scenario

DEPOT = 0
#: What a decider the matching leaves unmatched does (``IncentiveModel.unmatched``,
#: ``Allocator(unmatched=...)``): go to (or wait at) the depot, the paper's rule, or take its
#: own highest-weight edge.
UNMATCHED = ("depot", "best")


def check_unmatched(value: object, field: str = "unmatched:") -> str:
    """``value`` if it is one of :data:`UNMATCHED`; else a ValueError naming ``field``."""
    if value not in UNMATCHED:
        raise ValueError(f"{field} {value!r} must be one of {', '.join(UNMATCHED)}")
    return str(value)


@runtime_checkable
class DecisionState(Protocol):
    """What every allocator may read of any Problem's state (arrays are read-only).

    Attributes:
        robot: the robot deciding now (-1 before the first and after the last decision).
        time: the current decision time, s.
        n_robots, n_tasks: N_R and N_T.
        feasible: (N_R, N_T) bool feasibility mask: True where robot r may choose task i now.
    """

    robot: int
    time: float
    n_robots: int
    n_tasks: int

    @property
    def feasible(self) -> np.ndarray: ...

    def completion_rate(self) -> float:
        """Fraction of tasks completed so far (the episode's objective at its end)."""
        ...

    def completed(self) -> np.ndarray:
        """(N_T,) bool: the tasks completed so far."""
        ...


@runtime_checkable
class TransportState(DecisionState, Protocol):
    """What an allocator may read of an MRTA Collective Transport state (docs/problem.md).

    A robot in transit is described as it will be on arrival at its destination. Units: km, s,
    units of demand. Every array is read-only.

    Attributes:
        scenario: the Scenario played.
        dist: (N_T + 1, N_T + 1) distances between nodes (0 = depot), km.
        node_xy: (N_T + 1, 2) node locations (0 = depot), km.
        robot_node, robot_xy, robot_range, robot_payload, robot_next_time, robot_retired:
            (N_R,) destination node, its location (N_R, 2), range (km) and payload (units)
            left on arrival, arrival = next decision time (s), retired flag.
        robot_failed: (N_R,) bool, robots whose failure time has come (variants).
        task_unreserved, task_delivered: (N_T,) demand not yet reserved / delivered so far.
        task_released: (N_T,) bool, tasks released by now; nothing of an unreleased task may
            be used (docs/problem.md, section 3).
        arrival: (N_R, N_T) time robot r would reach task i going there next, s.
        range_margin: (N_R, N_T) range r would have left at the depot after serving i next, km.
        version: a counter that grows whenever a row or column of ``arrival``,
            ``range_margin`` or ``feasible`` changes (see ``changed_since``).
    """

    scenario: Scenario
    dist: np.ndarray
    node_xy: np.ndarray
    robot_node: np.ndarray
    robot_xy: np.ndarray
    robot_range: np.ndarray
    robot_payload: np.ndarray
    robot_next_time: np.ndarray
    robot_retired: np.ndarray
    robot_failed: np.ndarray
    task_unreserved: np.ndarray
    task_released: np.ndarray
    task_delivered: np.ndarray
    arrival: np.ndarray
    range_margin: np.ndarray

    @property
    def task_xy(self) -> np.ndarray: ...

    @property
    def deadline(self) -> np.ndarray: ...

    @property
    def demand(self) -> np.ndarray: ...

    @property
    def depot(self) -> np.ndarray: ...

    @property
    def version(self) -> int: ...

    def changed_since(self, version: int) -> tuple[np.ndarray, np.ndarray]: ...


#: The state type a plugin reads (contravariant: a plugin for any DecisionState serves all).
S = TypeVar("S", bound=DecisionState, contravariant=True)
#: The state type a Problem hands out.
PS = TypeVar("PS", bound=DecisionState)


class Problem(ABC, Generic[PS]):
    """The rules of a task-allocation problem: states, feasibility, and what a decision does.

    Nothing outside a Problem re-implements its rules: allocators read the state it hands
    them, including the feasibility mask ``state.feasible`` (N_R x N_T, bool).
    """

    name: str = ""

    @abstractmethod
    def reset(self, scenario: Any) -> PS:
        """The state at t = 0 of an episode of ``scenario``."""

    @abstractmethod
    def next_robot(self, state: PS) -> int | None:
        """Advance to the next robot that must decide (landing deliveries, retiring robots).

        Returns the robot's index, or None when every robot has retired (the episode is over).
        """

    @abstractmethod
    def step(self, state: PS, robot: int, action: int) -> tuple[dict[str, Any] | None, float]:
        """Apply ``robot``'s decision ``action``; returns the trace record and the reward.

        Raises ValueError (from :meth:`check_action`) for an action the rules do not allow.
        """

    def collect_reward(self, state: PS) -> float:
        """Reward earned by events (not decisions) since the last call; 0 by default.

        The simulator and the env add it after every step, so that an episode's return is
        its objective even when an event takes back what a decision earned.
        """
        return 0.0

    def has_choice(self, state: PS, robot: int) -> bool:
        """False when ``robot`` has nothing to choose (the simulator then sends it to the depot)."""
        return bool(state.feasible[robot].any())

    def check_action(self, state: PS, robot: int, action: object) -> int:
        """The one "is this action valid" rule: ``action`` as an int, or ValueError saying why.

        Valid: an int (not a bool) that is 0 (the depot) or a task 1..N_T feasible for
        ``robot`` now. Problems with other rules override it; everything else (the Allocator,
        the env, the trace checker) calls it rather than re-implementing it.
        """
        where = f"robot {robot} at t={state.time:.3f} s"
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise ValueError(
                f"{where}: action {action!r} must be an int (0 = depot, 1..N_T = task)"
            )
        action = int(action)
        if not 0 <= action <= state.n_tasks:
            raise ValueError(
                f"{where}: action {action} is not 0 (depot) or a task 1..{state.n_tasks}"
            )
        if action != DEPOT and not state.feasible[robot, action - 1]:
            why = self.why_infeasible(state, robot, action)
            raise ValueError(f"{where}: task {action} is not feasible ({why})")
        return action

    def why_infeasible(self, state: PS, robot: int, action: int) -> str:
        """A human-readable reason why task ``action`` is not feasible for ``robot`` now."""
        return "the feasibility mask is False"

    def decisions(self, state: PS) -> Iterator[tuple[int, bool]]:
        """The one episode loop: yields ``(robot, has_choice)`` for every decision to take.

        The caller applies each decision with :meth:`step` before asking for the next one
        (the generator advances the state with :meth:`next_robot`); a robot without a choice
        must be sent to the depot (action 0). The loop ends when every robot has retired.
        """
        while (robot := self.next_robot(state)) is not None:
            yield robot, self.has_choice(state, robot)


class IncentiveModel(ABC, Generic[S]):
    """State -> bigraph weights: an (N_R, N_T) float array, >= 0, where 0 means no edge.

    Weights off the feasibility mask (``state.feasible`` False) are ignored: the Allocator
    removes those edges whatever the incentive says. ``problems``: the names of the
    Problems it can weigh (None: any, it reads only the DecisionState contract). ``label``:
    how reports and plots name it (default: its name). ``benchmark``: False keeps it out of
    ``mrta benchmark``'s default set (it can still be asked for by name). ``unmatched``: what
    the Allocator does with a decider the matching leaves unmatched, unless told otherwise
    (:data:`UNMATCHED`: ``"depot"``, the paper's rule, or ``"best"``, its highest-weight edge).
    """

    name: str = ""
    label: str = ""
    problems: tuple[str, ...] | None = None
    benchmark: bool = True
    unmatched: str = "depot"

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        """Called at the start of every episode (with the episode's seeded generator)."""

    @abstractmethod
    def weights(self, state: S) -> np.ndarray:
        """The (N_R, N_T) weight matrix of the bigraph for the current state."""


class Matcher(ABC):
    """Bigraph weights -> a robot-to-task assignment."""

    name: str = ""

    def prepare(self, n_robots: int, n_tasks: int) -> None:  # noqa: B027
        """Called before ``reset`` with the episode's size: one-time work (loading compiled
        code) kept out of the decisions."""

    def reset(self) -> None:  # noqa: B027
        """Called at the start of every episode: forget any state kept between calls."""

    @abstractmethod
    def match(self, weights: np.ndarray) -> np.ndarray:
        """A maximum-weight matching of the bigraph ``weights`` (N_R x N_T, 0 = no edge).

        Returns an (N_R,) int array: the task (0-based column) matched to each robot, -1 for a
        robot matched to no edge. Only positive-weight edges are ever matched. The Allocator
        hands it only rows and columns that have at least one edge when that pays (see
        ``mrta.allocator``); a matcher must accept any bigraph all the same.
        """


class Policy(ABC, Generic[S]):
    """State, deciding robot -> action (0 = depot, i = task i).

    ``problems``: the names of the Problems it can play (None: any). ``label``: how reports
    and plots name it (default: its name). ``benchmark``: False keeps it out of ``mrta
    benchmark``'s default set (a planner or a replayer; it can still be asked for by name).
    """

    name: str = ""
    label: str = ""
    problems: tuple[str, ...] | None = None
    benchmark: bool = True

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        """Called at the start of every episode (with the episode's seeded generator)."""

    @abstractmethod
    def decide(self, state: S, robot: int) -> int:
        """The action of ``robot``: 0 for the depot or 1..N_T for a task."""
