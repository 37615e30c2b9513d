"""An exact solver for small MRTA-CT scenarios: a branch and bound over the decision process.

``solve_exact(scenario)`` returns a provably optimal decision sequence under mrta's rules
(docs/problem.md, section 1): the one that completes the most tasks. It is an offline yardstick
(it sees the whole scenario and plays every future in advance), not an allocator.

The search tree is the event-driven decision process itself, played by the Problem
(``Problem.decisions`` and ``Problem.step``, so the rules live in one place): every decision
of a robot that has a choice branches over the depot (a wait when the robot is at the depot,
which can be optimal) and each task feasible for it; forced moves (nothing feasible: the depot)
do not branch. A branch copies the state (``State.copy()``, O(N_R N_T)). What prunes it:

- **The incumbent** starts as BiG-MRTA's episode.
- **An upper bound** on the tasks any continuation can complete (see :func:`upper_bound`); a
  subtree whose bound does not beat the incumbent is cut. When the bound equals the tasks
  already fully reserved, the subtree's value is known exactly and it is not expanded either.
- **Good solutions first.** Every branch is played to its next choice and bounded before any
  is searched; they are searched by decreasing bound, then by how much time the bound's
  whole-trip test has to spare (a measure of how comfortably every task may still complete),
  then in BiG-MRTA's order of preference (its matched action, the other feasible tasks by
  decreasing expert weight, the depot). Measured (docs/optimality.md): ordering by the spare
  time needs half the nodes of BiG-MRTA's order alone where the optimum beats BiG-MRTA.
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

import bisect
import heapq
import itertools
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

__all__ = [
    "MAX_ROBOTS",
    "MAX_TASKS",
    "ExactResult",
    "check_solvable",
    "solve_exact",
    "state_key",
    "upper_bound",
]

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
#: Tasks only the robots' carried units can still reach whose forcing the bound enumerates
#: (2^k cases); any more are relaxed (counted as completable, forcing nothing).
_MAX_LOOSE = 4
#: Detour levels per carrying robot in the whole-trip test (cases grow as their product).
_MAX_LEVELS = 6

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
        self.slack = -math.inf  # see __call__
        # The same tables as Python lists, what __call__ reads.
        self.tau_list = self.tau.tolist()
        self.deadline_list = self.deadline.tolist()
        self.cap_list = self.capacity.tolist()
        self.travel_list = self.travel.tolist()
        self.out_list = self.out.tolist()
        self.cycle_list = self.cycle.tolist()
        self.round_list = self.round_ok.tolist()
        self.trip_list = self.trip.tolist()

    def __call__(self, state: State, floor: int = -1, *, slack: bool = False) -> int:
        """The bound of ``state`` (see the class). With ``slack``, ``self.slack`` is left set
        to how much time the whole-trip test has to spare for every candidate (s; -inf when
        the bound is decided before that test, or when it fails): how comfortable the state
        is, which the search uses to order branches."""
        # Plain Python over short lists: at these sizes (N_R N_T <= 48 pairs) it is several
        # times faster than numpy's per-call overhead.
        self.slack = -math.inf
        unreserved = state.task_unreserved.tolist()
        n_t = self.n_tasks
        open_tasks = [i for i in range(n_t) if unreserved[i] > 0]
        reserved = n_t - len(open_tasks)
        retired = state.robot_retired.tolist()
        active = [r for r in range(len(retired)) if not retired[r]]
        if not open_tasks or not active:
            return reserved
        floor = max(floor, reserved)
        nodes = state.robot_node.tolist()
        times = state.robot_next_time.tolist()
        ranges = state.robot_range.tolist()
        payloads = state.robot_payload.tolist()
        tau = self.tau_list
        eps_r = self.eps_r
        # Per active robot: (arrival time, payload, range, capacity, at the depot, travel
        # times from its destination, depot -> task times, reload cycles, round trips ok,
        # trip lengths from its destination).
        robots: list[_Robot] = []
        for r in active:
            p = nodes[r]
            robots.append(
                (
                    times[r],
                    float(payloads[r]),
                    ranges[r],
                    self.cap_list[r],
                    p == DEPOT,
                    self.travel_list[r][p],
                    self.out_list[r],
                    self.cycle_list[r],
                    self.round_list[r],
                    self.trip_list[p],
                )
            )
        # 1. Per task: the units each robot alone can still bring by the deadline.
        candidates = []
        direct_ok: set[tuple[int, int]] = set()  # (robot, task): a direct trip is in reach
        for i in open_tasks:
            deadline = tau[i]
            reach = 0.0
            for k, (t, payload, rng, cap, _, travel, out, cycle, round_ok, trip) in enumerate(
                robots
            ):
                units = 0.0
                direct = t + travel[i + 1]
                if payload > 0 and direct <= deadline and trip[i] <= rng + eps_r:
                    direct_ok.add((k, i))
                    units = payload + cap * _visits(deadline - direct, cycle[i])
                if round_ok[i]:
                    via = t + travel[0] + out[i]
                    if via <= deadline:
                        units = max(units, cap * (1.0 + _visits(deadline - via, cycle[i])))
                reach += units
            if reach >= unreserved[i]:
                candidates.append(i)
        bound = reserved + len(candidates)
        if bound <= floor:
            return bound
        candidates.sort(key=self.deadline_list.__getitem__)
        taus = [tau[i] for i in candidates]
        needs = [float(unreserved[i]) for i in candidates]
        starts = [t if at_depot else t + travel[0] for t, _, _, _, at_depot, travel, *_ in robots]
        # 2. Units: what the robots carry now plus a full load per trip from the depot that can
        #    still reach a candidate task by the last deadline.
        last = taus[-1]
        total = 0.0
        for k, (t, payload, _, cap, at_depot, _, out, _, round_ok, _) in enumerate(robots):
            start = starts[k]
            nearest = min(
                (
                    out[i]
                    for i, d in zip(candidates, taus, strict=True)
                    if round_ok[i] and start + out[i] <= d
                ),
                default=math.inf,
            )
            total += payload
            if nearest < math.inf:
                first = t + 2.0 * nearest if at_depot else start
                if first + nearest <= last:
                    total += cap * (1.0 + _visits(last - first - nearest, 2.0 * nearest))
        fits = 0
        used = 0.0
        limit = total * (1.0 + 1e-12)
        for need in sorted(needs):
            used += need
            if used > limit:
                break
            fits += 1
        bound = reserved + fits
        if bound <= floor:
            return bound
        # Tasks no robot can reach from the depot in time: only carried units can serve them.
        reachable = [
            any(rob[8][i] and starts[k] + rob[6][i] <= d for k, rob in enumerate(robots))
            for i, d in zip(candidates, taus, strict=True)
        ]
        trips = None
        count = len(candidates)
        if bound == reserved + count and bound - 2 <= floor:
            # 3. Only "every candidate completes" (or "all but one") beats ``floor``: check
            #    it with whole trips.
            trips = _Trips(self, robots, candidates, taus, needs, starts, reachable, direct_ok)
            if not trips.all_fit(range(count)):
                bound -= 1
                if bound <= floor:
                    return bound
                if not any(
                    trips.all_fit([m for m in range(count) if m != drop]) for drop in range(count)
                ):
                    return bound - 1
        # 4. Time, as a single machine: Moore-Hodgson's maximum on-time jobs.
        bound = min(
            bound,
            reserved
            + min(fits, self._time(robots, candidates, taus, needs, starts, reachable, direct_ok)),
        )
        if slack and bound > floor:
            if trips is None:
                trips = _Trips(self, robots, candidates, taus, needs, starts, reachable, direct_ok)
            self.slack = trips.slack(range(len(candidates)))
        return bound

    def _time(
        self,
        robots: list[_Robot],
        candidates: list[int],
        taus: list[float],
        needs: list[float],
        starts: list[float],
        reachable: list[bool],
        direct_ok: set[tuple[int, int]],
    ) -> int:
        """Test 4 of :func:`upper_bound`: the most candidates that fit the robots' time.

        A task no robot can reach from the depot in time gets only the units robots carry
        now; when one robot alone can bring them, that robot must go there first (its return
        to the depot is delayed, its carried units are used up): the cases of which such
        tasks complete are enumerated (up to ``_MAX_LOOSE`` of them; any more are counted
        as completable, forcing nothing).
        """
        carrying = [k for k, rob in enumerate(robots) if not rob[4] and rob[1] > 0]
        loose = [m for m in range(len(candidates)) if not reachable[m]]
        delays = {
            (k, m): robots[k][5][i + 1] + robots[k][6][i] - robots[k][5][0]
            for k in carrying
            for m, i in enumerate(candidates)
            if (k, i) in direct_ok
        }
        jobs = [m for m in range(len(candidates)) if reachable[m]]
        fixed = loose[:_MAX_LOOSE]
        relaxed = len(loose) - len(fixed)
        best = 0
        for mask in range((1 << len(fixed)) - 1, -1, -1):
            taken = [m for j, m in enumerate(fixed) if mask >> j & 1]
            if len(taken) + relaxed + len(jobs) <= best:
                continue
            late = [0.0] * len(robots)  # forced delay of each robot's return to the depot, s
            spare = [rob[1] for rob in robots]  # carried units not used up by forced tasks
            feasible = True
            for m in taken:
                servers = [k for k in carrying if (k, m) in delays]
                if len(servers) == 1:
                    k = servers[0]
                    late[k] = max(late[k], delays[k, m])
                    spare[k] -= needs[m]
                    feasible = feasible and spare[k] >= 0
            if feasible:
                count = len(taken) + relaxed
                count += self._machine(
                    robots, candidates, taus, needs, starts, late, spare, delays, jobs
                )
                best = max(best, count)
        return best

    def _machine(
        self,
        robots: list[_Robot],
        candidates: list[int],
        taus: list[float],
        needs: list[float],
        starts: list[float],
        late: list[float],
        spare: list[float],
        delays: dict[tuple[int, int], float],
        jobs: list[int],
    ) -> int:
        """Moore-Hodgson on the tasks ``jobs`` (indices into ``candidates``, deadline order):
        processing time u_i w_i, deadline the robots' pooled time budget B(tau_i)."""
        if not jobs:
            return 0
        begin = [starts[k] + late[k] for k in range(len(robots))]  # first trip from the depot
        rates = []
        for m in jobs:
            i, d = candidates[m], taus[m]
            rate = math.inf
            for k, rob in enumerate(robots):
                if rob[8][i] and begin[k] + rob[6][i] <= d:
                    rate = min(rate, 2.0 * rob[6][i] / rob[3])
            rates.append(rate if rate < math.inf else 0.0)
        budget = [0.0] * len(jobs)
        for k, rob in enumerate(robots):
            payload, at_depot, out, round_ok = spare[k], rob[4], rob[6], rob[8]
            far = -math.inf
            gain = -math.inf
            free = 0.0
            for n, m in enumerate(jobs):
                i, d = candidates[m], taus[m]
                if round_ok[i] and begin[k] + out[i] <= d and out[i] > far:
                    far = out[i]
                if not at_depot and (k, m) in delays:
                    saved = payload * rates[n]
                    free = max(free, saved)
                    gain = max(gain, saved - max(0.0, delays[k, m] - late[k]))
                room = max(0.0, d - begin[k] + far) if far > -math.inf else 0.0
                budget[n] += max(room + max(0.0, gain), free)
        for n in range(len(jobs) - 2, -1, -1):  # ties: the budget of the whole group
            if taus[jobs[n]] == taus[jobs[n + 1]]:
                budget[n] = budget[n + 1]
        chosen: list[float] = []
        load = 0.0
        eps_t = self.eps_t
        for n, m in enumerate(jobs):
            w = rates[n] * needs[m]
            heapq.heappush(chosen, -w)
            load += w
            if load > budget[n] * (1.0 + _RELATIVE_TOLERANCE) + eps_t:
                load += heapq.heappop(chosen)
        return len(chosen)


#: What the bound reads of one active robot (see ``_Bound.__call__``).
_Robot = tuple[
    float,
    float,
    float,
    float,
    bool,
    list[float],
    list[float],
    list[float],
    list[bool],
    list[float],
]


class _Trips:
    """Test 3 of :func:`upper_bound` on one state: can every task of a set complete, counting
    whole trips?

    Every trip from the depot that brings units to task j lasts at least 2 d(0, j) / v and
    carries at most C. Take the tasks due by tau, the farthest first: the units of the k
    farthest, less what carried units can cover of them, need at least n_k = ceil(units /
    C) trips, each at least a round trip to the k-th farthest; so the i-th longest trip lasts
    at least g_i, read off the n_k. A robot's trips follow one another from its first depot
    visit on, and its last one due by tau only has to get there: the trips' time is at most
    the sum over the robots that can make one of (tau - start) plus one one-way leg each; so
    sum_i g_i (2 - [i <= robots]) must fit in the sum of (tau - start). A robot that uses its
    carried units reaches the depot no earlier than after its cheapest detour through a task;
    one that does not frees no units: both cases are tried for every robot that carries some.
    """

    def __init__(
        self,
        bound: _Bound,
        robots: list[_Robot],
        candidates: list[int],
        taus: list[float],
        needs: list[float],
        starts: list[float],
        reachable: list[bool],
        direct_ok: set[tuple[int, int]],
    ) -> None:
        self.robots, self.candidates, self.taus, self.needs = robots, candidates, taus, needs
        self.reachable = reachable
        self.eps_t = bound.eps_t
        self.capacity = max(rob[3] for rob in robots)
        self.fastest = [
            min((rob[6][i] for rob in robots if rob[8][i]), default=math.inf) for i in candidates
        ]
        # A robot that carries units either keeps them (they cover nothing) or takes them to
        # the tasks of its trip before its first depot visit, whose largest detour D (s) is
        # at least one of a few levels L_1 < L_2 < ...: in the case L_i <= D < L_{i+1}, its
        # depot visit is delayed by L_i and its units cover only tasks of detour < L_{i+1}.
        options: list[list[tuple[int, float, float, list[bool]]]] = []
        for k, rob in enumerate(robots):
            if rob[4] or rob[1] <= 0:
                continue
            travel, out = rob[5], rob[6]
            detour = [
                max(0.0, travel[i + 1] + out[i] - travel[0]) if (k, i) in direct_ok else math.inf
                for i in candidates
            ]
            levels = sorted({d for d in detour if d < math.inf})
            if not levels:
                continue
            if len(levels) > _MAX_LEVELS:  # keep the smallest and a spread of the others
                step = (len(levels) - 1) / (_MAX_LEVELS - 1)
                levels = sorted({levels[round(j * step)] for j in range(_MAX_LEVELS)})
            ways = [(k, 0.0, 0.0, [False] * len(candidates))]  # keeps its units
            for j, level in enumerate(levels):
                below = levels[j + 1] if j + 1 < len(levels) else math.inf
                ways.append((k, level, rob[1], [d < below for d in detour]))
            options.append(ways)
        self.cases: list[tuple[list[float], list[tuple[float, list[bool]]]]] = []
        for combo in itertools.product(*options):
            begin = list(starts)
            held = []
            for k, delay, units, ok in combo:
                begin[k] += delay
                if units > 0:
                    held.append((units, ok))
            self.cases.append((begin, held))

    def all_fit(self, members: Sequence[int]) -> bool:
        """Whether every task of ``members`` (indices into the candidates, deadline order)
        may complete; False is proven."""
        loose = sum(self.needs[m] for m in members if not self.reachable[m])
        for begin, held in self.cases:
            carried = sum(units for units, _ in held) - loose
            if carried >= 0 and self._margin(members, begin, held, carried, 0.0) >= 0.0:
                return True
        return False

    def slack(self, members: Sequence[int]) -> float:
        """How much time (s) the whole-trip test of ``all_fit`` has to spare in its best
        case (negative: it fails): a measure of how comfortably ``members`` may complete,
        which orders the search's branches (it proves nothing)."""
        loose = sum(self.needs[m] for m in members if not self.reachable[m])
        best = -math.inf
        for begin, held in self.cases:
            carried = sum(units for units, _ in held) - loose
            if carried >= 0:
                best = max(best, self._margin(members, begin, held, carried, best))
        return best

    def _margin(
        self,
        members: Sequence[int],
        begin: list[float],
        held: list[tuple[float, list[bool]]],
        carried: float,
        stop: float,
    ) -> float:
        """The least time to spare (s) over the deadlines in one case; it stops at the
        first deadline with less than ``stop`` to spare."""
        robots, candidates, taus, needs = self.robots, self.candidates, self.taus, self.needs
        capacity, fastest = self.capacity, self.fastest
        due = [m for m in members if self.reachable[m]]
        first = []  # per robot: the first of ``due`` it can reach from the depot in time
        for k, rob in enumerate(robots):
            out, round_ok, start = rob[6], rob[8], begin[k]
            found = len(due)
            for n, m in enumerate(due):
                i = candidates[m]
                if round_ok[i] and start + out[i] <= taus[m]:
                    found = n
                    break
            first.append(found)
        scale = 1.0 + _RELATIVE_TOLERANCE
        order: list[tuple[float, int]] = []  # the tasks due so far, farthest first
        margin = math.inf
        for n, m in enumerate(due):
            bisect.insort(order, (-fastest[m], m))
            if n + 1 < len(due) and taus[due[n + 1]] == taus[m]:
                continue  # ties: check the whole group at once
            tau = taus[m]
            windows = [tau - begin[k] for k in range(len(robots)) if first[k] <= n]
            fleet = len(windows)
            cost = 0.0
            trips = 0
            units = 0.0
            lengths: list[float] = []  # the trips' least one-way lengths, longest first (s)
            near = [0.0] * len(held)  # units of the tasks so far each carrying robot reaches
            for minus, j in order:
                units += needs[j]
                cover = 0.0
                for h, (amount, ok) in enumerate(held):
                    if ok[j]:
                        near[h] += needs[j]
                    cover += amount if amount < near[h] else near[h]
                left = units - (carried if carried < cover else cover)
                if left > 0:
                    needed = math.ceil(left / capacity - 1e-9)
                    while trips < needed:
                        cost -= minus if trips < fleet else 2.0 * minus
                        lengths.append(-minus)
                        trips += 1
            margin = min(margin, sum(windows) * scale + self.eps_t - cost)
            if (
                margin >= 0.0
                and fleet > 1
                and trips > 1
                and not _pack(lengths, windows, self.eps_t)
            ):
                return -math.inf
            if margin < stop:
                return margin
        return margin


def _pack(lengths: list[float], windows: list[float], eps: float) -> bool:
    """Whether trips of these least one-way lengths (s, longest first) can be shared out
    among robots with these time windows (s): a robot's trips take twice their lengths but
    its longest may be its last, which only has to get there."""
    count = len(windows)
    limit = [w * (1.0 + _RELATIVE_TOLERANCE) + eps for w in windows]
    # First the greedy answer: each trip, longest first, to the robot with most room left.
    total = [0.0] * count
    longest = [0.0] * count
    for g in lengths:
        best, room = -1, -math.inf
        for k in range(count):
            left = limit[k] - 2.0 * (total[k] + g) + (longest[k] or g)
            if left >= 0.0 and left > room:
                best, room = k, left
        if best < 0:
            break
        total[best] += g
        longest[best] = longest[best] or g
    else:
        return True
    # Otherwise every way of sharing them out (robots alike are tried once).
    total = [0.0] * count
    longest = [0.0] * count

    def place(i: int) -> bool:
        if i == len(lengths):
            return True
        g = lengths[i]
        tried = set()
        for k in range(count):
            here = (limit[k], total[k], longest[k])
            if here in tried:
                continue  # a robot just like one tried already
            tried.add(here)
            top = longest[k] or g
            if 2.0 * (total[k] + g) - top <= limit[k]:
                before = total[k], longest[k]
                total[k], longest[k] = total[k] + g, top
                if place(i + 1):
                    return True
                total[k], longest[k] = before
        return False

    return place(0)


def _visits(slack: float, cycle: float) -> float:
    """floor(slack / cycle) for slack >= 0 (visits that still fit), at most 1e6; cycle may be
    +inf (no reload possible: 0) or 0 (a task at the depot: unlimited)."""
    if cycle <= 0.0:
        return 1e6
    return min(float(math.floor(slack / cycle)), 1e6)


def upper_bound(state: State) -> int:
    """An upper bound on the tasks any continuation of ``state`` completes (plain MRTA-CT).

    It is the tasks fully reserved so far (they complete: docs/problem.md, 1.5) plus the most
    of the other tasks that can pass four tests. What they rest on, for a robot r at its
    destination p, arriving at t with range R and payload c left (capacity C, full range
    R_max, speed v; d the distances):

    - *Direct trips are fastest.* By the triangle inequality, any future visit of r to task i
      lands no earlier than t + d(p, i) / v if r does not pass the depot first, and no earlier
      than t + (d(p, 0) + d(0, i)) / v if it does (waiting only delays). A trip from the depot
      through task j and back lasts at least 2 d(0, j) / v.
    - *Range.* A visit with no depot before it needs d(p, i) + d(i, 0) <= R (there and home);
      a visit on a trip from the depot needs 2 d(0, i) <= R_max.
    - *Load.* Units carried now (c) are all r has before its next depot visit; every trip from
      the depot carries at most C. A visit reserves min(payload, unreserved), so two visits of
      r to i that both bring units have a reload in between.
    - A task completes only if its whole unreserved demand is reserved by visits that land by
      its deadline (docs/problem.md, 1.3).

    The tests, each a necessary condition on the set S of tasks that complete:

    1. *Reach.* Counting the visits each robot alone could still make to task i by its
       deadline, the units all robots together could bring must cover its demand.
    2. *Units.* The units S needs are at most what the robots carry plus C per trip from the
       depot that can still reach a task by the last deadline (those trips start at the next
       depot visit and are at least two depot-to-nearest-task legs apart): S holds at most as
       many tasks as the smallest demands that fit in that total.
    3. *Whole trips* (when only "every remaining task completes" would beat the value to beat;
       also "all but one"). For the tasks due by tau, the farthest first, the units of the k
       farthest, less what carried units can cover of them, need n_k = ceil(units / C) trips
       from the depot, each at least a round trip to the k-th farthest: the i-th longest trip
       lasts at least some g_i. A robot's trips follow one another from its next depot visit
       (b_r) on, and only its last trip due by tau need not come back, so the trips it makes
       satisfy 2 sum(g) - max(g) <= tau - b_r: the g_i must be shared out among the robots so
       (checked exactly, over every way of sharing). A robot that takes carried units to tasks
       reaches the depot later by at least the detour of the farthest-off of them: the cases
       "keeps its units" and "detour in [L_j, L_j+1), covering only tasks of detour < L_j+1"
       are enumerated for each robot that carries units, and S fails only if every case does.
    4. *Time on one machine.* Charging a unit brought to task i from the depot 2 d(0, i) /
       (v C) (a trip lasts at least that per unit it carries), the tasks of S due by tau need
       no more time than the robots have from their next depot visits to tau, plus one one-way
       leg each and what carried units save (less the detour they cost); the largest such S,
       over these nested deadline constraints, is Moore-Hodgson's maximum of on-time jobs. A
       task no robot can reach from the depot in time gets only carried units: when one robot
       alone can bring them, that robot's return is delayed (the cases are enumerated).

    Every time and range comparison allows a relative 1e-9, so rounding in the simulator's float
    sums (which may break the triangle inequality in the last digit) never makes the bound too
    small. tests/test_exact.py checks it against exhaustive enumeration at every decision point.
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

    def search(self, state: State, robot: int, cap: int, bound: int | None = None) -> int:
        """An upper bound on the tasks the best continuation of ``state`` completes (exact
        when the subtree was searched to the end); improves the incumbent on the way.

        ``cap``: an upper bound of the parent (it bounds every child too); ``bound``: the
        state's own bound if already computed."""
        self.nodes += 1
        if self.stopped is None:
            if self.nodes >= self.max_nodes:
                self.stopped = "node limit"
            elif self.clock() > self.deadline:
                self.stopped = "time limit"
        key = state_key(state)
        known = self.memo.get(key)
        if known is not None and known <= self.best:
            return known
        reserved = int(np.count_nonzero(state.task_unreserved == 0))
        if bound is None:
            bound = self.bound(state, self.best)
        bound = min(bound, cap)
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
        # Every branch is played to its next choice and bounded first; the promising ones are
        # searched first: highest bound, then most time to spare, then BiG-MRTA's order.
        result = reserved
        branches = []
        for k, action in enumerate(actions):
            child = state if k == len(actions) - 1 else state.copy()
            self.problem.step(child, robot, action)
            following = self.advance(child)
            if following is None:  # the episode ends: a leaf
                value = int(np.count_nonzero(child.task_unreserved == 0))
                if value > self.best:
                    self.path.append((robot, action))
                    self.improve(value)
                    self.path.pop()
                result = max(result, value)
                continue
            child_bound = min(bound, self.bound(child, self.best, slack=True))
            if child_bound <= self.best:
                self.nodes += 1
                result = max(result, child_bound)
                continue
            branches.append((-child_bound, -self.bound.slack, k, child, following, action))
        branches.sort(key=lambda branch: branch[:3])
        skipped = False
        for minus, _, _, child, following, action in branches:
            if self.best >= bound or self.stopped is not None:
                skipped = True
                break
            self.path.append((robot, action))
            value = self.search(child, following, bound, -minus)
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
    if time_limit is not None and (
        isinstance(time_limit, bool)
        or not isinstance(time_limit, (int, float))
        or not time_limit > 0
    ):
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
