"""The shipped CapAM with a bonus on BiG-MRTA's action: how far the expert pulls it back.

At each decision the deciding robot takes ``argmax(log p_CapAM + b [a = a_BiG-MRTA])``: CapAM's
most probable action (``b = 0``: CapAM itself) unless BiG-MRTA's action, given a bonus of ``b``
nats, is ahead of it (``b`` large: BiG-MRTA's decisions). An experiment on what the v0 network
gets wrong off its training scales (docs/training.md, "Session 15"), not an allocator of the
registry: it pays for a matching and a network forward at every decision.

It plays generated scenarios (``--sizes``, seed SEED + k, the validation seeds by default, never
the benchmark's test seeds 0..99) or scenario files (``--files``, e.g. imported instances with
``--units scenario``) and prints one Markdown table: mean % completion per bonus and group, and
how often the blend's action was BiG-MRTA's.

    python benchmarks/expert_bonus.py --bonus 0 1 2 4 --sizes 50x6 100x12 --count 10
    python benchmarks/expert_bonus.py --bonus 0 2 --files results/imported/imp1000 --units scenario
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from mrta import Allocator, run_episode
from mrta.commands._options import add_scenario_group_options, scenario_groups
from mrta.interfaces import DEPOT


class ExpertBonus:
    """A Policy: the shipped CapAM's log-probabilities plus ``bonus`` on BiG-MRTA's action."""

    name = "capam+bonus"

    def __init__(self, bonus: float, units: str = "paper", checkpoint: str | None = None) -> None:
        from mrta_plugins.capam.policy import CapAMPolicy

        if not np.isfinite(bonus) or bonus < 0:
            raise ValueError(f"bonus: {bonus!r} must be a finite number >= 0")
        # the network alone: this script adds its own bonus (a file may record one)
        self.capam = CapAMPolicy(checkpoint, units=units, expert_bonus=0)
        self.expert = Allocator("bigmrta")
        self.bonus = float(bonus)
        #: Decisions taken, and those that were BiG-MRTA's action.
        self.decisions = 0
        self.expert_actions = 0

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        self.capam.reset(scenario, rng)
        self.expert.reset(scenario, rng)

    def decide(self, state: Any, robot: int) -> int:
        logp = self.capam.log_probs(state, robot)
        expert = int(self.expert.decide(state, robot))
        if np.isfinite(logp[expert]):
            logp[expert] += self.bonus
        action = int(np.argmax(logp))
        if not np.isfinite(logp[action]):
            action = DEPOT
        self.decisions += 1
        self.expert_actions += int(action == expert)
        return action


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bonus", type=float, nargs="+", default=[0.0, 1.0, 2.0, 4.0])
    add_scenario_group_options(parser)
    parser.add_argument("--units", choices=("paper", "scenario"), default="paper")
    parser.add_argument("--checkpoint", help="a CapAM checkpoint (default: the shipped one)")
    args = parser.parse_args(argv)
    scenarios = scenario_groups(parser, args)
    names = list(scenarios)
    print("| bonus, nats | " + " | ".join(names) + " | BiG-MRTA's action |")
    print("|--:|" + "--:|" * len(names) + "--:|")
    for bonus in args.bonus:
        policy = ExpertBonus(bonus, args.units, args.checkpoint)
        cells = []
        for name in names:
            rates = [run_episode(s, policy, seed=0).completion_rate for s in scenarios[name]]
            cells.append(f"{100 * np.mean(rates):.1f}")
        share = policy.expert_actions / max(policy.decisions, 1)
        print(f"| {bonus:g} | " + " | ".join(cells) + f" | {share:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
