"""``mrta run``: play one allocator on one scenario and print its metrics."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mrta.allocator import Allocator
from mrta.commands._options import (
    add_generator_options,
    add_option_argument,
    generator_kwargs,
    group_plugin_options,
    typed_plugin_options,
)
from mrta.files import check_writable
from mrta.scenario import Scenario, generate_scenario


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run an allocator on a scenario",
        description="Run an allocator on a scenario file (--scenario) or on a "
        "generated one, and print completion rate, decisions and timings.",
    )
    p.add_argument("--allocator", default="bigmrta", help="allocator name (see mrta plugins)")
    p.add_argument("--matcher", default="hungarian", help="matcher of an incentive allocator")
    p.add_argument("--checkpoint", default=None, help="checkpoint of a learned allocator")
    add_option_argument(p, "routes.solution=C201R0.25.sol or bigmrta.alpha=deadline")
    p.add_argument("--scenario", type=Path, default=None, help="scenario file (else generated)")
    p.add_argument("--trace", type=Path, default=None, help="write the trace here (JSON)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_generator_options(p)
    p.set_defaults(func=run)


def allocator_options(args: argparse.Namespace) -> dict[str, Any]:
    """The allocator's options from ``--option`` (typed by its plugin) and ``--checkpoint``.

    ValueError when an option names another plugin than ``--allocator``, or when the
    checkpoint is given both ways.
    """
    raw = group_plugin_options(args.options)
    others = sorted(set(raw) - {args.allocator})
    if others:
        raise ValueError(
            f"--option {others[0]}.{next(iter(raw[others[0]]))}=...: {others[0]!r} is not the "
            f"allocator run (--allocator {args.allocator})"
        )
    options: dict[str, Any] = typed_plugin_options(raw).get(args.allocator, {})
    if args.checkpoint:
        if "checkpoint" in options:
            raise ValueError(
                f"the checkpoint is given twice (--checkpoint and --option "
                f"{args.allocator}.checkpoint)"
            )
        options["checkpoint"] = args.checkpoint
    return options


def run(args: argparse.Namespace) -> int:
    if args.trace is not None:
        check_writable(args.trace)  # fail now, not after the episode
    if args.scenario is not None:
        scenario = Scenario.load(args.scenario)
        if args.problem not in ("collective-transport", scenario.problem):
            raise ValueError(
                f"--problem: {args.problem!r}, but {args.scenario} is a {scenario.problem!r} "
                "scenario (its file names its problem)"
            )
    else:
        scenario = generate_scenario(args.tasks, args.robots, args.seed, **generator_kwargs(args))
    options = allocator_options(args)
    from mrta import plugins

    if args.allocator in plugins.registry().entries["incentive"]:
        options["matcher"] = args.matcher
    allocator = Allocator(args.allocator, seed=args.seed, **options)
    episode = allocator.run(scenario)
    if args.trace is not None:
        episode.save_trace(args.trace)
    summary = episode.summary()
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"allocator        {summary['allocator']}")
        print(f"scenario         {scenario.n_tasks} tasks, {scenario.n_robots} robots")
        print(
            f"completion rate  {summary['completion_rate']:.4f} "
            f"({len(episode.completed)}/{scenario.n_tasks} tasks)"
        )
        print(
            f"decisions        {summary['decisions']} ({summary['policy_calls']} asked of the "
            "allocator)"
        )
        print(
            f"decision time    {summary['decision_time_total_s']:.4f} s total, "
            f"{summary['decision_time_mean_s'] * 1e3:.4f} ms per decision"
        )
        if args.trace is not None:
            print(f"trace            {args.trace}")
    return 0
