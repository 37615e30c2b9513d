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
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mrta.hookspecs import hookimpl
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
        self._travel_time = dist / scenario.speed  # s
        self.time = 0.0
        self.robot = -1
        self._node = np.zeros(n_r, dtype=np.int64)
        self._xy = np.repeat(scenario.depot[None, :], n_r, axis=0)
        self._range = np.full(n_r, scenario.range, dtype=np.float64)
        self._payload = np.full(n_r, scenario.capacity, dtype=np.int64)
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
        self._queue_time = np.zeros(n_r, dtype=np.float64)
        self.robot_node = _readonly(self._node)
        self.robot_xy = _readonly(self._xy)
        self.robot_range = _readonly(self._range)
        self.robot_payload = _readonly(self._payload)
        self.robot_next_time = _readonly(self._next_time)
        self.robot_retired = _readonly(self._retired)
        self.task_unreserved = _readonly(self._unreserved)
        self.task_delivered = _readonly(self._delivered)
        self.arrival = _readonly(self._arrival)
        self.range_margin = _readonly(self._margin)
        self.feasible = _readonly(self._feasible)
        for r in range(n_r):
            self._update_row(r)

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

        A task's column changes as a whole only when it becomes fully reserved (its column of
        ``feasible`` turns False); every other change is a robot's row.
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
        np.add(self._next_time[r], self._travel_time[node, 1:], out=self._arrival[r])
        np.subtract(self._range[r], self.dist[node, 1:], out=self._margin[r])
        self._margin[r] -= self._home
        row = self._feasible[r]
        if self._retired[r] or self._payload[r] <= 0:
            row[:] = False
            return
        np.less_equal(self._arrival[r], self.scenario.deadline, out=row)
        row &= self._margin[r] >= 0.0
        row &= self._unreserved > 0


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
        """Land the next arriving robot's delivery; retire it if it can do nothing more."""
        while True:
            r = int(np.argmin(state._queue_time))  # ties: lowest index
            time = float(state._queue_time[r])
            if time == np.inf:  # every robot has retired
                state.robot = -1
                return None
            state.time = time
            target = state._target[r]
            if target >= 0:
                state._delivered[target] += state._load[r]
                state._target[r] = -1
                state._load[r] = 0
            if state._node[r] == DEPOT and not state._feasible[r].any():
                self._retire(state, r)
                continue
            state.robot = r
            return r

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
        t = state.time
        node = int(state._node[robot])
        reward = 0.0
        delivered = 0
        if action == DEPOT:
            if node == DEPOT:
                # Wait for the next later decision of another robot (retired ones are at +inf;
                # the deciding robot itself is at t).
                queue = state._queue_time
                arrival = float(np.min(queue, where=queue > t, initial=np.inf))
                if arrival == np.inf:
                    self._retire(state, robot)
                    return None, 0.0
            else:
                arrival = t + float(state._travel_time[node, DEPOT])
            state._range[robot] = state.scenario.range
            state._payload[robot] = state.scenario.capacity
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
        state._next_time[robot] = arrival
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

    def why_infeasible(self, state: State, robot: int, action: int) -> str:
        """A human-readable reason why task ``action`` is infeasible for ``robot``."""
        task = action - 1
        if state._retired[robot]:
            return "the robot has retired"
        if state._unreserved[task] <= 0:
            return "its demand is fully reserved"
        if state._payload[robot] <= 0:
            return "the robot's payload is empty"
        if state._arrival[robot, task] > state.scenario.deadline[task]:
            return (
                f"arrival {state._arrival[robot, task]:.3f} s is after the deadline "
                f"{state.scenario.deadline[task]:.3f} s"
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
def register_problems(register: Any) -> None:
    register("collective-transport", CollectiveTransport)
