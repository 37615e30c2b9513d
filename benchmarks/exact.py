"""Exact-solver benchmark: nodes and seconds of ``mrta.exact.solve_exact``, and the gap of
BiG-MRTA and Feas-Rnd to the optimum.

For each size N_T/N_R it draws ``--seeds`` scenarios of the paper's distribution
(``generate_scenario(N_T, N_R, seed)`` for seed = ``--seed0`` ...), solves each to a proven
optimum (or to ``--time-limit``), plays BiG-MRTA and Feas-Rnd (seeded with the scenario's seed)
on it, and prints one markdown row per size:

* proven: how many of the optima were proven within the time limit;
* nodes and seconds: median and worst over the scenarios;
* optimum: the mean optimal completion rate;
* the gap of each allocator to the optimum, in points of completion rate (optimum - the
  allocator's rate): mean and worst. Where a search was stopped, its best solution stands in
  for the optimum and the row says so (the gap is then a lower bound).

Run from the repository root::

    .venv/bin/python benchmarks/exact.py                         # 4/2, 6/2, 8/2 x 10 seeds
    .venv/bin/python benchmarks/exact.py --sizes 10/2 8/3 --seeds 10 --time-limit 60
    .venv/bin/python benchmarks/exact.py --details               # one line per scenario too

Timings are wall-clock on one thread; the machine's load changes them, the node counts not.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: other jobs share this machine

from mrta import Allocator, generate_scenario
from mrta.exact import solve_exact

DEFAULT_SIZES = ((4, 2), (6, 2), (8, 2))
ALLOCATORS = (("bigmrta", "BiG-MRTA"), ("feasrnd", "Feas-Rnd"))


@dataclass
class Row:
    """One scenario's result."""

    n_tasks: int
    n_robots: int
    seed: int
    optimum: float
    proven: bool
    nodes: int
    seconds: float
    rates: dict[str, float]

    def gap(self, name: str) -> float:
        """Points of completion rate the allocator ``name`` is below the optimum."""
        return 100.0 * (self.optimum - self.rates[name])


def size(text: str) -> tuple[int, int]:
    try:
        tasks, robots = (int(part) for part in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not N_T/N_R (e.g. 8/2)") from None
    if tasks < 1 or robots < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: N_T and N_R must be >= 1")
    return tasks, robots


def positive(kind: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not value > 0:
            raise argparse.ArgumentTypeError(f"{value} must be > 0")
        return value

    return parse


def solve_one(n_tasks: int, n_robots: int, seed: int, time_limit: float | None) -> Row:
    scenario = generate_scenario(n_tasks, n_robots, seed=seed)
    result = solve_exact(scenario, time_limit=time_limit)
    rates = {
        name: Allocator(name, seed=seed).run(scenario).completion_rate for name, _ in ALLOCATORS
    }
    return Row(
        n_tasks,
        n_robots,
        seed,
        result.completion_rate,
        result.proven,
        result.nodes,
        result.seconds,
        rates,
    )


def table(rows: Sequence[Row]) -> str:
    """The markdown table, one row per size."""
    head = (
        "| N_T/N_R | scenarios | proven | nodes median / worst | seconds median / worst | "
        "optimum | "
        + " | ".join(f"{label} gap mean / worst (pts)" for _, label in ALLOCATORS)
        + " |"
    )
    lines = [head, "|" + "---|" * (6 + len(ALLOCATORS))]
    sizes = sorted({(r.n_tasks, r.n_robots) for r in rows}, key=lambda s: (s[0] * s[1], s))
    for n_t, n_r in sizes:
        group = [r for r in rows if (r.n_tasks, r.n_robots) == (n_t, n_r)]
        nodes = [r.nodes for r in group]
        seconds = [r.seconds for r in group]
        proven = sum(r.proven for r in group)
        gaps = []
        for name, _ in ALLOCATORS:
            values = [r.gap(name) for r in group]
            gaps.append(f"{statistics.mean(values):.1f} / {max(values):.1f}")
        mark = "" if proven == len(group) else " (best found where unproven)"
        lines.append(
            f"| {n_t}/{n_r} | {len(group)} | {proven} | {statistics.median(nodes):.0f} / "
            f"{max(nodes)} | {statistics.median(seconds):.2f} / {max(seconds):.2f} | "
            f"{statistics.mean(r.optimum for r in group):.3f}{mark} | " + " | ".join(gaps) + " |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--sizes",
        nargs="+",
        type=size,
        default=list(DEFAULT_SIZES),
        metavar="N_T/N_R",
        help="sizes (default 4/2 6/2 8/2)",
    )
    parser.add_argument(
        "--seeds", type=positive(int), default=10, help="scenarios per size (default 10)"
    )
    parser.add_argument("--seed0", type=int, default=0, help="first scenario seed (default 0)")
    parser.add_argument(
        "--time-limit",
        type=positive(float),
        default=120.0,
        metavar="S",
        help="per scenario, s (default 120)",
    )
    parser.add_argument("--details", action="store_true", help="print one line per scenario")
    args = parser.parse_args(argv)
    print(f"# {' '.join(['benchmarks/exact.py', *(argv if argv is not None else sys.argv[1:])])}")
    rows = []
    for n_t, n_r in args.sizes:
        for seed in range(args.seed0, args.seed0 + args.seeds):
            row = solve_one(n_t, n_r, seed, args.time_limit)
            rows.append(row)
            if args.details:
                rates = " ".join(f"{name}={row.rates[name]:.3f}" for name, _ in ALLOCATORS)
                print(
                    f"{n_t}/{n_r} seed {seed}: optimum {row.optimum:.3f} "
                    f"({'proven' if row.proven else 'NOT proven'}), {row.nodes} nodes, "
                    f"{row.seconds:.2f} s; {rates}",
                    flush=True,
                )
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
