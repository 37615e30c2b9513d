"""What the robots do under each allocator: task trips, leg times, deliveries, returns, waits.

A completion rate says how much an allocator got done; this says how. For each allocator and
size it plays the same generated scenarios (seed SEED + k, the validation seeds by default,
never the benchmark's test seeds 0..99) and reads the traces (docs/formats.md):

- *task trips*: decisions that send a robot to a task, per episode;
- *task leg, s*: the mean time from such a decision to the arrival at the task (the leg's
  length over the robot's speed);
- *delivered per trip*: the mean demand a task trip carries (units);
- *depot returns*: decisions that send a robot from a task back to the depot;
- *waits*: depot decisions taken at the depot (docs/problem.md, 1.4: the robot waits for the
  next event), per episode.

It prints one Markdown table (mean per episode over the scenarios) and, with ``--out``, writes
every episode's row to a CSV file.

    python benchmarks/trip_stats.py --sizes 250x60 500x120 --count 5 --allocators capam bigmrta
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mrta import Allocator, generate_scenario
from mrta.commands._options import (
    add_option_argument,
    group_plugin_options,
    positive_int,
    size,
    typed_plugin_options,
)
from mrta.progress import Progress, progress

#: The first scenario seed (the validation seeds of `mrta analyze validate`).
FIRST_SEED = 10_000
#: The columns of one episode's statistics, in the table's order.
COLUMNS = ("completion", "task_trips", "task_leg_s", "delivered_per_trip", "returns", "waits")


def trip_stats(decisions: Iterable[Mapping[str, Any]]) -> dict[str, float]:
    """One episode's statistics from its trace records (``time``, ``robot``, ``action``,
    ``delivered``, ``arrival``; every robot starts at the depot, node 0).

    Returns the :data:`COLUMNS` but ``completion``: counts, the mean task leg in s and the mean
    delivery per task trip in units of demand (0 for an episode without a task trip).
    """
    where: dict[int, int] = {}
    legs: list[float] = []
    delivered: list[float] = []
    returns = waits = 0
    for record in decisions:
        robot, action = int(record["robot"]), int(record["action"])
        if action == 0:
            if where.get(robot, 0) == 0:
                waits += 1
            else:
                returns += 1
        else:
            legs.append(float(record["arrival"]) - float(record["time"]))
            delivered.append(float(record["delivered"]))
        where[robot] = action
    return {
        "task_trips": float(len(legs)),
        "task_leg_s": float(np.mean(legs)) if legs else 0.0,
        "delivered_per_trip": float(np.mean(delivered)) if delivered else 0.0,
        "returns": float(returns),
        "waits": float(waits),
    }


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", nargs="+", type=size, default=[size("50x6")], metavar="NTxNR")
    parser.add_argument("--count", type=positive_int, default=5, help="scenarios per size")
    parser.add_argument(
        "--seed",
        type=int,
        default=FIRST_SEED,
        help=f"scenario k has seed SEED + k (default {FIRST_SEED}; >= 100: not a test seed)",
    )
    parser.add_argument("--allocators", nargs="+", default=["bigmrta", "capam"])
    add_option_argument(parser, "capam.checkpoint=training/capam-large/model.pt")
    parser.add_argument("--out", type=Path, help="CSV file of every episode's statistics")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.seed < 100:
        parser.error(f"--seed: {args.seed} would play the benchmark's test seeds 0..99")
    try:
        args.plugin_options = typed_plugin_options(group_plugin_options(args.options))
        args.players = {
            name: Allocator(name, **args.plugin_options.get(name, {})) for name in args.allocators
        }
    except ValueError as exc:
        parser.error(str(exc))
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    rows: list[dict[str, Any]] = []
    bar: Progress[Any] = progress(
        total=len(args.sizes) * args.count * len(args.allocators),
        desc="trip stats",
        unit="episode",
        disable=args.no_progress,
    )
    try:
        for grid_size in args.sizes:
            for k in range(args.count):
                seed = args.seed + k
                scenario = generate_scenario(grid_size.n_tasks, grid_size.n_robots, seed=seed)
                for name in args.allocators:
                    episode = args.players[name].run(scenario, seed=seed)
                    rows.append(
                        {"size": grid_size.label, "seed": seed, "allocator": name}
                        | {"completion": 100.0 * episode.completion_rate}
                        | trip_stats(episode.decisions)
                    )
                    bar.update(1)
    finally:
        bar.close()
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["size", "seed", "allocator", *COLUMNS])
            writer.writeheader()
            writer.writerows(rows)
    print(f"mean per episode over {args.count} scenario(s), seeds {args.seed} + k")
    print()
    print(
        "| size | allocator | completion % | task trips | task leg, s | delivered per trip "
        "| depot returns | waits |"
    )
    print("|---|---|--:|--:|--:|--:|--:|--:|")
    for grid_size in args.sizes:
        for name in args.allocators:
            mine = [r for r in rows if r["size"] == grid_size.label and r["allocator"] == name]
            mean = {c: float(np.mean([r[c] for r in mine])) for c in COLUMNS}
            print(
                f"| {grid_size.label} | {name} | {mean['completion']:.1f} | "
                f"{mean['task_trips']:.1f} | {mean['task_leg_s']:.1f} | "
                f"{mean['delivered_per_trip']:.2f} | {mean['returns']:.1f} | {mean['waits']:.1f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
