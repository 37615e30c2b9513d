"""Routes: replay a fixed route plan (an external solver's) under mrta's rules.

``Allocator("routes", solution="C201R0.25.sol")``, ``mrta run --allocator routes --option
routes.solution=FILE``. The plan is a VRPLIB ``.sol`` or a JSON list of routes (task numbers,
0 = back to the depot to reload; ``mrta.instances.read_routes``), or a folder holding one plan
per scenario (``NAME.sol`` or ``NAME.routes.json`` for the scenario ``NAME``). Robot r follows
route r; robots beyond the plan's routes have nothing to do.

At each decision of robot r (docs/optimality.md, "Route plans", gives the reasons):

- at the depot, the next trip (the plan's tasks up to its next 0) starts only once every task
  of it is released: until then r waits at the depot (a chosen wait, docs/problem.md section
  3.2: it wakes at the next event, a release included), exactly as a multi-trip plan with
  release dates departs only when its trip's goods are at the depot;
- the next task of the plan is taken when it is feasible now;
- a 0 of the plan, or the end of the plan, sends r to the depot (at the depot: nothing to do);
- a task of the plan that is not released while r is away from the depot sends r home first
  (the trip is cut there and goes on from the depot once the task is released);
- a task that no wait can make feasible (fully reserved by another robot, its deadline out of
  reach, out of range) is skipped with a RuntimeWarning and kept in ``skipped``; with
  ``on_infeasible="error"`` it is refused (ValueError).

The rules decide the rest: a robot whose payload is spent (a trip over the capacity) or that has
nothing feasible is sent to the depot without being asked (a forced move), and its plan goes on
from there; a robot whose plan is done waits at the depot until nothing is left to do and then
retires under the usual rule. The replay reads the deciding robot's node, its row of the
feasibility mask and ``task_released``: it peeks at nothing unreleased.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mrta.hookspecs import Register, hookimpl
from mrta.instances import check_routes, read_routes
from mrta.interfaces import DEPOT, Policy, TransportState
from mrta.problems.collective_transport import CollectiveTransport


class RoutePlan(Policy[TransportState]):
    """Replays a fixed route plan (robot r follows route r).

    Args:
        solution: a plan file (VRPLIB ``.sol`` or JSON list of routes), or a folder of plans
            named after the scenarios (``NAME.sol``, else ``NAME.routes.json``).
        routes: the routes themselves (lists of task numbers, 0 = depot), instead of a file.
        on_infeasible: what a step that no wait can make feasible does: ``"skip"`` (default:
            warn, record it in ``skipped`` and go on with the plan) or ``"error"`` (ValueError).

    Attributes:
        skipped: the steps skipped in the last episode: ``{"robot", "task", "time", "why"}``.
    """

    benchmark = False  # needs a plan: not in the default `mrta benchmark` set

    name = "routes"
    label = "Routes"  # how reports name it
    problems = ("collective-transport",)

    def __init__(
        self,
        solution: Path | None = None,
        routes: Sequence[Sequence[int]] | None = None,
        on_infeasible: Literal["skip", "error"] = "skip",
    ) -> None:
        if (solution is None) == (routes is None):
            raise ValueError(
                "give the plan: solution=FILE (a VRPLIB .sol or a JSON list of routes, or a "
                "folder of NAME.sol plans) or routes=[[task, ...], ...]"
                + (", not both" if solution is not None else "")
            )
        if on_infeasible not in ("skip", "error"):
            raise ValueError(f"on_infeasible: {on_infeasible!r} must be 'skip' or 'error'")
        self.on_infeasible = on_infeasible
        self.folder: Path | None = None
        self.routes: list[list[int]] | None = None
        if routes is not None:
            self.routes = check_routes(routes, "routes")
        else:
            assert solution is not None
            path = Path(os.fspath(solution))
            if path.is_dir():
                self.folder = path
            else:
                self.routes = read_routes(path)
        self.skipped: list[dict[str, Any]] = []
        self._plan: list[list[int]] = []
        self._next: list[int] = []

    def __repr__(self) -> str:
        if self.folder is not None:
            return f"RoutePlan(solution={str(self.folder)!r})"
        return f"RoutePlan({len(self.routes or [])} routes)"

    def plan_for(self, scenario: Any) -> list[list[int]]:
        """The routes played on ``scenario`` (from the folder by its name, when one was given)."""
        if self.routes is not None:
            return self.routes
        assert self.folder is not None
        name = getattr(scenario, "name", "")
        for candidate in (f"{name}.sol", f"{name}.routes.json"):
            path = self.folder / candidate
            if name and path.is_file():
                return read_routes(path)
        raise ValueError(
            f"solution: no plan {name or '(unnamed scenario)'}.sol or "
            f"{name or 'NAME'}.routes.json in {self.folder}"
        )

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        """Bind the plan to ``scenario``: ValueError if it has more routes than robots or a task
        number beyond N_T."""
        plan = check_routes(self.plan_for(scenario), "routes", n_tasks=scenario.n_tasks)
        if len(plan) > scenario.n_robots:
            raise ValueError(
                f"routes: the plan has {len(plan)} routes but the scenario has "
                f"{scenario.n_robots} robots (robot r follows route r)"
            )
        self._plan = [list(route) for route in plan]
        self._plan += [[] for _ in range(scenario.n_robots - len(plan))]
        self._next = [0] * scenario.n_robots
        self.skipped = []

    def decide(self, state: TransportState, robot: int) -> int:
        """The plan's next step for ``robot`` (see the module docstring)."""
        plan, k = self._plan[robot], self._next[robot]
        at_depot = int(state.robot_node[robot]) == DEPOT
        while k < len(plan):
            step = plan[k]
            if step == DEPOT:
                k += 1
                if not at_depot:
                    self._next[robot] = k
                    return DEPOT  # back to reload, as planned
                continue  # already there
            task = step - 1
            released = state.task_released
            if at_depot:
                trip = plan[k : plan.index(DEPOT, k) if DEPOT in plan[k:] else len(plan)]
                if not all(released[i - 1] for i in trip):
                    self._next[robot] = k
                    return DEPOT  # wait at the depot until the whole trip is released
            if state.feasible[robot, task]:
                self._next[robot] = k + 1
                return step
            if not released[task]:  # away from the depot: cut the trip, wait at the depot
                self._next[robot] = k
                return DEPOT
            self._skip(state, robot, step)
            k += 1
        self._next[robot] = k
        return DEPOT  # the plan is done: home, or wait there

    def _skip(self, state: TransportState, robot: int, step: int) -> None:
        why = _why(state, robot, step - 1)
        where = f"robot {robot} at t={state.time:.6g}: task {step} of its route"
        if self.on_infeasible == "error":
            raise ValueError(f"{where} is infeasible ({why})")
        self.skipped.append({"robot": robot, "task": step, "time": float(state.time), "why": why})
        warnings.warn(f"routes: {where} is skipped ({why})", RuntimeWarning, stacklevel=2)


#: The rules whose explanations the replayer reports (routes plays collective transport only).
_RULES = CollectiveTransport()


def _why(state: TransportState, robot: int, task: int) -> str:
    """Why task ``task`` (0-based) is infeasible for ``robot`` now: the Problem's own reason."""
    return _RULES.why_infeasible(state, robot, task + 1)  # type: ignore[arg-type]


@hookimpl
def register_policies(register: Register) -> None:
    register("routes", RoutePlan)
