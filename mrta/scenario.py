"""Scenarios of MRTA Collective Transport: arrays, a seeded generator, file I/O and validation.

Units: locations in km, deadlines in s, demand and payload in (integer) units of demand,
range in km, speed in km/s.

The file format (``mrta-scenario/1``) is JSON::

    {"format": "mrta-scenario/1", "depot": [x, y],
     "tasks": {"x": [...], "y": [...], "demand": [...], "deadline": [...]},
     "robots": {"count": N, "capacity": C, "range": R, "speed": v}}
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
    number = float(value)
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
        number = float(value)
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


def _float_array(name: str, value: object) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise _fail(name, value, "must be an array of numbers") from None


@dataclass(frozen=True, eq=False)
class Scenario:
    """One MRTA-CT instance: a depot, N_T tasks and N_R identical robots.

    Attributes:
        depot: (2,) depot location, km.
        task_xy: (N_T, 2) task locations, km.
        demand: (N_T,) int64 task demand (workload), units of demand, >= 1.
        deadline: (N_T,) float64 task deadlines, s, > 0.
        n_robots: number of robots N_R >= 1.
        capacity: robot payload capacity C_max, units of demand (integer >= 1).
        range: robot range Delta_max, km, > 0.
        speed: robot speed, km/s, > 0.

    Constructing one validates every field; arrays are stored read-only.
    """

    depot: np.ndarray
    task_xy: np.ndarray
    demand: np.ndarray
    deadline: np.ndarray
    n_robots: int
    capacity: int = 6
    range: float = 4.0
    speed: float = 0.01
    name: str = field(default="", compare=False)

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
        capacity = number_field("robots.capacity", self.capacity, positive=True, integer=True)
        rng = number_field("robots.range", self.range, positive=True)
        speed = number_field("robots.speed", self.speed, positive=True)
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
        object.__setattr__(self, "n_robots", int(n_robots))
        object.__setattr__(self, "capacity", int(capacity))
        object.__setattr__(self, "range", float(rng))
        object.__setattr__(self, "speed", float(speed))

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
            and (self.n_robots, self.capacity, self.range, self.speed)
            == (other.n_robots, other.capacity, other.range, other.speed)
        )

    __hash__ = None  # type: ignore[assignment]

    # ---- file format -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The ``mrta-scenario/1`` JSON object of this scenario."""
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
        """Read a ``mrta-scenario/1`` object; every field is checked (ValueError names it)."""
        if not isinstance(data, Mapping):
            raise _fail("scenario", type(data).__name__, "must be a JSON object")
        fmt = data.get("format")
        if fmt != SCENARIO_FORMAT:
            raise _fail("format", fmt, f"is not supported (expected {SCENARIO_FORMAT!r})")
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


def generate_scenario(
    n_tasks: int = 50,
    n_robots: int = 6,
    seed: int | np.random.Generator = 0,
    *,
    capacity: int = 6,
    range: float = 4.0,
    speed: float = 0.01,
    demand: tuple[int, int] = (1, 10),
    deadline: tuple[float, float] = (165.0, 550.0),
    area: float = 1.0,
    name: str = "",
) -> Scenario:
    """Draw one scenario of the paper's distribution (docs/problem.md, section 1.1), fully seeded.

    Args:
        n_tasks: N_T >= 1.
        n_robots: N_R >= 1.
        seed: an int seed or a numpy Generator.
        capacity: payload C_max, units of demand.
        range: Delta_max, km.
        speed: km/s.
        demand: inclusive integer bounds (low, high) of task demand.
        deadline: bounds (low, high) of task deadlines, s (uniform).
        area: side of the square [0, area]^2 (km) holding the depot and the tasks.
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
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    depot = rng.uniform(0.0, area, size=2)
    task_xy = rng.uniform(0.0, area, size=(n_tasks, 2))
    task_demand = rng.integers(int(lo_w), int(hi_w), endpoint=True, size=n_tasks)
    task_deadline = rng.uniform(lo_d, hi_d, size=n_tasks)
    return Scenario(
        depot=depot,
        task_xy=task_xy,
        demand=task_demand,
        deadline=task_deadline,
        n_robots=n_robots,
        capacity=capacity,
        range=range,
        speed=speed,
        name=name,
    )


def load_scenarios(folder: str | os.PathLike[str]) -> list[Scenario]:
    """Every ``*.json`` scenario in a folder, sorted by file name."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder of scenario files")
    return [Scenario.load(p) for p in sorted(folder.glob("*.json"))]
