"""``mrta solve --exact SCENARIO.json``: the provably optimal decisions of a small scenario.

A branch and bound over mrta's decision process (``mrta.exact.solve_exact``): the decision
sequence that completes the most tasks, as an ``mrta-trace/1`` trace, with its completion
rate, the nodes searched, whether optimality is proven, and the wall time. A yardstick that
knows the whole scenario in advance, not an allocator. Scenarios above the size rule are
refused up front; a search stopped by ``--time-limit`` or ``--max-nodes`` says that its result
is not proven optimal and gives the proven upper bound.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from mrta.commands._options import positive_float, positive_int
from mrta.exact import MAX_ROBOTS, MAX_TASKS, check_solvable, solve_exact
from mrta.files import check_writable
from mrta.scenario import Scenario

#: Above this many tasks a search with no limit may take minutes or far longer (measured:
#: docs/optimality.md): the command says so and suggests --time-limit.
NOTE_TASKS = 8


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "solve",
        help="the optimal decisions of a small scenario (--exact: branch and bound)",
        description="Search the decision process of a scenario file for the decisions that "
        "complete the most tasks, and prove them optimal (branch and bound). For small "
        f"scenarios: at most {MAX_TASKS} tasks and {MAX_ROBOTS} robots; 8 tasks x 2 robots "
        "takes seconds. Releases and failures are refused.",
    )
    p.add_argument("scenario", type=Path, help="scenario file (mrta-scenario/1 or /2)")
    p.add_argument(
        "--exact",
        action="store_true",
        help="branch and bound to a proven optimum (the only method; required)",
    )
    p.add_argument("--trace", type=Path, default=None, help="write the solution's trace here")
    p.add_argument(
        "--time-limit",
        type=positive_float,
        default=None,
        metavar="S",
        help="stop searching after S seconds (the result is then not proven optimal)",
    )
    p.add_argument(
        "--max-nodes",
        type=positive_int,
        default=None,
        metavar="N",
        help="stop searching after N nodes (the result is then not proven optimal)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if not args.exact:
        raise ValueError("--exact: say --exact (branch and bound); it is the only method so far")
    if args.trace is not None:
        check_writable(args.trace)  # fail now, not after the search
    scenario = Scenario.load(args.scenario)
    check_solvable(scenario)  # refused up front: before any note
    if scenario.n_tasks > NOTE_TASKS and args.time_limit is None and args.max_nodes is None:
        print(
            f"mrta solve: note: {scenario.n_tasks} tasks can take minutes or hours to prove "
            f"({NOTE_TASKS} tasks x 2 robots: seconds); --time-limit S stops with the best "
            "found and a proven upper bound",
            file=sys.stderr,
        )
    result = solve_exact(scenario, time_limit=args.time_limit, max_nodes=args.max_nodes)
    if args.trace is not None:
        result.episode.save_trace(args.trace)
    summary = result.summary()
    if args.json:
        print(json.dumps(summary))
        return 0
    n_t = scenario.n_tasks
    done = len(result.episode.completed)
    if result.proven:
        verdict = "proven optimal"
    else:
        verdict = (
            f"NOT proven optimal: the search stopped at its {result.stopped}; the optimum is "
            f"at most {result.upper_bound:.4f} ({round(result.upper_bound * n_t)}/{n_t} tasks)"
        )
    print("allocator        exact")
    print(f"scenario         {n_t} tasks, {scenario.n_robots} robots")
    print(f"completion rate  {result.completion_rate:.4f} ({done}/{n_t} tasks), {verdict}")
    print(
        f"BiG-MRTA         {result.start_rate:.4f} ({round(result.start_rate * n_t)}/{n_t} tasks)"
    )
    print(f"nodes            {result.nodes}")
    print(f"wall time        {result.seconds:.3f} s")
    if args.trace is not None:
        print(f"trace            {args.trace}")
    return 0
