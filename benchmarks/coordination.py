"""What a matching adds: allocators against their incentive without it, on scenario files.

A direct policy (CapAM, `greedy`) decides for one robot at a time; BiG-MRTA matches every
robot to a task and the decider takes its match. This plays, on every scenario file of each
folder (one group a folder, one episode each, seed 0):

- the allocators named by ``--allocators`` (any registered name);
- for each incentive named by ``--own-best``, the same incentive without the matching: the
  decider takes its own highest-weight edge (the depot when it has none);

and prints one Markdown table: the completion (%) and where the undone tasks are, by quarter of
the deadlines (the quarters of the group's deadlines, earliest first). A second table reads
the matched allocator of each ``--own-best`` incentive: of its decisions with a choice, how
many took another task than the decider's own best edge, and, when they did, the mean travel
time (s) to the matched task and to the own best, and the median travel time of the fastest
other robot to the own best (how much nearer another robot was).

    python benchmarks/coordination.py --files results/imported/imp1000 \\
        --allocators greedy bigmrta capam --own-best bigmrta
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mrta import Allocator, plugins
from mrta.interfaces import DEPOT, IncentiveModel, Policy, TransportState
from mrta.scenario import Scenario, load_scenarios
from mrta.simulate import run_episode


class OwnBest(Policy[TransportState]):
    """An incentive without a matching: the decider's own highest-weight edge."""

    def __init__(self, incentive: IncentiveModel[Any], name: str) -> None:
        self.incentive = incentive
        self.name = f"{name} (own best edge)"

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self.incentive.reset(scenario, rng)

    def decide(self, state: TransportState, robot: int) -> int:
        row = np.asarray(self.incentive.weights(state))[robot]
        row = np.where(state.feasible[robot] & (row > 0), row, -np.inf)
        best = int(np.argmax(row))
        return DEPOT if not np.isfinite(row[best]) else best + 1


class Recorder(Policy[TransportState]):
    """A matched allocator, recording how its choices differ from the own best edge."""

    def __init__(self, allocator: Allocator, own: OwnBest) -> None:
        self.allocator, self.own = allocator, own
        self.name = allocator.name
        self.rows: list[tuple[float, float, float]] = []  # matched, own, fastest other (s)
        self.choices = 0

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self.allocator.reset(scenario, rng)
        self.own.reset(scenario, np.random.default_rng(0))

    def decide(self, state: TransportState, robot: int) -> int:
        action = self.allocator.decide(state, robot)
        if action == DEPOT or state.feasible[robot].sum() < 2:
            return action
        self.choices += 1
        best = self.own.decide(state, robot)
        if best not in (DEPOT, action):
            to_best = state.arrival[:, best - 1] - state.time  # (N_R,) s: every robot's
            others = np.where(state.feasible[:, best - 1], to_best, np.inf)
            others[robot] = np.inf
            to_match = state.arrival[robot, action - 1] - state.time
            self.rows.append((to_match, to_best[robot], others.min()))
        return action


def misses_by_quarter(scenarios: Sequence[Scenario], done: Sequence[np.ndarray]) -> list[int]:
    """Undone tasks in each quarter of the group's deadlines (earliest first)."""
    deadlines = np.concatenate([s.deadline for s in scenarios])
    undone = ~np.concatenate(done)
    edges = np.quantile(deadlines, [0.25, 0.5, 0.75])
    quarter = np.searchsorted(edges, deadlines, side="right")
    return [int(undone[quarter == q].sum()) for q in range(4)]


def play(policy: Policy[Any], scenarios: Sequence[Scenario]) -> tuple[float, list[int]]:
    """(mean completion %, undone tasks per deadline quarter) of one episode per scenario."""
    rates, done = [], []
    for scenario in scenarios:
        episode = run_episode(scenario, policy, seed=0)
        flags = np.zeros(scenario.n_tasks, dtype=bool)
        flags[np.asarray(episode.completed, dtype=np.int64) - 1] = True
        rates.append(episode.completion_rate)
        done.append(flags)
    return 100.0 * float(np.mean(rates)), misses_by_quarter(scenarios, done)


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--files", nargs="+", type=Path, required=True, metavar="DIR")
    parser.add_argument("--allocators", nargs="+", default=["greedy", "bigmrta"])
    parser.add_argument("--own-best", nargs="*", default=["bigmrta"], metavar="INCENTIVE")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        groups = {folder.name: load_scenarios(folder) for folder in args.files}
        for name in args.own_best:
            plugins.create("incentive", name)  # a clear error before anything is played
        allocators = [Allocator(name) for name in args.allocators]
    except (ValueError, OSError) as exc:
        print(f"coordination: {exc}", file=sys.stderr)
        return 2
    print("| group | policy | completion % | undone, by deadline quarter (1st / 2nd / 3rd / 4th) |")
    print("|---|---|--:|---|")
    diffs: list[str] = []
    for group, scenarios in groups.items():
        policies: list[Policy[Any]] = list(allocators)
        recorders = []
        for name in args.own_best:  # one OwnBest each: reset before every episode it plays
            own = OwnBest(plugins.create("incentive", name), name)
            policies.append(own)
            recorders.append(Recorder(Allocator(name), own))
        for policy in policies:
            rate, quarters = play(policy, scenarios)
            print(f"| {group} | {policy.name} | {rate:.1f} | {' / '.join(map(str, quarters))} |")
        for recorder in recorders:
            play(recorder, scenarios)
            r = np.asarray(recorder.rows).reshape(-1, 3)
            share = 100.0 * len(r) / max(recorder.choices, 1)
            means = (
                f"{r[:, 0].mean():.1f} | {r[:, 1].mean():.1f} | {np.median(r[:, 2]):.1f}"
                if len(r)
                else "- | - | -"
            )
            diffs.append(
                f"| {group} | {recorder.name} | {recorder.choices} | {len(r)} ({share:.0f} %) "
                f"| {means} |"
            )
    if diffs:
        print()
        print(
            "| group | matched | decisions with a choice | not the own best edge "
            "| travel to the match, s | to the own best, s | fastest other to the own best, s |"
        )
        print("|---|---|--:|--:|--:|--:|--:|")
        print("\n".join(diffs))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
