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
  next event), per episode;
- *tasks per tour*: the tasks a robot visits between leaving the depot and coming back;
- *hop / side*: the mean distance from one task of a tour to the next, over the side of the
  box holding the depot and the tasks (how far a robot strays between deliveries; a robot
  that works through a cluster makes short hops).

``--files DIR ...`` plays every scenario file of each folder instead (standard instances
imported with ``mrta import vrplib``, or held-out files of ``mrta generate``), one group a
folder.

It prints one Markdown table (mean per episode over the scenarios) and, with ``--out``, writes
every episode's row to a CSV file.

    python benchmarks/trip_stats.py --sizes 250x60 500x120 --count 5 --allocators capam bigmrta
    python benchmarks/trip_stats.py --files results/imported/imp1000 --allocators capam bigmrta
"""

from __future__ import annotations

import argparse
import csv
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mrta import Allocator, Scenario, generate_scenario
from mrta.commands._options import (
    add_option_argument,
    group_plugin_options,
    positive_int,
    size,
    typed_plugin_options,
)
from mrta.progress import Progress, progress
from mrta.scenario import load_scenarios

#: The first scenario seed (the validation seeds of `mrta analyze validate`).
FIRST_SEED = 10_000
#: The columns of one episode's statistics, in the table's order.
COLUMNS = (
    "completion",
    "task_trips",
    "task_leg_s",
    "delivered_per_trip",
    "returns",
    "waits",
    "tasks_per_tour",
    "hop_per_side",
)


def trip_stats(decisions: Iterable[Mapping[str, Any]], nodes: np.ndarray) -> dict[str, float]:
    """One episode's statistics from its trace records (``time``, ``robot``, ``action``,
    ``delivered``, ``arrival``; every robot starts at the depot, node 0).

    Args:
        decisions: the trace records.
        nodes: (N_T + 1, 2) the nodes' coordinates, the depot first (as actions number them).

    Returns the :data:`COLUMNS` but ``completion``: counts, the mean task leg in s, the mean
    delivery per task trip in units of demand, the mean tasks per tour and the mean hop between
    a tour's tasks over the box's side (each 0 for an episode without any).
    """
    side = float(np.max(np.ptp(nodes, axis=0))) or 1.0
    where: dict[int, int] = {}
    legs: list[float] = []
    delivered: list[float] = []
    hops: list[float] = []
    tours: list[int] = []  # tasks per tour, in the order the tours start
    tour: dict[int, int] = {}  # each robot's current tour (an index into ``tours``)
    returns = waits = 0
    for record in decisions:
        robot, action = int(record["robot"]), int(record["action"])
        here = where.get(robot, 0)
        if action == 0:
            if here == 0:
                waits += 1
            else:
                returns += 1
        else:
            legs.append(float(record["arrival"]) - float(record["time"]))
            delivered.append(float(record["delivered"]))
            if here == 0:
                tour[robot] = len(tours)
                tours.append(0)
            else:
                hops.append(float(np.linalg.norm(nodes[action] - nodes[here])) / side)
            tours[tour[robot]] += 1
        where[robot] = action
    return {
        "task_trips": float(len(legs)),
        "task_leg_s": float(np.mean(legs)) if legs else 0.0,
        "delivered_per_trip": float(np.mean(delivered)) if delivered else 0.0,
        "returns": float(returns),
        "waits": float(waits),
        "tasks_per_tour": float(np.mean(tours)) if tours else 0.0,
        "hop_per_side": float(np.mean(hops)) if hops else 0.0,
    }


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", nargs="+", type=size, default=[size("50x6")], metavar="NTxNR")
    parser.add_argument("--count", type=positive_int, default=5, help="scenarios per size")
    parser.add_argument(
        "--files",
        nargs="+",
        type=Path,
        metavar="DIR",
        help="play each folder's scenario files instead of generated sizes (one group each)",
    )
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


def scenario_groups(args: argparse.Namespace) -> list[tuple[str, list[tuple[int, Scenario]]]]:
    """(group label, [(episode seed, scenario), ...]) for each size, or each ``--files`` folder."""
    if args.files:
        groups = []
        for folder in args.files:
            scenarios = load_scenarios(folder)
            if not scenarios:
                raise ValueError(f"--files: {folder} holds no scenario file (*.json)")
            groups.append((folder.name, [(args.seed + k, s) for k, s in enumerate(scenarios)]))
        return groups
    return [
        (
            g.label,
            [
                (args.seed + k, generate_scenario(g.n_tasks, g.n_robots, seed=args.seed + k))
                for k in range(args.count)
            ],
        )
        for g in args.sizes
    ]


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        groups = scenario_groups(args)
    except ValueError as exc:
        print(f"trip_stats: error: {exc}", file=sys.stderr)
        return 2
    rows: list[dict[str, Any]] = []
    bar: Progress[Any] = progress(
        total=sum(len(members) for _, members in groups) * len(args.allocators),
        desc="trip stats",
        unit="episode",
        disable=args.no_progress,
    )
    try:
        for label, members in groups:
            for seed, scenario in members:
                nodes = np.vstack([scenario.depot, scenario.task_xy])
                for name in args.allocators:
                    episode = args.players[name].run(scenario, seed=seed)
                    rows.append(
                        {"size": label, "scenario": scenario.name, "seed": seed, "allocator": name}
                        | {"completion": 100.0 * episode.completion_rate}
                        | trip_stats(episode.decisions, nodes)
                    )
                    bar.update(1)
    finally:
        bar.close()
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with open(args.out, "w", newline="") as f:
            fields = ["size", "scenario", "seed", "allocator", *COLUMNS]
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(rows)
    if args.files:
        print("mean per episode over each folder's scenario files")
    else:
        print(f"mean per episode over {args.count} scenario(s), seeds {args.seed} + k")
    print()
    print(
        "| group | allocator | completion % | task trips | task leg, s | delivered per trip "
        "| depot returns | waits | tasks per tour | hop / side |"
    )
    print("|---|---|--:|--:|--:|--:|--:|--:|--:|--:|")
    for label, _ in groups:
        for name in args.allocators:
            mine = [r for r in rows if r["size"] == label and r["allocator"] == name]
            mean = {c: float(np.mean([r[c] for r in mine])) for c in COLUMNS}
            print(
                f"| {label} | {name} | {mean['completion']:.1f} | "
                f"{mean['task_trips']:.1f} | {mean['task_leg_s']:.1f} | "
                f"{mean['delivered_per_trip']:.2f} | {mean['returns']:.1f} | {mean['waits']:.1f} | "
                f"{mean['tasks_per_tour']:.2f} | {mean['hop_per_side']:.3f} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
