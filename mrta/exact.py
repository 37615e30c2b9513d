"""An exact solver for small MRTA-CT scenarios: a branch and bound over the decision process.

``solve_exact(scenario)`` returns a provably optimal decision sequence under mrta's rules
(docs/problem.md, section 1): the one that completes the most tasks. It is an offline yardstick
(it sees the whole scenario and plays every future in advance), not an allocator.

The search tree is the event-driven decision process itself, played by the Problem
(``Problem.decisions`` and ``Problem.step``, so the rules live in one place): every decision
of a robot that has a choice branches over the depot (a wait when the robot is at the depot,
which can be optimal) and each task feasible for it; forced moves (nothing feasible: the depot)
do not branch. A branch copies the state (``State.copy()``, O(N_R N_T)). What prunes it:

- **The incumbent** starts as BiG-MRTA's episode, and the branches of every decision are
  tried in BiG-MRTA's order of preference (its matched action, then the other feasible tasks
  by decreasing expert weight, then the depot), so that good solutions come first.
- **An upper bound** on the tasks any continuation can complete (see :func:`upper_bound`); a
  subtree whose bound does not beat the incumbent is cut. When the bound equals the tasks
  already fully reserved, the subtree's value is known exactly and it is not expanded either.
- **A transposition table**: two states with the same robots (destination, arrival time,
  range and payload left, retired or not) and the same unreserved demand have the same future
  (see :func:`state_key`); the table keeps the best upper bound proven for each.

Robots are *not* merged by symmetry: permuting identical robots is not an exact symmetry of
mrta's rules, since robots that decide at the same time decide in index order (and waits make
such ties: a waiting robot wakes at another robot's decision time), and the order of two
decisions at one time changes what each reserves. The table keys on robot indices for that
reason.

Variants (docs/problem.md, section 3): mixed fleets (per-robot capacity, range, speed) are
supported; releases and failures are refused with a ValueError (an optimum would have to know
the future, and the bound and the table would need the event state).
"""

from __future__ import annotations

import heapq
import math
import time as _time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mrta import plugins
from mrta.allocator import Allocator
from mrta.interfaces import DEPOT, Policy, Problem
from mrta.problems.collective_transport import State
from mrta.scenario import DEFAULT_PROBLEM, Scenario
from mrta.simulate import Episode, run_episode

__all__ = ["MAX_ROBOTS", "MAX_TASKS", "ExactResult", "solve_exact", "state_key", "upper_bound"]

#: The largest scenarios ``solve_exact`` accepts (the size rule, checked up front): beyond them
#: the tree is far too large to search within any reasonable time (docs/optimality.md).
MAX_TASKS = 12
MAX_ROBOTS = 4
#: Entries of the transposition table kept at most (about 300 bytes each); it is emptied when
#: full, which costs time but never correctness.
MEMO_LIMIT = 400_000
#: Relative tolerance of the bound's time and range comparisons: float sums may break the
#: triangle inequality by a few units in the last place, and the bound must stay valid.
_RELATIVE_TOLERANCE = 1e-9

Choice = tuple[int, int]  # (robot, action) of a decision with a choice


@dataclass
class ExactResult:
    """What :func:`solve_exact` found.

    Attributes:
        episode: the best decision sequence found, played by the simulator (allocator name
            ``"exact"``); ``episode.to_trace()`` is its ``mrta-trace/1`` trace.
        completion_rate: its completion rate (N_success / N_T).
        nodes: search nodes visited (decision points with a choice, each reached once per
            branch that leads to it).
        proven: True when the search finished, so that ``completion_rate`` is the optimum;
            False when a time or node limit stopped it (the result is then only the best found,
            and ``upper_bound`` says how far the optimum can be).
        seconds: wall time of the whole solve, s.
        upper_bound: a proven upper bound on the optimal completion rate (equal to
            ``completion_rate`` when ``proven``).
        start_rate: BiG-MRTA's completion rate, the first incumbent.
        stopped: why the search stopped early ("time limit", "node limit"), None if it did not.
    """

    episode: Episode
    completion_rate: float
    nodes: int
    proven: bool
    seconds: float
    upper_bound: float
    start_rate: float
    stopped: str | None = None

    @property
    def trace(self) -> dict[str, Any]:
        """The ``mrta-trace/1`` trace of the solution."""
        return self.episode.to_trace()

    def summary(self) -> dict[str, Any]:
        """The result as a JSON-ready dict (the ``mrta solve --exact --json`` object)."""
        scenario = self.episode.scenario
        return {
            "allocator": self.episode.allocator,
            "tasks": scenario.n_tasks,
            "robots": scenario.n_robots,
            "completion_rate": self.completion_rate,
            "completed": len(self.episode.completed),
            "proven": self.proven,
            "upper_bound": self.upper_bound,
            "start_rate": self.start_rate,
            "nodes": self.nodes,
            "seconds": self.seconds,
            "stopped": self.stopped,
        }


class _Replay(Policy[Any]):
    """Plays a recorded list of choices, then the depot at every later choice."""

    name = "exact"

    def __init__(self, choices: Sequence[Choice]) -> None:
        self.choices = list(choices)
        self.k = 0

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self.k = 0

    def decide(self, state: Any, robot: int) -> int:
        if self.k >= len(self.choices):
            return DEPOT
        expected, action = self.choices[self.k]
        self.k += 1
        if expected != robot:  # the simulator and the search disagree: never expected
            raise RuntimeError(f"exact: replay expected robot {expected} to decide, not {robot}")
        return action


class _Recorder(Policy[Any]):
    """Wraps a policy and records its choices."""

    def __init__(self, policy: Policy[Any]) -> None:
        self.policy = policy
        self.name = getattr(policy, "name", "")
        self.choices: list[Choice] = []

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self.choices = []
        self.policy.reset(scenario, rng)

    def decide(self, state: Any, robot: int) -> int:
        action = int(self.policy.decide(state, robot))
        self.choices.append((robot, action))
        return action


def check_solvable(scenario: Scenario) -> None:
    """ValueError when ``solve_exact`` does not take ``scenario`` (problem, variants, size)."""
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    problem = getattr(scenario, "problem", DEFAULT_PROBLEM)
    if problem != DEFAULT_PROBLEM:
        raise ValueError(
            f"problem: {problem!r}: the exact solver plays only {DEFAULT_PROBLEM!r} scenarios"
        )
    for name, value in (("tasks.release", scenario.release), ("robots.failure", scenario.failure)):
        if value is not None:
            raise ValueError(
                f"{name}: the exact solver refuses scenarios with releases or failures (an "
                "optimum would have to know the future); plain scenarios and mixed fleets only"
            )
    if scenario.n_tasks > MAX_TASKS or scenario.n_robots > MAX_ROBOTS:
        raise ValueError(
            f"scenario: {scenario.n_tasks} tasks x {scenario.n_robots} robots is too large for "
            f"the exact solver (at most {MAX_TASKS} tasks and {MAX_ROBOTS} robots; 8 tasks x 2 "
            "robots takes seconds, every task more multiplies the tree)"
        )


def state_key(state: State) -> bytes:
    """What the future of an MRTA-CT state depends on, as bytes (the transposition key).

    Per robot: destination node, arrival (= next decision) time, range and payload left on
    arrival, retired or not; per task: the unreserved demand. Everything else the rules read is
    derived from these (the feasibility mask, arrival times, range margins) or is overwritten
    before it is read (the clock, the deciding robot: the earliest arrival). Deliveries still in
    transit are not in it: without failures every reservation lands, so the tasks completed at
    the end are exactly the tasks fully reserved, a function of the unreserved demand.
    """
    return b"".join(
        (
            state.robot_next_time.tobytes(),
            state.robot_range.tobytes(),
            state.robot_node.tobytes(),
            state.robot_payload.tobytes(),
            state.robot_retired.tobytes(),
            state.task_unreserved.tobytes(),
        )
    )


class _Bound:
    """The upper bound of :func:`upper_bound`, with its per-scenario constants.

    ``bound(state, floor)`` may stop early, once it has shown the bound is at most ``floor``
    (the value to beat): the number it returns is then still a valid upper bound, only not
    the tightest.
    """

    def __init__(self, scenario: Scenario) -> None:
        dist = scenario.distances()
        speed = scenario.robot_speed
        self.n_tasks = scenario.n_tasks
        self.deadline = scenario.deadline
        self.capacity = scenario.robot_capacity.astype(np.float64)
        self.dist = dist
        self.home = dist[1:, DEPOT]  # d(i, depot), km
        self.trip = dist[:, 1:] + self.home[None, :]  # d(p, i) + d(i, depot), km
        self.travel = dist[None, :, :] / speed[:, None, None]  # (N_R, N+1, N+1), s
        self.out = self.travel[:, DEPOT, 1:]  # (N_R, N_T) depot -> task, s
        full_range = scenario.robot_range
        self.eps_t = _RELATIVE_TOLERANCE * (1.0 + float(self.deadline.max()))
        self.eps_r = _RELATIVE_TOLERANCE * (1.0 + float(full_range.max()) + float(dist.max()))
        self.tau = self.deadline + self.eps_t
        # A robot can serve task i on a trip from the depot only if the round trip fits its
        # full range (any trip depot -> ... -> i -> ... -> depot is at least that long).
        self.round_ok = 2.0 * self.home[None, :] <= full_range[:, None] + self.eps_r
        self.cycle = np.where(self.round_ok, 2.0 * self.out, np.inf)  # i -> depot -> i, s
        # The cheapest time per unit brought to task i from the depot by any robot (test 4).
        rate = np.where(self.round_ok, 2.0 * self.out / self.capacity[:, None], np.inf)
        best_rate = rate.min(axis=0)
        self.rate = np.where(np.isfinite(best_rate), best_rate, 0.0)  # s per unit

    def __call__(self, state: State, floor: int = -1) -> int:
        unreserved = state.task_unreserved
        open_ = unreserved > 0
        reserved = int(self.n_tasks - np.count_nonzero(open_))
        active = np.flatnonzero(~state.robot_retired)
        if reserved == self.n_tasks or active.size == 0:
            return reserved
        node = state.robot_node[active]
        t = state.robot_next_time[active][:, None]
        payload = state.robot_payload[active].astype(np.float64)[:, None]
        cap = self.capacity[active][:, None]
        tau = self.tau
        travel = self.travel[active, node]  # (A, N+1) from each robot's destination, s
        cycle = self.cycle[active]
        out = self.out[active]
        round_ok = self.round_ok[active]
        with np.errstate(divide="ignore", invalid="ignore"):
            # 1. Per task: the units each robot alone can still bring by the deadline.
            #    A first visit with no depot visit before it: no earlier than the direct trip,
            #    with the payload the robot has, the way there and home within its range; each
            #    later visit needs a reload in between.
            direct = t + travel[:, 1:]
            direct_ok = (
                (payload > 0)
                & (direct <= tau)
                & (self.trip[node] <= state.robot_range[active][:, None] + self.eps_r)
            )
            more = np.where(direct_ok, np.floor((tau - direct) / cycle), 0.0)
            units_direct = np.where(direct_ok, payload + cap * np.minimum(more, 1e6), 0.0)
            #    A first visit after a depot visit: no earlier than via the depot, full load.
            via = t + travel[:, :1] + out
            via_ok = round_ok & (via <= tau)
            visits = np.where(via_ok, np.floor((tau - via) / cycle) + 1.0, 0.0)
            units_via = cap * np.minimum(visits, 1e6)
        reach = np.maximum(units_direct, units_via).sum(axis=0)
        candidate = open_ & (reach >= unreserved)
        bound = reserved + int(np.count_nonzero(candidate))
        if bound <= max(floor, reserved):
            return bound
        cands = np.flatnonzero(candidate)
        cands = cands[np.argsort(self.deadline[cands], kind="stable")]  # deadline order
        need = unreserved[cands].astype(np.float64)
        taus = tau[cands]  # (K,) sorted
        at_depot = (node == DEPOT)[:, None]
        start = np.where(at_depot, t, t + travel[:, :1])  # first trip from the depot, (A, 1)
        out_k = out[:, cands]  # (A, K)
        from_depot = round_ok[:, cands] & (start + out_k <= taus[None, :])
        # 2. Units: what the robots carry now plus a full load per trip from the depot that can
        #    still reach a candidate task by the last deadline.
        last = float(taus[-1])
        nearest = np.where(from_depot, out_k, np.inf).min(axis=1)  # (A,)
        first = np.where(at_depot[:, 0], t[:, 0] + 2.0 * nearest, start[:, 0])
        with np.errstate(divide="ignore", invalid="ignore"):
            trips = np.floor((last - first - nearest) / (2.0 * nearest)) + 1.0
        trips = np.where(np.isfinite(nearest) & (first + nearest <= last), trips, 0.0)
        total = float((payload[:, 0] + cap[:, 0] * np.minimum(trips, 1e6)).sum())
        fits = int(np.searchsorted(np.cumsum(np.sort(need)), total * (1.0 + 1e-12), "right"))
        bound = reserved + fits
        if bound <= max(floor, reserved):
            return bound
        # 3. Time, as a single machine: Moore-Hodgson's maximum on-time jobs (see upper_bound).
        rate = self.rate[cands]  # (K,) s per unit
        far = np.maximum.accumulate(np.where(from_depot, out_k, -np.inf), axis=1)  # (A, K)
        spare = np.where(np.isfinite(far), taus[None, :] - start + far, 0.0)
        carried = direct_ok[:, cands] & ~at_depot
        free = np.where(carried, payload * rate[None, :], 0.0)
        delay = travel[:, 1:][:, cands] + out_k - travel[:, :1]  # (A, K) s
        gain = np.maximum.accumulate(np.where(carried, free - delay, 0.0), axis=1)
        free = np.maximum.accumulate(free, axis=1)
        budget = np.maximum(spare + np.maximum(gain, 0.0), free).sum(axis=0)  # (K,)
        budget = budget[np.searchsorted(taus, taus, side="right") - 1]  # ties: the whole group
        budget = budget * (1.0 + _RELATIVE_TOLERANCE) + self.eps_t
        weights = (rate * need).tolist()
        chosen: list[float] = []
        load = 0.0
        for k, w in enumerate(weights):
            heapq.heappush(chosen, -w)
            load += w
            if load > budget[k]:
                load += heapq.heappop(chosen)
        return reserved + min(fits, len(chosen))


def upper_bound(state: State) -> int:
    """An upper bound on the tasks any continuation of ``state`` completes (plain MRTA-CT).

    It is the tasks fully reserved so far (they complete: docs/problem.md, 1.5) plus the
    largest number of the other tasks that pass both tests below. Why it is valid, robot by
    robot (r at its destination p, arriving at t with range R and payload c left; capacity C,
    full range R_max):

    - *Time.* By the triangle inequality a direct trip is the fastest way to a task: any future
      visit of r to task i arrives no earlier than t + d(p, i) / v if it does not pass the
      depot first, and no earlier than t + (d(p, 0) + d(0, i)) / v if it does (waiting only
      delays). Two visits of r to i with units brought each time need a reload between them:
      a visit reserves min(payload, unreserved), so it either empties the robot or fully
      reserves the task; so they are at least 2 d(0, i) / v apart.
    - *Range.* A visit with no depot before it needs d(p, i) + d(i, 0) <= R (the way there and
      home, triangle inequality again); a visit from the depot needs 2 d(0, i) <= R_max.
    - *Load.* The first visit brings at most c (without a depot before it) or C, every later
      one at most C.

    So (1) the units r alone can still bring to i are bounded by counting the visits that land
    by the deadline, and a task to which all robots together cannot bring its unreserved demand
    cannot complete. (2) All the units the robots can still reserve are at most what they carry
    now plus C per trip from the depot that can reach a task by the last deadline (trips start
    no earlier than the robot's next depot visit and are at least two depot-to-nearest-task
    legs apart); the tasks completed must fit in that total, so at most as many as the smallest
    unreserved demands that add up to no more than it. Every time and range comparison allows a
    relative 1e-9, so rounding in the simulator's float sums never makes the bound too small.
    """
    return _Bound(state.scenario)(state)


@dataclass
class _Search:
    problem: Problem[Any]
    bound: _Bound
    order: Allocator
    best: int
    best_path: list[Choice]
    deadline: float
    max_nodes: int
    nodes: int = 0
    stopped: str | None = None
    path: list[Choice] = field(default_factory=list)
    memo: dict[bytes, int] = field(default_factory=dict)
    clock: Any = _time.perf_counter

    def advance(self, state: State) -> int | None:
        """Play the forced moves; the next robot with a choice, or None at the episode's end."""
        for robot, has_choice in self.problem.decisions(state):
            if has_choice:
                return robot
            self.problem.step(state, robot, DEPOT)
        return None

    def actions(self, state: State, robot: int) -> list[int]:
        """The depot and every feasible task, in BiG-MRTA's order of preference."""
        tasks = np.flatnonzero(state.feasible[robot])
        weights = self.order.weights(state)[robot, tasks]
        ranked = (tasks[np.argsort(-weights, kind="stable")] + 1).tolist()
        first = self.order.decide(state, robot)
        if first != DEPOT:
            ranked.remove(first)
        return [first, *ranked, *([DEPOT] if first != DEPOT else [])]

    def improve(self, value: int) -> None:
        self.best = value
        self.best_path = list(self.path)

    def search(self, state: State, robot: int, cap: int) -> int:
        """An upper bound on the tasks the best continuation of ``state`` completes (exact
        when the subtree was searched to the end); improves the incumbent on the way.

        ``cap``: an upper bound of the parent (it bounds every child too)."""
        self.nodes += 1
        if self.stopped is None:
            if self.nodes >= self.max_nodes:
                self.stopped = "node limit"
            elif self.clock() > self.deadline:
                self.stopped = "time limit"
        reserved = int(np.count_nonzero(state.task_unreserved == 0))
        key = state_key(state)
        bound = min(cap, self.bound(state, self.best))
        known = self.memo.get(key)
        if known is not None and known < bound:
            bound = known
        if bound <= self.best:
            return bound
        if bound == reserved:  # nothing more to gain: the value is exactly `reserved`
            self.improve(reserved)
            return reserved
        if self.stopped is not None:
            return bound
        actions = self.actions(state, robot)
        result = reserved
        skipped = False
        last = len(actions) - 1
        for k, action in enumerate(actions):
            if self.best >= bound or self.stopped is not None:
                skipped = True
                break
            child = state if k == last else state.copy()
            self.problem.step(child, robot, action)
            self.path.append((robot, action))
            following = self.advance(child)
            if following is None:
                value = int(np.count_nonzero(child.task_unreserved == 0))
                if value > self.best:
                    self.improve(value)
            else:
                value = self.search(child, following, bound)
            self.path.pop()
            result = max(result, value)
        result = bound if skipped else min(result, bound)
        if known is None or result < known:
            if len(self.memo) >= MEMO_LIMIT:
                self.memo.clear()
            self.memo[key] = result
        return result


def solve_exact(
    scenario: Scenario,
    *,
    time_limit: float | None = None,
    max_nodes: int | None = None,
) -> ExactResult:
    """The decision sequence that completes the most tasks of ``scenario`` (branch and bound).

    Args:
        scenario: a plain MRTA-CT scenario (a mixed fleet is fine; releases and failures are
            refused), at most ``MAX_TASKS`` tasks and ``MAX_ROBOTS`` robots.
        time_limit: stop the search after this many seconds (None: no limit).
        max_nodes: stop the search after this many nodes (None: no limit).

    Returns:
        An :class:`ExactResult`. ``proven`` is True only when the search finished: a result
        stopped by a limit is the best found so far, with a proven ``upper_bound``.

    Raises:
        ValueError: the scenario is too large, of another problem, or has releases or
            failures; a limit is not a positive number.
    """
    check_solvable(scenario)
    if time_limit is not None and not (isinstance(time_limit, (int, float)) and time_limit > 0):
        raise ValueError(f"time_limit: {time_limit!r} must be a number of seconds > 0")
    if max_nodes is not None and (
        isinstance(max_nodes, bool) or not isinstance(max_nodes, int) or max_nodes < 1
    ):
        raise ValueError(f"max_nodes: {max_nodes!r} must be an integer >= 1")
    clock = _time.perf_counter
    start = clock()
    problem = plugins.create("problem", DEFAULT_PROBLEM)
    expert = _Recorder(Allocator("bigmrta", check=False))
    first = run_episode(scenario, expert, problem=problem, name="bigmrta")
    order = Allocator("bigmrta", check=False)
    order.reset(scenario, np.random.default_rng(0))
    search = _Search(
        problem=problem,
        bound=_Bound(scenario),
        order=order,
        best=len(first.completed),
        best_path=list(expert.choices),
        deadline=math.inf if time_limit is None else start + float(time_limit),
        max_nodes=max_nodes if max_nodes is not None else 2**62,
    )
    state = problem.reset(scenario)
    robot = search.advance(state)
    top = 0 if robot is None else search.search(state, robot, scenario.n_tasks)
    top = max(top, search.best)
    episode = run_episode(scenario, _Replay(search.best_path), problem=problem, name="exact")
    if len(episode.completed) != search.best:  # the search and the simulator disagree
        raise RuntimeError(
            f"exact: the solution completes {len(episode.completed)} tasks on replay, the "
            f"search counted {search.best}"
        )
    n_t = scenario.n_tasks
    proven = search.stopped is None or top <= search.best
    return ExactResult(
        episode=episode,
        completion_rate=episode.completion_rate,
        nodes=search.nodes,
        proven=proven,
        seconds=clock() - start,
        upper_bound=search.best / n_t if proven else top / n_t,
        start_rate=first.completion_rate,
        stopped=None if proven else search.stopped,
    )
