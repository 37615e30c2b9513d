"""Standard instances in: VRPLIB files (VRPTW, multi-trip VRPTW with release dates) as scenarios.

The mapping (docs/optimality.md, "Standard instances", says why each choice keeps the best-known
routes feasible)::

    client i (node i + 1 of the file)  -> task i (action i)
    DEMAND_SECTION                     -> tasks.demand (as given: integers >= 1)
    TIME_WINDOW_SECTION, close         -> tasks.deadline
    RELEASE_TIME_SECTION               -> tasks.release (scenario format 2; all zero: none)
    CAPACITY                           -> robots.capacity
    VEHICLES, or the routes of --solution -> robots.count
    speed                              -> 1 distance unit per time unit
    range                              -> 2 x max_i (deadline_i + d(i, depot)): never binds
    service times, ready times (window opens), the depot's window, reload depots -> dropped

Units are the file's own: a distance unit for km, a time unit for s (speed 1), units of demand.
Distances are Euclidean on ``NODE_COORD_SECTION`` (``EDGE_WEIGHT_TYPE: EUC_2D``), unrounded.

Route plans (``read_routes``): a VRPLIB ``.sol`` (``Route #k: i j 0 k ...``, clients numbered
1..N_T, ``0`` inside a route a return to the depot to reload) or a JSON list of routes (lists of
task numbers, 0 = depot; or an object ``{"routes": [...]}``). Route ``r`` is robot ``r``'s.

>>> from mrta.instances import from_vrplib, shipped_instance
>>> scenario = from_vrplib(shipped_instance("C201R0.25"))
>>> scenario.n_tasks, scenario.n_robots, scenario.capacity
(100, 8, 100)
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mrta.files import read_json
from mrta.scenario import MAX_MAGNITUDE, Scenario

#: The folder of the shipped instances (package data).
DATA = Path(__file__).resolve().parent / "data" / "vrplib"
#: The instances shipped with mrta (package data ``mrta/data/vrplib``), each with its
#: best-known solution beside it (``NAME.sol``).
SHIPPED = ("C1_10_1", "C201R0.25", "R201R0.5", "RC201R0.75")
#: The range of an imported scenario is this factor times the longest trip any feasible plan can
#: make (a deadline plus the way home): far from binding, yet of the scenario's magnitude.
RANGE_FACTOR = 2.0
#: Robot speed of an imported scenario: one distance unit per time unit.
SPEED = 1.0
#: Edge weight types whose distances are Euclidean on the coordinates (mrta's own metric).
_EUCLIDEAN = ("EUC_2D",)


def shipped_instance(name: str) -> Path:
    """The path of a shipped instance (``"C201R0.25"``; see ``SHIPPED``); ValueError otherwise."""
    if name not in SHIPPED:
        raise ValueError(
            f"instance {name!r} is not shipped with mrta; shipped: {', '.join(SHIPPED)}"
        )
    return DATA / f"{name}.vrp"


def shipped_solution(name: str) -> Path:
    """The path of a shipped instance's best-known solution (``NAME.sol``)."""
    return shipped_instance(name).with_suffix(".sol")


@dataclass(frozen=True)
class ImportedInstance:
    """What ``import_vrplib`` read.

    Attributes:
        scenario: the scenario (named after the instance's ``NAME``).
        routes: the routes of the solution given (robot r follows route r), else None.
        dropped: the fields of the file that the scenario leaves out (each only relaxes it).
        vehicles: the file's ``VEHICLES`` (None when absent).
    """

    scenario: Scenario
    routes: list[list[int]] | None = None
    dropped: tuple[str, ...] = field(default=())
    vehicles: int | None = None


def from_vrplib(
    path: str | os.PathLike[str],
    solution: str | os.PathLike[str] | Sequence[Sequence[int]] | None = None,
) -> Scenario:
    """The scenario of a VRPLIB instance (see the module docstring for the mapping).

    Args:
        path: the ``.vrp`` file.
        solution: a solution (a ``.sol`` or JSON route file, or the routes themselves): N_R is
            then its number of routes instead of ``VEHICLES``.

    Raises:
        ValueError: the file cannot be read or a field cannot be mapped (naming it).
    """
    return import_vrplib(path, solution).scenario


def import_vrplib(
    path: str | os.PathLike[str],
    solution: str | os.PathLike[str] | Sequence[Sequence[int]] | None = None,
) -> ImportedInstance:
    """Read a VRPLIB instance (and optionally a solution) into an :class:`ImportedInstance`."""
    path = Path(path)
    data = read_vrplib(path)
    routes = None
    if solution is not None:
        routes = (
            read_routes(solution)
            if isinstance(solution, (str, os.PathLike))
            else check_routes(solution, "routes")
        )
    try:
        return convert_vrplib(data, routes, name=_name(data, path))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def read_vrplib(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The fields of a VRPLIB instance file (``vrplib.read_instance``), or one ValueError."""
    import vrplib

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such instance file")
    try:
        data = vrplib.read_instance(path, compute_edge_weights=False)
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read: {exc}") from None
    except Exception as exc:  # the parser's own errors: RuntimeError, ValueError, IndexError ...
        raise ValueError(f"{path}: not a VRPLIB instance ({type(exc).__name__}: {exc})") from None
    if not data:
        raise ValueError(f"{path}: not a VRPLIB instance (no fields)")
    return dict(data)


def convert_vrplib(
    data: Mapping[str, Any], routes: Sequence[Sequence[int]] | None = None, *, name: str = ""
) -> ImportedInstance:
    """Map the fields of a read VRPLIB instance (``read_vrplib``) to a scenario.

    ValueError names the VRPLIB field (``CAPACITY``, ``DEMAND_SECTION``, ...) that is missing
    or cannot be mapped.
    """
    kind = data.get("edge_weight_type")
    if kind is not None and str(kind).upper() not in _EUCLIDEAN:
        raise ValueError(
            f"EDGE_WEIGHT_TYPE: {kind!r} is not supported: mrta measures Euclidean distances on "
            f"the coordinates ({', '.join(_EUCLIDEAN)})"
        )
    xy = _table(data, "node_coord", "NODE_COORD_SECTION", columns=2)
    n_nodes = xy.shape[0]
    if n_nodes < 2:
        raise ValueError("NODE_COORD_SECTION: needs the depot and at least one client")
    dimension = data.get("dimension")
    if dimension is not None and _integer("DIMENSION", dimension) != n_nodes:
        raise ValueError(f"NODE_COORD_SECTION: has {n_nodes} nodes but DIMENSION is {dimension!r}")
    depots = np.asarray(data.get("depot", [0])).ravel()
    if depots.size != 1 or int(depots[0]) != 0:
        shown = (depots + 1).tolist()
        raise ValueError(
            f"DEPOT_SECTION: {shown} is not supported: mrta needs one depot, the first node (1)"
        )
    n_tasks = n_nodes - 1
    demand = _table(data, "demand", "DEMAND_SECTION", rows=n_nodes)[1:]
    for i in np.flatnonzero((demand < 1) | (demand != np.round(demand))).tolist()[:1]:
        raise ValueError(
            f"DEMAND_SECTION: client {i + 1} (node {i + 2}) has demand {demand[i]:g}; an mrta "
            "task needs an integer demand >= 1"
        )
    if "capacity" not in data:
        raise ValueError("CAPACITY: missing from the instance")
    capacity = _integer("CAPACITY", data["capacity"])
    if capacity < 1:
        raise ValueError(f"CAPACITY: {capacity} must be an integer >= 1")
    if "time_window" not in data:
        raise ValueError(
            "TIME_WINDOW_SECTION: missing from the instance; mrta tasks need deadlines (VRPTW)"
        )
    window = _table(data, "time_window", "TIME_WINDOW_SECTION", rows=n_nodes, columns=2)
    deadline = window[1:, 1]
    for i in np.flatnonzero(deadline <= 0).tolist()[:1]:
        raise ValueError(
            f"TIME_WINDOW_SECTION: client {i + 1} (node {i + 2}) closes at {deadline[i]:g}; an "
            "mrta deadline must be > 0"
        )
    release = None
    if "release_time" in data:
        release = _table(data, "release_time", "RELEASE_TIME_SECTION", rows=n_nodes)[1:]
        for i in np.flatnonzero((release < 0) | (release >= deadline)).tolist()[:1]:
            raise ValueError(
                f"RELEASE_TIME_SECTION: client {i + 1} (node {i + 2}) is released at "
                f"{release[i]:g}; it must be >= 0 and before its window closes ({deadline[i]:g})"
            )
        if not release.any():
            release = None
    vehicles = None
    if "vehicles" in data:
        vehicles = _integer("VEHICLES", data["vehicles"])
        if vehicles < 1:
            raise ValueError(f"VEHICLES: {vehicles} must be an integer >= 1")
    if routes is not None:
        routes = check_routes(routes, "solution", n_tasks=n_tasks)
        if not routes:
            raise ValueError("solution: has no routes")
        n_robots = len(routes)
    elif vehicles is not None:
        n_robots = vehicles
    else:
        raise ValueError("VEHICLES: missing from the instance; give a solution to count its routes")
    home = np.hypot(*(xy[1:] - xy[0]).T)  # d(i, depot)
    longest = float(np.max(deadline + home))
    robot_range = min(RANGE_FACTOR * longest, MAX_MAGNITUDE)
    if robot_range < longest * (1.0 + 1e-9):
        raise ValueError(
            f"TIME_WINDOW_SECTION: windows closing at up to {float(deadline.max()):g} need a "
            f"range above the scenario limit {MAX_MAGNITUDE:g}"
        )
    scenario = Scenario(
        depot=xy[0],
        task_xy=xy[1:],
        demand=demand.astype(np.int64),
        deadline=deadline,
        n_robots=n_robots,
        capacity=capacity,
        range=robot_range,
        speed=SPEED,
        name=name,
        release=release,
    )
    return ImportedInstance(scenario, routes, _dropped(data, window), vehicles)


def _dropped(data: Mapping[str, Any], window: np.ndarray) -> tuple[str, ...]:
    """The fields present in the file that the scenario leaves out."""
    out = []
    service = data.get("service_time")
    if service is not None and np.any(np.asarray(service, dtype=float) != 0):
        out.append("SERVICE_TIME")
    if np.any(window[1:, 0] > 0):
        out.append("TIME_WINDOW_SECTION opens (ready times)")
    out.append("TIME_WINDOW_SECTION of the depot (the horizon)")
    for key in data:
        if key in _MAPPED or key in ("service_time", "time_window"):
            continue
        out.append(key.upper() + ("_SECTION" if isinstance(data[key], np.ndarray) else ""))
    return tuple(out)


_MAPPED = {
    "name",
    "comment",
    "type",
    "dimension",
    "edge_weight_type",
    "node_coord",
    "demand",
    "capacity",
    "vehicles",
    "release_time",
    "depot",
}


def _name(data: Mapping[str, Any], path: Path) -> str:
    name = str(data.get("name") or path.stem).strip() or path.stem
    return re.sub(r"[^A-Za-z0-9._-]", "_", name)


def _integer(field_name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{field_name}: {value!r} must be an integer")
    number = float(value)
    if not math.isfinite(number) or number != int(number) or abs(number) > MAX_MAGNITUDE:
        raise ValueError(f"{field_name}: {value!r} must be an integer")
    return int(number)


def _table(
    data: Mapping[str, Any],
    key: str,
    section: str,
    *,
    rows: int | None = None,
    columns: int | None = None,
) -> np.ndarray:
    """A numeric section as a float array of ``rows`` x ``columns`` (1-D without columns)."""
    if key not in data:
        raise ValueError(f"{section}: missing from the instance")
    try:
        table = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{section}: must hold numbers, one row per node") from None
    want = 1 if columns is None else 2
    if table.ndim != want or (columns is not None and table.shape[1] != columns):
        what = "one number" if columns is None else f"{columns} numbers"
        raise ValueError(f"{section}: must hold {what} per node (after the node index)")
    if rows is not None and table.shape[0] != rows:
        raise ValueError(f"{section}: has {table.shape[0]} rows but there are {rows} nodes")
    if not np.all(np.isfinite(table)) or np.any(np.abs(table) > MAX_MAGNITUDE):
        raise ValueError(f"{section}: values must be finite, |value| <= {MAX_MAGNITUDE:g}")
    return table


# ---- route plans ---------------------------------------------------------------------------
def read_routes(path: str | os.PathLike[str]) -> list[list[int]]:
    """The routes of a plan file: a VRPLIB ``.sol`` or a JSON list of routes.

    A route is a list of task numbers (1..N_T, the clients of the VRPLIB file) where 0 is the
    depot (a return to reload). Route r is robot r's. ValueError names the file and the route.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such route file")
    if path.suffix.lower() == ".json":
        data = read_json(path)
        if isinstance(data, Mapping):
            if "routes" not in data:
                raise ValueError(f"{path}: routes: missing (a list of routes)")
            data = data["routes"]
        where = f"{path}: routes"
    else:
        import vrplib

        try:
            data = vrplib.read_solution(path).get("routes", [])
        except (OSError, UnicodeDecodeError) as exc:
            raise ValueError(f"{path}: cannot be read: {exc}") from None
        except Exception as exc:  # "Route #1: a b" with a non-integer, ...
            raise ValueError(
                f"{path}: not a VRPLIB solution ({type(exc).__name__}: {exc})"
            ) from None
        if not data:
            raise ValueError(f"{path}: not a VRPLIB solution (no 'Route #k: ...' line)")
        where = f"{path}: Route"
    return check_routes(data, where)


def check_routes(
    routes: object, where: str = "routes", *, n_tasks: int | None = None
) -> list[list[int]]:
    """``routes`` as a list of lists of ints >= 0 (<= ``n_tasks`` when given), or ValueError."""
    if not isinstance(routes, (list, tuple)):
        raise ValueError(f"{where}: {type(routes).__name__} must be a list of routes")
    out = []
    for r, route in enumerate(routes):
        label = f"{where} #{r + 1}" if where.endswith("Route") else f"{where}[{r}]"
        if not isinstance(route, (list, tuple, np.ndarray)):
            raise ValueError(f"{label}: {route!r} must be a list of task numbers (0 = depot)")
        steps = []
        for step in list(route):
            if isinstance(step, (bool, np.bool_)) or not isinstance(step, (int, np.integer)):
                raise ValueError(f"{label}: {step!r} is not a task number (0 = depot)")
            if step < 0 or (n_tasks is not None and step > n_tasks):
                bound = f"1..{n_tasks}" if n_tasks is not None else ">= 1"
                raise ValueError(f"{label}: task {step} is not a task number {bound} (0 = depot)")
            steps.append(int(step))
        out.append(steps)
    return out
