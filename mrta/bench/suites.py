"""Benchmark suites: the paper's grid, one suite per variant, and routes (docs/benchmarks.md).

A suite is a list of sizes and fixed generator settings (``generate_scenario`` keywords); its
scenario files go to ``<scenarios>/<suite>/<size>/`` (the paper's to ``<scenarios>/<size>/``,
as before), drawn once with seed ``seed + k`` and reused. Scenario k of a size has exactly the
depot and tasks of the paper's scenario k of that size in every variant suite (the variant
fields are drawn afterwards), so the cost of a variant is read scenario by scenario. The
``routes`` suite is another distribution: the units of the standard VRPLIB instances and
deadlines laid along routes, where a robot's trip serves about eleven tasks.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from mrta.bench.grid import PAPER_SIZES, Size

#: The sizes of the variant suites (50/6, 100/12, 250/30, 500/60).
VARIANT_SIZES: tuple[Size, ...] = (Size(50, 6), Size(100, 12), Size(250, 30), Size(500, 60))

#: Mixed fleet: capacity 3..9 units, range 2..6 km, speed 0.005..0.015 km/s, per robot
#: (the paper's fleet, 6 / 4 km / 0.01 km/s, is the middle of each range).
MIXED_FLEET: dict[str, Any] = {
    "capacity": (3, 9),
    "range": (2.0, 6.0),
    "speed": (0.005, 0.015),
}
#: Tasks that appear: half of the tasks released after t = 0, uniform in [0, 275) s (half the
#: largest deadline), and always before their own deadline.
DYNAMIC: dict[str, Any] = {"release_fraction": 0.5, "release_window": (0.0, 275.0)}
#: Robots that fail: a quarter of the robots fail, uniform in (50, 400] s.
FAULTS: dict[str, Any] = {"failure_fraction": 0.25, "failure_window": (50.0, 400.0)}
#: The suites of the variants (docs/problem.md, section 1b): the paper's tasks, new fields.
VARIANT_SUITES: tuple[str, ...] = ("mixed-fleet", "dynamic", "faults", "all-variants")

#: The sizes of the routes suite: ten tasks per robot, as C1_10_1 (1000 clients, 100 routes).
ROUTE_SIZES: tuple[Size, ...] = (Size(100, 10), Size(250, 25), Size(500, 50))
#: Routes: the units of the VRPLIB instances (a 500 x 500 area, speed 1, payload 200, range
#: 3500, demand 10-26) and each deadline the arrival time along a random route plus a slack
#: in [0, 700] (``route_slack``; docs/problem.md): a payload holds about 11 mean demands,
#: where the paper's holds about one. The held-out route groups of docs/learned.md, "The
#: trip gate", with uniform task locations.
ROUTES: dict[str, Any] = {
    "area": 500.0,
    "speed": 1.0,
    "capacity": 200,
    "range": 3500.0,
    "demand": (10, 26),
    "route_slack": (0.0, 700.0),
}


@dataclass(frozen=True)
class Suite:
    """A named scenario distribution: sizes and generator settings."""

    name: str
    sizes: tuple[Size, ...]
    generator: Mapping[str, Any] = field(default_factory=dict)
    description: str = ""

    @property
    def folder(self) -> str:
        """The subfolder of the scenario folder holding its files ('' for the paper's)."""
        return "" if self.name == "paper" else self.name


SUITES: dict[str, Suite] = {
    s.name: s
    for s in (
        Suite("paper", PAPER_SIZES, {}, "the paper's grid: 8 sizes, identical robots"),
        Suite("mixed-fleet", VARIANT_SIZES, MIXED_FLEET, "per-robot capacity, range, speed"),
        Suite("dynamic", VARIANT_SIZES, DYNAMIC, "half of the tasks appear while robots work"),
        Suite("faults", VARIANT_SIZES, FAULTS, "a quarter of the robots fail"),
        Suite(
            "all-variants",
            VARIANT_SIZES,
            {**MIXED_FLEET, **DYNAMIC, **FAULTS},
            "mixed fleet, tasks that appear and robots that fail together",
        ),
        Suite(
            "routes",
            ROUTE_SIZES,
            ROUTES,
            "VRPLIB units, deadlines laid along routes: a trip serves about 11 tasks",
        ),
    )
}


def suite(name: str) -> Suite:
    """The suite ``name``; ValueError listing the suites otherwise."""
    try:
        return SUITES[name]
    except KeyError:
        raise ValueError(f"suite: {name!r} is not one of {', '.join(SUITES)}") from None
