"""Every allocator's gap to the exact optimum on the `small` suite (docs/optimality.md).

100 scenarios each of 6 tasks / 2 robots and 8 / 2 of the paper's distribution (seeds 0-99,
``generate_scenario``), solved with ``mrta.exact.solve_exact`` (a time limit per scenario;
unproven ones are counted and left out of the gaps), and every allocator played on the same
scenarios with the benchmark's episode seeds::

    python benchmarks/small_gap.py --count 100 --time-limit 60

Prints, per size, each allocator's mean completion, its mean and worst gap to the optimum
(percentage points) and how often it is optimal. A table, never a test.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from mrta import Allocator, generate_scenario
from mrta.bench.grid import Size, episode_seed
from mrta.exact import solve_exact

ALLOCATORS = ("rollout", "bigmrta", "capam", "bigcam", "feasrnd")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--time-limit", type=float, default=60.0)
    parser.add_argument("--sizes", nargs="+", default=["6x2", "8x2"])
    args = parser.parse_args()
    allocators = {name: Allocator(name) for name in ALLOCATORS}
    print("| size | allocator | mean % | optimum % | mean gap (pp) | worst gap (pp) | optimal |")
    print("|---|---|--:|--:|--:|--:|--:|")
    for label in args.sizes:
        size = Size.parse(label)
        optimum, rates, unproven, seconds = [], {n: [] for n in allocators}, 0, []
        for k in range(args.count):
            scenario = generate_scenario(size.n_tasks, size.n_robots, seed=k)
            result = solve_exact(scenario, time_limit=args.time_limit)
            seconds.append(result.seconds)
            if not result.proven:
                unproven += 1
                continue
            optimum.append(result.completion_rate)
            for name, allocator in allocators.items():
                rates[name].append(
                    allocator.run(scenario, seed=episode_seed(size, k)).completion_rate
                )
            print(f"  {label} {k}: optimum {result.completion_rate:.3f}", file=sys.stderr)
        best = 100 * np.array(optimum)
        for name in allocators:
            got = 100 * np.array(rates[name])
            gap = best - got
            print(
                f"| {label} | {name} | {got.mean():.1f} | {best.mean():.1f} | {gap.mean():.2f} | "
                f"{gap.max():.1f} | {int((gap <= 1e-9).sum())}/{len(gap)} |"
            )
        print(
            f"| {label} | (exact: {len(optimum)} proven, {unproven} unproven in "
            f"{args.time_limit:g} s; mean {np.mean(seconds):.2f} s, max {max(seconds):.1f} s) "
            "| | | | | |"
        )
    print(f"({time.strftime('%Y-%m-%d')}, {args.count} scenarios per size)")


if __name__ == "__main__":
    main()
