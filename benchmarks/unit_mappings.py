"""The shipped CapAM under other time mappings of ``units="scenario"``: is the horizon right?

``units="scenario"`` (docs/env.md) maps lengths by the mean depot distance and times by the
horizon (x 550 s / H), so a v0 network reads robots at speed v' = v x length / time, not the
paper's 0.01 km/s it was trained at. On C1_10_1 it reads them at 0.0069 km/s, and plays 14 points
below BiG-MRTA there. This experiment keeps the lengths and demand as shipped and maps times by:

- ``horizon``: x 550 s / H, the shipped mapping;
- ``speed``: so that v' = 0.01 km/s (the horizon then reads anywhere);
- ``floor``: the smaller of the two (robots never read slower than the paper's);
- ``geometric``: the geometric mean of the two.

It plays generated scenarios (``--sizes``, seed SEED + k, the validation seeds by default, never
the benchmark's test seeds 0..99; ``--speed`` sets the robots' speed, km/s) or scenario files
(``--files``) and prints one Markdown table: mean % completion per mapping and group, with
BiG-MRTA's and CapAM's in the paper's units as references. An experiment (docs/training.md,
"Session 16"), not an option of the plugin: no mapping but the shipped one serves both the
100-client instances and C1_10_1.

    python benchmarks/unit_mappings.py --files results/imported/imp results/imported/imp1000
    python benchmarks/unit_mappings.py --sizes 50x6 100x12 --speed 0.006 --count 10
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any
from unittest import mock

import numpy as np

import mrta.features
from mrta import Allocator, Scenario
from mrta.commands._options import (
    add_scenario_group_options,
    positive_float,
    scenario_groups,
)
from mrta.features import fleet_scales, units_v0

#: The paper's robot speed, km/s.
PAPER_SPEED = 0.01

Factors = tuple[float, float, float]


def _speed_time(state: Any, length: float) -> float:
    """The time factor that makes the mapped mean speed the paper's."""
    speed, _ = fleet_scales(state.scenario)
    return length * speed / PAPER_SPEED


def horizon(state: Any) -> Factors:
    return units_v0(state)


def speed(state: Any) -> Factors:
    length, _, demand = units_v0(state)
    return length, _speed_time(state, length), demand


def floor(state: Any) -> Factors:
    length, time, demand = units_v0(state)
    return length, min(time, _speed_time(state, length)), demand


def geometric(state: Any) -> Factors:
    length, time, demand = units_v0(state)
    return length, float(np.sqrt(time * _speed_time(state, length))), demand


MAPPINGS: dict[str, Callable[[Any], Factors]] = {
    "horizon": horizon,
    "speed": speed,
    "floor": floor,
    "geometric": geometric,
}


@contextmanager
def mapped(name: str) -> Iterator[None]:
    """Within the block, ``units="scenario"`` uses the mapping ``name``."""
    if name not in MAPPINGS:
        raise ValueError(f"mapping: {name!r} must be one of {', '.join(MAPPINGS)}")
    with mock.patch.object(mrta.features, "units_v0", MAPPINGS[name]):
        yield


def completion(scenarios: Sequence[Scenario], allocator: Allocator) -> float:
    """Mean % completion of ``allocator`` over ``scenarios`` (seed 0)."""
    return 100 * float(np.mean([allocator.run(s).completion_rate for s in scenarios]))


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--mappings", nargs="+", choices=list(MAPPINGS), default=list(MAPPINGS))
    add_scenario_group_options(parser)
    parser.add_argument(
        "--speed", type=positive_float, help="robot speed of generated scenarios, km/s"
    )
    parser.add_argument("--checkpoint", help="a v0 CapAM checkpoint (default: the shipped one)")
    args = parser.parse_args(argv)
    generator = {} if args.speed is None else {"speed": args.speed}
    scenarios = scenario_groups(parser, args, **generator)
    names = list(scenarios)
    print("| allocator | " + " | ".join(names) + " |")
    print("|---|" + "--:|" * len(names))
    # the network alone: the shipped file's expert bonus would hide what a mapping does
    options: dict[str, object] = {"expert_bonus": 0}
    if args.checkpoint is not None:
        options["checkpoint"] = args.checkpoint
    rows: list[tuple[str, Allocator, str | None]] = [
        ("BiG-MRTA", Allocator("bigmrta"), None),
        ('CapAM, units="paper"', Allocator("capam", **options), None),
    ]
    rows += [
        (f"CapAM, times by {name}", Allocator("capam", units="scenario", **options), name)
        for name in args.mappings
    ]
    for label, allocator, mapping in rows:
        with mapped(mapping or "horizon"):
            cells = [f"{completion(scenarios[n], allocator):.1f}" for n in names]
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
