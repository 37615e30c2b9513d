"""MRTA Collective Transport (MRTA-CT): the rules, in one place (docs/problem.md, section 1).

An event-driven simulator over arrays. Nodes are numbered as actions: 0 is the depot and
``i`` (1..N_T) is task ``i - 1`` of the scenario. Distances are computed once per scenario.

A robot in transit is described as it will be on arrival at its destination: ``robot_node``
is its destination, ``robot_next_time`` its arrival (= next decision) time, ``robot_range``
and ``robot_payload`` what it will have left on arrival (restored to full for a trip to the
depot). The deciding robot has just arrived, so its values are its current ones.

Feasibility (robot ``r`` deciding at its arrival time ``t_r`` at node ``p``, task ``i``)::

    unreserved_i > 0  and  payload_r > 0  and  not retired_r
    and  t_r + d(p, i) / v <= deadline_i                  (arrival before the deadline)
    and  d(p, i) + d(i, depot) <= range_r                 (it can always get home)

The mask depends only on each robot's own arrival state and the tasks' unreserved demand, never
on the clock, so it is kept up to date incrementally: after a decision only the deciding
robot's row (and, when a task becomes fully reserved, that task's column) changes. Every such
change is stamped (``State.version``, ``State.changed_since``) so that incentives can update
their own per-edge buffers incrementally too (see ``mrta_plugins.bigmrta``).

The variants (docs/problem.md, section 3) are opt-in scenario fields; without them every line
below runs exactly as for plain MRTA-CT. Per-robot capacity, range and speed replace the fleet's.
Releases and failures are *events*, processed in time order with the robots' decisions (an event
at time t before any decision at t). A task exists for the robots only once released: before,
its column is False and its ``arrival`` / ``range_margin`` entries are hidden (+inf / -inf); a
release computes its column for every robot. A failure stops a robot for good and hands the
demand of a delivery it had not landed back to the task (feasibility grows again: the task's
column is recomputed and stamped). Robots waiting at the depot wake at the next event of any
kind; what the state shows of a waiting robot (``robot_next_time``) uses only what is known at
the decision (the other robots' decision times), never a future release or failure time.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from mrta.hookspecs import Register, hookimpl
from mrta.interfaces import DEPOT, Problem
from mrta.memory import check_fits
from mrta.scenario import Scenario


def _readonly(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


class State:
    """The MRTA-CT state seen by a deciding robot. Every array is a read-only view.

    Attributes:
        scenario: the Scenario.
        dist: (N_T + 1, N_T + 1) distances between nodes (0 = depot), km.
        time: the current decision time, s.
        robot: the robot deciding now (-1 before the first and after the last decision).
        robot_node: (N_R,) destination node of each robot (0 = depot).
        robot_xy: (N_R, 2) destination location of each robot, km.
        robot_range: (N_R,) range left on arrival at the destination, km.
        robot_payload: (N_R,) payload left on arrival (after its delivery), units of demand.
        robot_next_time: (N_R,) arrival = next decision time, s.
        robot_retired: (N_R,) bool, retired robots take no more decisions.
        robot_failed: (N_R,) bool, robots known to have failed (their failure time has come).
        task_released: (N_T,) bool, tasks released by now (all True without releases);
            nothing of an unreleased task may be used (docs/problem.md, section 3).
        task_unreserved: (N_T,) demand not yet reserved by any robot, units.
        task_delivered: (N_T,) demand delivered so far (landed), units.
        arrival: (N_R, N_T) time robot r would reach task i if it went there next, s.
        range_margin: (N_R, N_T) range r would have left at the depot after serving i next, km.
        feasible: (N_R, N_T) bool feasibility mask (see the module docstring).
        version: a counter that grows whenever a row or column of ``arrival``,
            ``range_margin`` or ``feasible`` changes (see ``changed_since``).
    """

    def __init__(self, scenario: Scenario) -> None:
        n_t, n_r = scenario.n_tasks, scenario.n_robots
        self.scenario = scenario
        self.n_tasks, self.n_robots = n_t, n_r
        self.node_xy = _readonly(scenario.node_xy())
        dist = scenario.distances()
        dist.flags.writeable = False
        self.dist = dist
        self._home = dist[1:, DEPOT]  # d(i, depot), km
        # One fleet speed: travel times once per scenario; per-robot speeds: per row (the
        # same divisions, so the same floats).
        self._speed = scenario.robot_speed
        self._travel_time: np.ndarray | None = (
            dist / scenario.speed if not isinstance(scenario.speed, np.ndarray) else None
        )  # s
        self.time = 0.0
        self.robot = -1
        self._node = np.zeros(n_r, dtype=np.int64)
        self._xy = np.repeat(scenario.depot[None, :], n_r, axis=0)
        self._range = np.array(scenario.robot_range, dtype=np.float64)
        self._payload = np.array(scenario.robot_capacity, dtype=np.int64)
        self._next_time = np.zeros(n_r, dtype=np.float64)
        self._retired = np.zeros(n_r, dtype=bool)
        self._target = np.full(n_r, -1, dtype=np.int64)  # task being delivered to, -1 none
        self._load = np.zeros(n_r, dtype=np.int64)  # what lands there on arrival
        self._unreserved = scenario.demand.astype(np.int64).copy()
        self._delivered = np.zeros(n_t, dtype=np.int64)
        self._arrival = np.empty((n_r, n_t), dtype=np.float64)
        self._margin = np.empty((n_r, n_t), dtype=np.float64)
        self._feasible = np.zeros((n_r, n_t), dtype=bool)
        # Change stamps: the version at which each robot row / task column last changed.
        self._version = 0
        self._row_version = np.zeros(n_r, dtype=np.int64)
        self._col_version = np.zeros(n_t, dtype=np.int64)
        # The next decision time of each robot, +inf once retired (what next_robot scans).
        # It differs from the visible robot_next_time only for a robot waiting at the depot
        # that an event (a release or a failure) wakes before the time the state shows.
        self._queue_time = np.zeros(n_r, dtype=np.float64)
        # Events (releases and failures): sorted, with a pointer to the next unprocessed one.
        release = scenario.task_release
        self._events = scenario.release is not None or scenario.failure is not None
        self._released = release <= 0.0
        later = np.flatnonzero(~self._released)
        self._release_order = later[np.argsort(release[later], kind="stable")]
        self._next_release = 0
        failure = scenario.robot_failure
        fails = np.flatnonzero(np.isfinite(failure))
        self._failure_order = fails[np.argsort(failure[fails], kind="stable")]
        self._next_failure = 0
        self._failed = np.zeros(n_r, dtype=bool)
        self._waiting = np.zeros(n_r, dtype=bool)  # waiting at the depot (an event wakes it)
        self._parked = np.zeros(n_r, dtype=bool)  # forced wait at the depot: until an event
        self._event_reward = 0.0  # reward of events (returned demand) not yet collected
        self.robot_node = _readonly(self._node)
        self.robot_xy = _readonly(self._xy)
        self.robot_range = _readonly(self._range)
        self.robot_payload = _readonly(self._payload)
        self.robot_next_time = _readonly(self._next_time)
        self.robot_retired = _readonly(self._retired)
        self.robot_failed = _readonly(self._failed)
        self.task_released = _readonly(self._released)
        self.task_unreserved = _readonly(self._unreserved)
        self.task_delivered = _readonly(self._delivered)
        self.arrival = _readonly(self._arrival)
        self.range_margin = _readonly(self._margin)
        self.feasible = _readonly(self._feasible)
        for r in range(n_r):
            self._update_row(r)

    # ---- copies ---------------------------------------------------------------------------------
    _SHARED: ClassVar[tuple[str, ...]] = (
        "scenario",
        "n_tasks",
        "n_robots",
        "node_xy",
        "dist",
        "_home",
        "_speed",
        "_travel_time",
        "_release_order",
        "_failure_order",
    )
    _VIEWS: ClassVar[dict[str, str]] = {
        "robot_node": "_node",
        "robot_xy": "_xy",
        "robot_range": "_range",
        "robot_payload": "_payload",
        "robot_next_time": "_next_time",
        "robot_retired": "_retired",
        "robot_failed": "_failed",
        "task_released": "_released",
        "task_unreserved": "_unreserved",
        "task_delivered": "_delivered",
        "arrival": "_arrival",
        "range_margin": "_margin",
        "feasible": "_feasible",
    }

    def copy(self, *, known_only: bool = False) -> State:
        """An independent copy to play ahead from (a planner's what-if), O(N_R N_T).

        With ``known_only`` the copy knows only what an allocator may know now (docs/problem.md,
        section 3): tasks not released yet are never released in it and no future failure
        happens, so a rollout from it uses nothing that is not yet known. Playing the copy
        never changes this state. Incremental incentives see a new object and recompute.
        """
        new = object.__new__(State)
        for key, value in self.__dict__.items():
            if key in self._SHARED or key in self._VIEWS:
                continue
            new.__dict__[key] = value.copy() if isinstance(value, np.ndarray) else value
        for key in self._SHARED:
            new.__dict__[key] = self.__dict__[key]
        for view, array in self._VIEWS.items():
            new.__dict__[view] = _readonly(new.__dict__[array])
        if known_only and self._events:
            new._next_release = self._release_order.size
            new._next_failure = self._failure_order.size
            # A waiting robot's wake time may be a future event's: in the copy it wakes when
            # the state shows (what is known), a parked one now (it then retires).
            waiting = new._waiting & ~new._parked & ~new._retired & ~new._failed
            new._queue_time[waiting] = np.maximum(new._next_time[waiting], new.time)
            parked = new._parked & ~new._retired & ~new._failed
            new._queue_time[parked] = new.time
        return new

    # ---- derived, read-only ----------------------------------------------------------------
    @property
    def task_xy(self) -> np.ndarray:
        """(N_T, 2) task locations, km."""
        return self.scenario.task_xy

    @property
    def deadline(self) -> np.ndarray:
        """(N_T,) task deadlines, s."""
        return self.scenario.deadline

    @property
    def demand(self) -> np.ndarray:
        """(N_T,) task demand, units."""
        return self.scenario.demand

    @property
    def depot(self) -> np.ndarray:
        """(2,) depot location, km."""
        return self.scenario.depot

    @property
    def version(self) -> int:
        """The change counter: grows whenever a row or column of the per-edge arrays changes."""
        return self._version

    def changed_since(self, version: int) -> tuple[np.ndarray, np.ndarray]:
        """(robots, tasks) whose row / column of ``arrival``, ``range_margin`` or ``feasible``
        changed after ``version`` (an earlier value of ``self.version``); sorted int arrays.

        A task's column changes as a whole when it becomes fully reserved (its column of
        ``feasible`` turns False) and, with the variants, when it is released or a failed robot
        hands demand back (the column is recomputed); every other change is a robot's row.
        """
        return (
            (self._row_version > version).nonzero()[0],
            (self._col_version > version).nonzero()[0],
        )

    def completed(self) -> np.ndarray:
        """(N_T,) bool: tasks whose whole demand has been delivered (so far)."""
        return self._delivered >= self.scenario.demand

    def completion_rate(self) -> float:
        """Fraction of tasks completed so far (the episode's objective at the end)."""
        return float(self.completed().mean())

    # ---- the one place feasibility is computed -----------------------------------------
    def _update_row(self, r: int) -> None:
        """Recompute robot r's arrival times, range margins and feasibility row."""
        self._version += 1
        self._row_version[r] = self._version
        node = self._node[r]
        if self._travel_time is not None:
            np.add(self._next_time[r], self._travel_time[node, 1:], out=self._arrival[r])
        else:
            np.divide(self.dist[node, 1:], self._speed[r], out=self._arrival[r])
            self._arrival[r] += self._next_time[r]
        np.subtract(self._range[r], self.dist[node, 1:], out=self._margin[r])
        self._margin[r] -= self._home
        row = self._feasible[r]
        if self._events:
            hidden = ~self._released
            self._arrival[r, hidden] = np.inf
            self._margin[r, hidden] = -np.inf
            if self._failed[r] or self._parked[r]:
                row[:] = False
                return
        if self._retired[r] or self._payload[r] <= 0:
            row[:] = False
            return
        np.less_equal(self._arrival[r], self.scenario.deadline, out=row)
        row &= self._margin[r] >= 0.0
        row &= self._unreserved > 0

    def _update_column(self, task: int) -> None:
        """Recompute task ``task``'s column of ``arrival``, ``range_margin`` and ``feasible``
        for every robot (a release, or demand handed back by a failed robot)."""
        self._version += 1
        self._col_version[task] = self._version
        node = self._node
        i = task + 1
        travel = (
            self.dist[node, i] / self._speed
            if self._travel_time is None
            else (self._travel_time[node, i])
        )
        self._arrival[:, task] = self._next_time + travel
        self._margin[:, task] = (self._range - self.dist[node, i]) - self._home[task]
        if not self._released[task]:
            self._arrival[:, task] = np.inf
            self._margin[:, task] = -np.inf
            self._feasible[:, task] = False
            return
        col = self._arrival[:, task] <= self.scenario.deadline[task]
        col &= self._margin[:, task] >= 0.0
        col &= self._payload > 0
        col &= ~(self._retired | self._failed | self._parked)
        col &= self._unreserved[task] > 0
        self._feasible[:, task] = col

    def next_event_time(self) -> float:
        """The time of the next release or failure not yet processed (+inf if none), s.

        The simulator's own knowledge: never shown to allocators (docs/problem.md, section 3).
        """
        t = np.inf
        if self._next_release < self._release_order.size:
            t = float(self.scenario.task_release[self._release_order[self._next_release]])
        if self._next_failure < self._failure_order.size:
            t = min(t, float(self.scenario.robot_failure[self._failure_order[self._next_failure]]))
        return t


class CollectiveTransport(Problem[State]):
    """The ``collective-transport`` Problem: MRTA-CT exactly as docs/problem.md, section 1 says."""

    name = "collective-transport"

    def reset(self, scenario: Scenario) -> State:
        """Every robot at the depot at t = 0 with full payload and range."""
        if not isinstance(scenario, Scenario):
            raise TypeError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
        check_fits(scenario.n_tasks, scenario.n_robots)
        return State(scenario)

    def next_robot(self, state: State) -> int | None:
        """Advance to the next robot that decides: process the events (releases, failures)
        due by then, land its delivery, retire it if it can do nothing more.

        A robot at the depot with nothing feasible retires, unless a release or a failure is
        still to come: then it is returned with no choice, and its move (action 0) is a forced
        wait until that event (docs/problem.md, section 3).
        """
        while True:
            r = int(np.argmin(state._queue_time))  # ties: lowest index
            time = float(state._queue_time[r])
            if time == np.inf:  # every robot has retired (or failed): later events change nothing
                state.robot = -1
                return None
            if state._events and state.next_event_time() <= time:
                self._process_event(state)
                continue
            state.time = time
            target = state._target[r]
            if target >= 0:
                state._delivered[target] += state._load[r]
                state._target[r] = -1
                state._load[r] = 0
            if state._events and (state._next_time[r] != time or state._parked[r]):
                # Woken before the time the state showed, or by the event it waited for.
                state._parked[r] = False
                state._next_time[r] = time
                state._update_row(r)
            if (
                state._node[r] == DEPOT
                and not state._feasible[r].any()
                and (not state._events or state.next_event_time() == np.inf)
            ):
                self._retire(state, r)
                continue
            state.robot = r
            return r

    def _process_event(self, state: State) -> None:
        """The next release or failure, at its time (before any decision at that time)."""
        scenario = state.scenario
        t_release = t_failure = np.inf
        if state._next_release < state._release_order.size:
            t_release = float(scenario.task_release[state._release_order[state._next_release]])
        if state._next_failure < state._failure_order.size:
            t_failure = float(scenario.robot_failure[state._failure_order[state._next_failure]])
        if t_failure <= t_release:  # a failure first: an arrival at exactly phi lands
            robot = int(state._failure_order[state._next_failure])
            state._next_failure += 1
            state.time = max(state.time, t_failure)
            self._fail(state, robot, t_failure)
        else:
            task = int(state._release_order[state._next_release])
            state._next_release += 1
            state.time = max(state.time, t_release)
            state._released[task] = True
            state._update_column(task)
        self._wake(state, state.time)

    def _fail(self, state: State, robot: int, t: float) -> None:
        if state._retired[robot] or state._failed[robot]:
            return
        target = int(state._target[robot])
        if target >= 0:
            if state._queue_time[robot] <= t:  # arrives at or before phi: it lands
                state._delivered[target] += state._load[robot]
            else:  # the delivery never lands: its demand goes back to the task
                if state._unreserved[target] == 0:
                    state._event_reward -= 1.0 / state.n_tasks  # no longer fully reserved
                state._unreserved[target] += state._load[robot]
            state._target[robot] = -1
            state._load[robot] = 0
        state._failed[robot] = True
        state._parked[robot] = state._waiting[robot] = False
        state._queue_time[robot] = np.inf
        state._feasible[robot] = False
        state._version += 1
        state._row_version[robot] = state._version
        if target >= 0 and state._unreserved[target] > 0:
            state._update_column(target)

    @staticmethod
    def _wake(state: State, t: float) -> None:
        """Robots waiting at the depot wake at an event: they decide at ``t``."""
        waiting = state._waiting & ~state._retired & ~state._failed
        for r in np.flatnonzero(waiting & (state._queue_time >= t)).tolist():
            state._queue_time[r] = t
            state._parked[r] = False
            state._next_time[r] = t
            state._update_row(r)

    def collect_reward(self, state: State) -> float:
        """Reward earned by events since the last call: -1/N_T for each fully reserved task a
        failed robot handed demand back to (so that an episode's return stays its completion
        rate); always 0 without failures."""
        reward, state._event_reward = state._event_reward, 0.0
        return reward

    def has_choice(self, state: State, robot: int) -> bool:
        """False when the only thing ``robot`` can do is go to the depot."""
        return bool(state._feasible[robot].any())

    def step(self, state: State, robot: int, action: int) -> tuple[dict[str, Any] | None, float]:
        """Apply ``robot``'s decision ``action`` (0 = depot, i = task i).

        Returns the trace record ``{"time", "robot", "action", "delivered", "arrival"}`` (None
        when the robot retires instead: waiting at the depot with no later robot to wait for)
        and the reward: 1/N_T when the decision fully reserves a task (which then completes by
        its deadline), else 0.

        Raises:
            ValueError: ``robot`` is not the deciding robot or ``action`` is not feasible.
        """
        if robot != state.robot:
            raise ValueError(f"robot {robot}: it is robot {state.robot}'s turn to decide")
        action = self.check_action(state, robot, action)
        if state._events:
            state._waiting[robot] = False
        t = state.time
        node = int(state._node[robot])
        reward = 0.0
        delivered = 0
        shown = None  # the next decision time the state shows, if not the arrival
        if action == DEPOT:
            if node == DEPOT:
                if not state._events:
                    # Wait for the next later decision of another robot (retired ones are at
                    # +inf; the deciding robot itself is at t).
                    queue = state._queue_time
                    arrival = float(np.min(queue, where=queue > t, initial=np.inf))
                    if arrival == np.inf:
                        self._retire(state, robot)
                        return None, 0.0
                else:
                    arrival, shown = self._wait(state, robot, t)
                    if arrival == np.inf:
                        self._retire(state, robot)
                        return None, 0.0
                    state._waiting[robot] = True
            else:
                arrival = t + self._travel(state, robot, node, DEPOT)
            state._range[robot] = state.scenario.robot_range[robot]
            state._payload[robot] = state.scenario.robot_capacity[robot]
        else:
            task = action - 1
            delivered = int(min(state._payload[robot], state._unreserved[task]))
            state._payload[robot] -= delivered
            state._unreserved[task] -= delivered
            state._range[robot] -= state.dist[node, action]
            state._target[robot] = task
            state._load[robot] = delivered
            arrival = float(state._arrival[robot, task])
            if state._unreserved[task] == 0:
                state._feasible[:, task] = False
                state._version += 1
                state._col_version[task] = state._version
                reward = 1.0 / state.n_tasks
        state._node[robot] = action
        state._xy[robot] = state.node_xy[action]
        state._next_time[robot] = arrival if shown is None else shown
        state._queue_time[robot] = arrival
        state._update_row(robot)
        record = {
            "time": t,
            "robot": robot,
            "action": action,
            "delivered": delivered,
            "arrival": arrival,
        }
        return record, reward

    @staticmethod
    def _travel(state: State, robot: int, a: int, b: int) -> float:
        """Travel time of ``robot`` from node ``a`` to node ``b``, s."""
        if state._travel_time is not None:
            return float(state._travel_time[a, b])
        return float(state.dist[a, b] / state._speed[robot])

    @staticmethod
    def _wait(state: State, robot: int, t: float) -> tuple[float, float]:
        """(when ``robot`` waiting at the depot at ``t`` wakes, what the state shows).

        Nothing feasible (a forced wait): it parks until the next release or failure (+inf:
        none, it retires) and the state shows ``t``. A chosen wait: the next later event of
        any kind (another active robot's decision time, a release, a failure); the state
        shows the next later decision time of another robot as the state shows them (known
        now), or ``t`` when there is none.
        """
        event = state.next_event_time()
        if not state._feasible[robot].any():
            if event < np.inf:
                state._parked[robot] = True
            return event, t
        queue = state._queue_time
        arrival = min(float(np.min(queue, where=queue > t, initial=np.inf)), event)
        active = ~(state._retired | state._failed | state._parked)
        shown = state._next_time
        known = float(np.min(shown, where=(shown > t) & active, initial=np.inf))
        return arrival, known if known < np.inf else t

    def why_infeasible(self, state: State, robot: int, action: int) -> str:
        """A human-readable reason why task ``action`` is infeasible for ``robot``."""
        task = action - 1
        if state._retired[robot]:
            return "the robot has retired"
        if state._failed[robot]:
            return "the robot has failed"
        if not state._released[task]:
            return "the task is not released yet"
        if state._unreserved[task] <= 0:
            return "its demand is already reserved"
        if state._payload[robot] <= 0:
            return "the robot's payload is empty"
        if state._arrival[robot, task] > state.scenario.deadline[task]:
            return (
                f"it would arrive at {state._arrival[robot, task]:.6g} s, after its deadline "
                f"{state.scenario.deadline[task]:.6g} s"
            )
        return (
            f"the trip there and home needs "
            f"{state._range[robot] - state._margin[robot, task]:.4f} km but only "
            f"{state._range[robot]:.4f} km of range is left"
        )

    @staticmethod
    def _retire(state: State, robot: int) -> None:
        state._retired[robot] = True
        state._queue_time[robot] = np.inf
        state._feasible[robot] = False
        state._version += 1
        state._row_version[robot] = state._version


@hookimpl
def register_problems(register: Register) -> None:
    register("collective-transport", CollectiveTransport)
