"""Scenarios of MRTA Collective Transport: arrays, a seeded generator, file I/O and validation.

Units: locations in km, deadlines in s, demand and payload in (integer) units of demand,
range in km, speed in km/s.

The file format (``mrta-scenario/1``) is JSON::

    {"format": "mrta-scenario/1", "depot": [x, y],
     "tasks": {"x": [...], "y": [...], "demand": [...], "deadline": [...]},
     "robots": {"count": N, "capacity": C, "range": R, "speed": v}}

``mrta-scenario/2`` is ``/1`` plus the optional variant fields (docs/problem.md, section 3):
``robots.capacity``, ``robots.range``, ``robots.speed`` may be lists of N_R numbers (a mixed
fleet), ``tasks.release`` a list of N_T release times (s, 0 <= release < deadline) and
``robots.failure`` a list of N_R failure times (s, > 0, or null: never). A scenario with no
variant field is written as ``/1``, byte for byte as before.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.distance import cdist

from mrta.files import read_json, write_json

SCENARIO_FORMAT = "mrta-scenario/1"
#: The Problem a scenario is played under unless it names another (the file key ``problem``).
DEFAULT_PROBLEM = "collective-transport"
#: The format of a scenario with at least one variant field.
SCENARIO_FORMAT_2 = "mrta-scenario/2"
FORMATS = (SCENARIO_FORMAT, SCENARIO_FORMAT_2)
#: The variant fields, by their name in the file.
VARIANT_FIELDS = (
    "robots.capacity",
    "robots.range",
    "robots.speed",
    "tasks.release",
    "robots.failure",
)

#: Largest absolute coordinate (km), deadline (s), demand, range (km) a scenario may hold:
#: far beyond any real use, small enough that every sum and product stays finite.
MAX_MAGNITUDE = 1e9
#: Largest number of tasks or robots a scenario file may declare.
MAX_COUNT = 1_000_000


def _fail(name: str, value: object, why: str) -> ValueError:
    text = repr(value)
    if len(text) > 80:
        text = text[:77] + "..."
    return ValueError(f"{name}: {text} {why}")


def number_field(
    name: str, value: object, *, positive: bool = False, integer: bool = False
) -> float:
    """One finite real number from a JSON value; booleans and strings are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _fail(name, value, "must be a number")
    try:
        number = float(value)
    except OverflowError:  # an int beyond the float range
        raise _fail(name, value, f"is out of range (|value| <= {MAX_MAGNITUDE:g})") from None
    if not math.isfinite(number):
        raise _fail(name, value, "must be finite")
    if abs(number) > MAX_MAGNITUDE:
        raise _fail(name, value, f"is out of range (|value| <= {MAX_MAGNITUDE:g})")
    if integer and number != int(number):
        raise _fail(name, value, "must be an integer")
    if positive and number <= 0:
        raise _fail(name, value, "must be > 0")
    return number


def _vector(
    name: str, values: object, *, positive: bool = False, integer: bool = False, unit: str = ""
) -> np.ndarray:
    """A 1-D float array from a list (or array) of numbers, each checked and named by index."""
    if isinstance(values, np.ndarray):
        if values.ndim != 1:
            raise _fail(name, values.shape, "must be a list of numbers (1-D)")
        items: list[Any] = values.tolist()
    elif isinstance(values, (list, tuple)):
        items = list(values)
    else:
        raise _fail(name, values, "must be a list of numbers")
    if len(items) > MAX_COUNT:
        raise _fail(name, f"<{len(items)} values>", f"is too long (at most {MAX_COUNT})")
    out = np.empty(len(items), dtype=np.float64)
    for i, value in enumerate(items):
        where = f"{name}[{i}]"
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise _fail(where, value, "must be a number")
        try:
            number = float(value)
        except OverflowError:  # an int beyond the float range
            raise _fail(where, value, f"is out of range (|value| <= {MAX_MAGNITUDE:g})") from None
        if not math.isfinite(number):
            raise _fail(where, value, "must be finite")
        if abs(number) > MAX_MAGNITUDE:
            raise _fail(where, value, f"is out of range (|value| <= {MAX_MAGNITUDE:g})")
        if integer and number != int(number):
            raise _fail(where, value, f"{unit} must be an integer".strip())
        if positive and number <= 0:
            raise _fail(where, value, f"{unit} must be > 0".strip())
        out[i] = number
    return out


def _fleet(
    name: str, value: object, n_robots: int, *, integer: bool = False, unit: str = ""
) -> tuple[float | np.ndarray, np.ndarray]:
    """A fleet value: one number for every robot, or a list of N_R numbers (per robot).

    Returns (the value as given: a float or a read-only array, the (N_R,) per-robot array).
    """
    if isinstance(value, (list, tuple, np.ndarray)):
        per_robot = _vector(name, value, positive=True, integer=integer, unit=unit)
        if per_robot.size != n_robots:
            raise ValueError(
                f"{name}: has {per_robot.size} values but robots.count is {n_robots}; give one "
                "number for the whole fleet or one per robot"
            )
        per_robot.flags.writeable = False
        return per_robot, per_robot
    number = number_field(name, value, positive=True, integer=integer)
    per_robot = np.full(n_robots, number)
    per_robot.flags.writeable = False
    return number, per_robot


def _float_array(name: str, value: object) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(name, value, "must be an array of numbers") from None


@dataclass(frozen=True, eq=False)
class Scenario:
    """One MRTA-CT instance: a depot, N_T tasks and N_R robots.

    Attributes:
        depot: (2,) depot location, km.
        task_xy: (N_T, 2) task locations, km.
        demand: (N_T,) int64 task demand (workload), units of demand, >= 1.
        deadline: (N_T,) float64 task deadlines, s, > 0.
        n_robots: number of robots N_R >= 1.
        capacity: robot payload capacity C_max, units of demand (integer >= 1): one number for
            the fleet, or a list of N_R (a mixed fleet; stored as a read-only array).
        range: robot range Delta_max, km, > 0: one number or N_R.
        speed: robot speed, km/s, > 0: one number or N_R.
        release: None (every task known at t = 0) or (N_T,) release times, s,
            0 <= release < deadline: task i is unknown before release[i].
        failure: None (no robot fails) or (N_R,) failure times, s, > 0, inf (null in files)
            for a robot that never fails.
        problem: the registered Problem that plays it (default ``collective-transport``;
            the file key ``problem``, written only when it is another).

    The per-robot and per-task views (``robot_capacity``, ``robot_range``, ``robot_speed``,
    ``robot_failure``, ``task_release``) exist whether or not a variant field was given.
    Constructing one validates every field; arrays are stored read-only.
    """

    depot: np.ndarray
    task_xy: np.ndarray
    demand: np.ndarray
    deadline: np.ndarray
    n_robots: int
    capacity: Any = 6
    range: Any = 4.0
    speed: Any = 0.01
    name: str = field(default="", compare=False)
    release: np.ndarray | None = None
    failure: np.ndarray | None = None
    problem: str = DEFAULT_PROBLEM
    # Derived in __post_init__ (read-only arrays, whether or not a variant field was given):
    robot_capacity: np.ndarray = field(init=False, repr=False, compare=False)
    robot_range: np.ndarray = field(init=False, repr=False, compare=False)
    robot_speed: np.ndarray = field(init=False, repr=False, compare=False)
    task_release: np.ndarray = field(init=False, repr=False, compare=False)
    robot_failure: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        depot = _vector("depot", _float_array("depot", self.depot).ravel())
        if depot.shape != (2,):
            raise _fail("depot", self.depot, "must be [x, y]")
        xy = _float_array("task_xy", self.task_xy)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise _fail("task_xy", xy.shape, "must have shape (N_T, 2)")
        if xy.shape[0] == 0:
            raise ValueError("tasks: a scenario needs at least one task")
        x = _vector("tasks.x", xy[:, 0])
        y = _vector("tasks.y", xy[:, 1])
        demand = _vector("tasks.demand", self.demand, positive=True, integer=True, unit="demand")
        deadline = _vector("tasks.deadline", self.deadline, positive=True, unit="deadline (s)")
        n_tasks = len(x)
        for name, arr in (("tasks.demand", demand), ("tasks.deadline", deadline)):
            if len(arr) != n_tasks:
                raise ValueError(
                    f"{name}: has {len(arr)} values but tasks.x has {n_tasks}; "
                    "every task list must have one value per task"
                )
        n_robots = number_field("robots.count", self.n_robots, positive=True, integer=True)
        if n_robots > MAX_COUNT:
            raise _fail("robots.count", self.n_robots, f"is too large (at most {MAX_COUNT})")
        n_r = int(n_robots)
        capacity, robot_capacity = _fleet(
            "robots.capacity", self.capacity, n_r, integer=True, unit="capacity"
        )
        rng, robot_range = _fleet("robots.range", self.range, n_r, unit="range (km)")
        speed, robot_speed = _fleet("robots.speed", self.speed, n_r, unit="speed (km/s)")
        robot_capacity = robot_capacity.astype(np.int64)
        robot_capacity.flags.writeable = False
        if not isinstance(self.problem, str) or not self.problem:
            raise _fail("problem", self.problem, "must be a Problem's name (a non-empty string)")
        release = self._release(self.release, deadline)
        failure = self._failure(self.failure, n_r)
        task_xy = np.stack([x, y], axis=1)
        arrays = {
            "depot": depot,
            "task_xy": task_xy,
            "demand": demand.astype(np.int64),
            "deadline": deadline,
        }
        for key, arr in arrays.items():
            arr.flags.writeable = False
            object.__setattr__(self, key, arr)
        object.__setattr__(self, "n_robots", n_r)
        object.__setattr__(
            self, "capacity", int(capacity) if isinstance(capacity, float) else robot_capacity
        )
        object.__setattr__(self, "range", rng)
        object.__setattr__(self, "speed", speed)
        object.__setattr__(self, "release", release)
        object.__setattr__(self, "failure", failure)
        object.__setattr__(self, "robot_capacity", robot_capacity)
        object.__setattr__(self, "robot_range", robot_range)
        object.__setattr__(self, "robot_speed", robot_speed)
        zeros = np.zeros(len(x))
        zeros.flags.writeable = False
        object.__setattr__(self, "task_release", zeros if release is None else release)
        never = np.full(n_r, np.inf)
        never.flags.writeable = False
        object.__setattr__(self, "robot_failure", never if failure is None else failure)

    @staticmethod
    def _release(value: object, deadline: np.ndarray) -> np.ndarray | None:
        if value is None:
            return None
        release = _vector("tasks.release", value, unit="release (s)")
        if release.size != deadline.size:
            raise ValueError(
                f"tasks.release: has {release.size} values but tasks.x has {deadline.size}; "
                "every task list must have one value per task"
            )
        for i in np.flatnonzero((release < 0) | (release >= deadline)).tolist()[:1]:
            raise _fail(
                f"tasks.release[{i}]",
                float(release[i]),
                f"must be >= 0 and < the task's deadline {float(deadline[i])!r} s",
            )
        release.flags.writeable = False
        return release

    @staticmethod
    def _failure(value: object, n_robots: int) -> np.ndarray | None:
        if value is None:
            return None
        if isinstance(value, np.ndarray):
            items: list[Any] = value.tolist()
        elif isinstance(value, (list, tuple)):
            items = list(value)
        else:
            raise _fail("robots.failure", value, "must be a list of N_R numbers or nulls")
        if len(items) != n_robots:
            raise ValueError(
                f"robots.failure: has {len(items)} values but robots.count is {n_robots}; give "
                "one failure time (s) or null per robot"
            )
        out = np.empty(n_robots)
        for r, item in enumerate(items):
            if item is None or (isinstance(item, float) and item == math.inf):
                out[r] = math.inf
            else:
                out[r] = number_field(f"robots.failure[{r}]", item, positive=True)
        out.flags.writeable = False
        return out

    @property
    def variant_fields(self) -> tuple[str, ...]:
        """The variant fields this scenario has (file names; empty for a plain scenario)."""
        present = []
        for name, value in (
            ("robots.capacity", self.capacity),
            ("robots.range", self.range),
            ("robots.speed", self.speed),
        ):
            if isinstance(value, np.ndarray):
                present.append(name)
        if self.release is not None:
            present.append("tasks.release")
        if self.failure is not None:
            present.append("robots.failure")
        return tuple(present)

    @property
    def n_tasks(self) -> int:
        """Number of tasks N_T."""
        return int(self.task_xy.shape[0])

    def node_xy(self) -> np.ndarray:
        """(N_T + 1, 2) locations in action order: row 0 the depot, row i task i - 1 (km)."""
        return np.vstack([self.depot[None, :], self.task_xy])

    def distances(self) -> np.ndarray:
        """(N_T + 1, N_T + 1) Euclidean distances between depot and tasks, km (node order)."""
        xy = self.node_xy()
        return cdist(xy, xy)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return (
            np.array_equal(self.depot, other.depot)
            and np.array_equal(self.task_xy, other.task_xy)
            and np.array_equal(self.demand, other.demand)
            and np.array_equal(self.deadline, other.deadline)
            and self.n_robots == other.n_robots
            and self.problem == other.problem
            and self.variant_fields == other.variant_fields
            and np.array_equal(self.robot_capacity, other.robot_capacity)
            and np.array_equal(self.robot_range, other.robot_range)
            and np.array_equal(self.robot_speed, other.robot_speed)
            and np.array_equal(self.task_release, other.task_release)
            and np.array_equal(self.robot_failure, other.robot_failure)
        )

    __hash__ = None  # type: ignore[assignment]

    # ---- file format -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The JSON object of this scenario: ``mrta-scenario/1``, or ``/2`` with variants."""
        data = self._dict_v1()
        if self.problem != DEFAULT_PROBLEM:
            data["problem"] = self.problem
        if not self.variant_fields:
            return data
        data["format"] = SCENARIO_FORMAT_2
        robots, tasks = data["robots"], data["tasks"]
        for key in ("capacity", "range", "speed"):
            if isinstance(robots[key], np.ndarray):
                robots[key] = robots[key].tolist()
        if self.release is not None:
            tasks["release"] = self.release.tolist()
        if self.failure is not None:
            robots["failure"] = [None if f == math.inf else f for f in self.failure.tolist()]
        return data

    def _dict_v1(self) -> dict[str, Any]:
        return {
            "format": SCENARIO_FORMAT,
            "depot": self.depot.tolist(),
            "tasks": {
                "x": self.task_xy[:, 0].tolist(),
                "y": self.task_xy[:, 1].tolist(),
                "demand": self.demand.tolist(),
                "deadline": self.deadline.tolist(),
            },
            "robots": {
                "count": self.n_robots,
                "capacity": self.capacity,
                "range": self.range,
                "speed": self.speed,
            },
        }

    @classmethod
    def from_dict(cls, data: object, name: str = "") -> Scenario:
        """Read a ``mrta-scenario/1`` or ``/2`` object; every field is checked (ValueError
        names it)."""
        if not isinstance(data, Mapping):
            raise _fail("scenario", type(data).__name__, "must be a JSON object")
        fmt = data.get("format")
        if fmt not in FORMATS:
            raise _fail(
                "format", fmt, f"is not supported (expected one of {', '.join(map(repr, FORMATS))})"
            )
        for key in ("depot", "tasks", "robots"):
            if key not in data:
                raise ValueError(f"{key}: missing from the scenario")
        tasks, robots = data["tasks"], data["robots"]
        if not isinstance(tasks, Mapping):
            raise _fail(
                "tasks", type(tasks).__name__, "must be an object with x, y, demand, deadline"
            )
        if not isinstance(robots, Mapping):
            raise _fail(
                "robots",
                type(robots).__name__,
                "must be an object with count, capacity, range, speed",
            )
        for key in ("x", "y", "demand", "deadline"):
            if key not in tasks:
                raise ValueError(f"tasks.{key}: missing from the scenario")
        for key in ("count", "capacity", "range", "speed"):
            if key not in robots:
                raise ValueError(f"robots.{key}: missing from the scenario")
        depot = data["depot"]
        if not isinstance(depot, (list, tuple)) or len(depot) != 2:
            raise _fail("depot", depot, "must be [x, y]")
        x = _vector("tasks.x", tasks["x"])
        y = _vector("tasks.y", tasks["y"])
        if len(x) != len(y):
            raise ValueError(
                f"tasks.y: has {len(y)} values but tasks.x has {len(x)}; "
                "every task list must have one value per task"
            )
        if len(x) == 0:
            raise ValueError("tasks: a scenario needs at least one task")
        variants = {}
        if fmt == SCENARIO_FORMAT:
            for key in ("capacity", "range", "speed"):
                value = robots[key]
                if isinstance(value, (list, tuple)):
                    raise _fail(
                        f"robots.{key}",
                        value,
                        f"must be one number in {SCENARIO_FORMAT!r} (per-robot lists need "
                        f"{SCENARIO_FORMAT_2!r})",
                    )
            for where, key in (("tasks", "release"), ("robots", "failure")):
                if key in data[where]:
                    raise ValueError(
                        f"{where}.{key}: is a field of {SCENARIO_FORMAT_2!r}, not of "
                        f"{SCENARIO_FORMAT!r}"
                    )
        else:
            if "release" in tasks:
                variants["release"] = tasks["release"]
            if "failure" in robots:
                variants["failure"] = robots["failure"]
            for key, value in variants.items():
                if value is None:
                    where = "tasks" if key == "release" else "robots"
                    raise ValueError(f"{where}.{key}: must be a list (leave it out for none)")
        return cls(
            depot=_vector("depot", depot),
            task_xy=np.stack([x, y], axis=1),
            demand=tasks["demand"],
            deadline=tasks["deadline"],
            n_robots=robots["count"],
            capacity=robots["capacity"],
            range=robots["range"],
            speed=robots["speed"],
            name=name,
            problem=data.get("problem", DEFAULT_PROBLEM),
            **variants,
        )

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the scenario file atomically; returns its path."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Scenario:
        """Read a scenario file; a malformed file raises ValueError naming the file and field."""
        path = Path(path)
        data = read_json(path)
        try:
            return cls.from_dict(data, name=path.stem)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None


FleetValue = float | tuple[float, float]


def generate_scenario(
    n_tasks: int = 50,
    n_robots: int = 6,
    seed: int | np.random.Generator = 0,
    *,
    capacity: int | tuple[int, int] = 6,
    range: FleetValue = 4.0,
    speed: FleetValue = 0.01,
    demand: tuple[int, int] = (1, 10),
    deadline: tuple[float, float] = (165.0, 550.0),
    area: float = 1.0,
    name: str = "",
    release_fraction: float = 0.0,
    release_window: tuple[float, float] = (0.0, 300.0),
    failure_fraction: float = 0.0,
    failure_window: tuple[float, float] = (50.0, 400.0),
    clusters: int = 0,
    cluster_spread: float = 0.05,
    cluster_deadline_width: float = 1.0,
    route_slack: tuple[float, float] | None = None,
    problem: str = DEFAULT_PROBLEM,
) -> Scenario:
    """Draw one scenario of the paper's distribution (docs/problem.md, section 1.1), fully seeded.

    Args:
        n_tasks: N_T >= 1.
        n_robots: N_R >= 1.
        seed: an int seed or a numpy Generator.
        capacity: payload C_max, units of demand; (low, high): a mixed fleet, each robot's
            capacity an integer drawn uniformly in low..high.
        range: Delta_max, km; (low, high): per robot, uniform in [low, high].
        speed: km/s; (low, high): per robot, uniform in [low, high].
        demand: inclusive integer bounds (low, high) of task demand.
        deadline: bounds (low, high) of task deadlines, s (uniform).
        area: side of the square [0, area]^2 (km) holding the depot and the tasks.
        release_fraction: the fraction (0..1) of tasks released after t = 0 (each task with
            this probability), at a time uniform in [low, min(high, deadline)) of
            ``release_window`` (s); the others at 0.
        failure_fraction: the fraction (0..1) of robots that fail (each with this
            probability), at a time uniform in (low, high] of ``failure_window`` (s).
        clusters: 0 (default): task locations uniform in the square, the paper's; K >= 1:
            K cluster centres uniform in the square, and each task at a centre drawn
            uniformly, offset by a normal draw of standard deviation ``cluster_spread`` (km)
            per axis and clipped to the square (clustered clients, as in Solomon's and
            Gehring and Homberger's C instances). Demand and deadlines stay the plain ones.
        cluster_spread: the standard deviation of a task's offset from its centre, km.
        cluster_deadline_width: 1 (default): deadlines independent of the layout, the plain
            ones; w in (0, 1) (needs ``clusters``): each cluster has a deadline window of
            width w times the deadline range (its start uniform, the window inside the
            range), and a task's deadline sits at its plain deadline's relative place in its
            cluster's window, so neighbouring tasks have alike deadlines (as in the C
            instances, whose time windows follow routes).
        route_slack: None (default): the deadlines above; (low, high), s: deadlines laid
            along a plan, as Gehring and Homberger built their instances' time windows from
            a routing solution. The fleet plays a greedy plan under the rules (each robot,
            when it is next to decide, goes to the nearest task with demand left that it can
            reach and still get home, or reloads at the depot), and each task's deadline is
            the time that plan completes it plus a slack uniform in [low, high] s: every
            task can be completed, and neighbouring tasks have alike deadlines. It replaces
            ``deadline`` (and ``cluster_deadline_width``); a task the fleet can never reach
            keeps its plain deadline. The plan ignores releases and failures.
        problem: the Problem the scenario names (default ``collective-transport``).

    The depot and the tasks are drawn first, exactly as for the plain scenario of the same
    seed; each variant field is drawn afterwards from a stream of its own, so a variant
    scenario has the plain one's depot and tasks, and the plain output never changes.
    """
    n_tasks = int(number_field("n_tasks", n_tasks, positive=True, integer=True))
    n_robots = int(number_field("n_robots", n_robots, positive=True, integer=True))
    area = number_field("area", area, positive=True)
    lo_w, hi_w = (number_field("demand bounds", v, positive=True, integer=True) for v in demand)
    lo_d, hi_d = (number_field("deadline bounds", v, positive=True) for v in deadline)
    if lo_w > hi_w:
        raise _fail("demand bounds", demand, "must be (low, high) with low <= high")
    if lo_d > hi_d:
        raise _fail("deadline bounds", deadline, "must be (low, high) with low <= high")
    fleet = {
        "capacity": _bounds("capacity", capacity, integer=True),
        "range": _bounds("range", range),
        "speed": _bounds("speed", speed),
    }
    release_fraction = _fraction("release_fraction", release_fraction)
    failure_fraction = _fraction("failure_fraction", failure_fraction)
    release_lo, release_hi = _window("release_window", release_window, zero_ok=True)
    failure_lo, failure_hi = _window("failure_window", failure_window, zero_ok=True)
    clusters = int(number_field("clusters", clusters, integer=True))
    if clusters < 0:
        raise _fail("clusters", clusters, "must be an integer >= 0 (0: tasks uniform)")
    cluster_spread = number_field("cluster_spread", cluster_spread, positive=True)
    cluster_deadline_width = number_field(
        "cluster_deadline_width", cluster_deadline_width, positive=True
    )
    if cluster_deadline_width > 1.0:
        raise _fail("cluster_deadline_width", cluster_deadline_width, "must be in (0, 1]")
    if cluster_deadline_width < 1.0 and not clusters:
        raise _fail(
            "cluster_deadline_width",
            cluster_deadline_width,
            "below 1 needs clusters >= 1 (deadline windows are per cluster)",
        )
    if route_slack is not None:
        route_slack = _window("route_slack", route_slack, zero_ok=True)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    depot = rng.uniform(0.0, area, size=2)
    task_xy = rng.uniform(0.0, area, size=(n_tasks, 2))
    task_demand = rng.integers(int(lo_w), int(hi_w), endpoint=True, size=n_tasks)
    task_deadline = rng.uniform(lo_d, hi_d, size=n_tasks)
    variants: dict[str, Any] = {}
    values: dict[str, Any] = {}
    drawn = (
        any(isinstance(v, tuple) for v in fleet.values())
        or release_fraction
        or failure_fraction
        or clusters
        or route_slack is not None
    )
    streams = (
        np.random.default_rng(rng.integers(2**63)).spawn(7) if drawn else [rng] * 7
    )  # one stream per variant field, drawn only when a variant is asked for
    for k, (key, value) in enumerate(fleet.items()):
        if isinstance(value, tuple):
            lo, hi = value
            if key == "capacity":
                values[key] = streams[k].integers(int(lo), int(hi), endpoint=True, size=n_robots)
            else:
                values[key] = streams[k].uniform(lo, hi, size=n_robots)
        else:
            values[key] = int(value) if key == "capacity" else value
    if clusters:
        centres = streams[5].uniform(0.0, area, size=(clusters, 2))
        member = streams[5].integers(clusters, size=n_tasks)
        offset = streams[5].normal(0.0, cluster_spread, size=(n_tasks, 2))
        task_xy = np.clip(centres[member] + offset, 0.0, area)
        if cluster_deadline_width < 1.0:  # drawn after the layout: the layout stays
            spread = hi_d - lo_d
            start = lo_d + streams[5].random(clusters) * (1.0 - cluster_deadline_width) * spread
            place = (task_deadline - lo_d) / spread if spread > 0 else 0.0
            task_deadline = start[member] + place * cluster_deadline_width * spread
    if route_slack is not None:
        done = plan_completion_times(
            depot,
            task_xy,
            task_demand,
            n_robots,
            values["capacity"],
            values["range"],
            values["speed"],
        )
        slack = streams[6].uniform(route_slack[0], route_slack[1], size=n_tasks)
        laid = np.maximum(done + slack, np.finfo(np.float64).tiny)  # > 0 at the depot too
        task_deadline = np.where(np.isfinite(done), laid, task_deadline)
    if release_fraction:
        chosen = streams[3].random(n_tasks) < release_fraction
        u = streams[3].random(n_tasks)
        top = np.minimum(release_hi, task_deadline)
        bottom = np.minimum(release_lo, top)
        release = bottom + u * (top - bottom)
        release = np.where(release < task_deadline, release, np.nextafter(task_deadline, 0.0))
        variants["release"] = np.where(chosen, release, 0.0)
    if failure_fraction:
        chosen = streams[4].random(n_robots) < failure_fraction
        u = streams[4].random(n_robots)
        failure = failure_hi - u * (failure_hi - failure_lo)  # in (low, high]
        variants["failure"] = np.where(chosen & (failure > 0), failure, np.inf)
    return Scenario(
        depot=depot,
        task_xy=task_xy,
        demand=task_demand,
        deadline=task_deadline,
        n_robots=n_robots,
        capacity=values["capacity"],
        range=values["range"],
        speed=values["speed"],
        name=name,
        problem=problem,
        **variants,
    )


def plan_completion_times(
    depot: np.ndarray,
    task_xy: np.ndarray,
    demand: np.ndarray,
    n_robots: int,
    capacity: int | np.ndarray,
    range: float | np.ndarray,
    speed: float | np.ndarray,
) -> np.ndarray:
    """When a greedy plan of the fleet completes each task, s (inf: never), deadlines aside.

    All robots start at the depot at t = 0 with full payload and range. The robot that decides
    next (the earliest, ties to the lowest index; docs/problem.md, section 1.2) goes to the
    nearest task with demand left that it can reach and still get home on its remaining range,
    and commits min(payload, demand left) there (section 1.4); with an empty payload, or no such
    task, it goes to the depot and reloads, and a robot at the depot with no such task retires.
    A task is completed at the arrival that brings its last unit. This module sits below the
    rules (docs/design.md, "Layers"), so the plan restates them; tests/test_scenario.py plays
    the same plan through the ``collective-transport`` Problem and requires the same floats.

    Args:
        depot: (2,) km. task_xy: (N_T, 2) km. demand: (N_T,) units. n_robots: N_R.
        capacity, range, speed: the fleet's (one value) or per robot (N_R,): units, km, km/s.
    """
    n_tasks = len(task_xy)
    cap = np.broadcast_to(np.asarray(capacity, dtype=np.float64), (n_robots,))
    full_range = np.broadcast_to(np.asarray(range, dtype=np.float64), (n_robots,))
    v = np.broadcast_to(np.asarray(speed, dtype=np.float64), (n_robots,))
    home = np.linalg.norm(task_xy - depot, axis=1)  # (N_T,) km
    left = np.asarray(demand, dtype=np.float64).copy()
    done = np.full(n_tasks, np.inf)
    time = np.zeros(n_robots)
    payload = cap.copy()
    range_left = full_range.copy()
    where = np.full(n_robots, -1)  # -1: the depot
    active = np.ones(n_robots, dtype=bool)
    while active.any() and (left > 0).any():
        r = int(np.argmin(np.where(active, time, np.inf)))
        at = depot if where[r] < 0 else task_xy[where[r]]
        leg = np.linalg.norm(task_xy - at, axis=1)
        ok = (left > 0) & (leg + home <= range_left[r])
        if payload[r] > 0 and ok.any():
            i = int(np.argmin(np.where(ok, leg, np.inf)))
            time[r] += leg[i] / v[r]
            range_left[r] -= leg[i]
            q = min(payload[r], left[i])
            payload[r] -= q
            left[i] -= q
            if left[i] <= 0:
                done[i] = time[r]
            where[r] = i
        elif where[r] < 0:
            active[r] = False  # at the depot with nothing it can reach: retires
        else:
            time[r] += home[where[r]] / v[r]
            payload[r], range_left[r], where[r] = cap[r], full_range[r], -1
    return done


def _bounds(name: str, value: object, *, integer: bool = False) -> float | tuple[float, float]:
    """One fleet value, or (low, high) bounds of per-robot draws; ValueError names ``name``."""
    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise _fail(name, value, "must be one number or (low, high)")
        lo, hi = (number_field(name, v, positive=True, integer=integer) for v in value)
        if lo > hi:
            raise _fail(name, value, "must be (low, high) with low <= high")
        return (lo, hi)
    return number_field(name, value, positive=True, integer=integer)


def _fraction(name: str, value: object) -> float:
    number = number_field(name, value)
    if not 0.0 <= number <= 1.0:
        raise _fail(name, value, "must be in [0, 1]")
    return number


def _window(name: str, value: object, *, zero_ok: bool) -> tuple[float, float]:
    if not isinstance(value, (tuple, list)) or len(value) != 2:
        raise _fail(name, value, "must be (low, high), s")
    lo, hi = (number_field(name, v) for v in value)
    if lo < 0 or hi < lo or (not zero_ok and lo <= 0):
        raise _fail(name, value, "must be (low, high) with 0 <= low <= high, s")
    return lo, hi


def load_scenarios(folder: str | os.PathLike[str]) -> list[Scenario]:
    """Every ``*.json`` scenario in a folder, sorted by file name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder of scenario files")
    return [Scenario.load(p) for p in sorted(folder.glob("*.json"))]
