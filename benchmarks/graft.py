"""Graft an opt-in architecture key onto a trained model, without training.

`mrta train --init-from CK --arch distance_prior=G` grafts CapAM's distance prior onto a trained
network and goes on with PPO. This script writes the grafted network as it starts (the trained
weights, plus the added weights as a fresh network starts them: ``distance_gain = G``) as a
model-only checkpoint that keeps the input's training metadata (its units among them), so that
it can be validated, benchmarked or shipped as it is (docs/training.md, "Session 26").

    python benchmarks/graft.py training/capam-routes-anchored-nd/model.pt \\
        --arch distance_prior=4 --out runs/capam-dp4.pt

``--regraft`` sets a graftable key the network has already afresh (its value, and its weights
as a fresh network starts them): ``--arch distance_prior=12 --regraft`` on the shipped CapAM
restarts its learned gain (4.0007) at 12 (docs/training.md, "Session 27").

``--decision KEY=VALUE`` records a decision-time setting instead (no weights: a number the
plugin that plays the file reads, the plugin option of the same name overriding it), one of
the network's ``DECISIONS``, such as CapAM's ``expert_bonus`` (docs/learned.md, "The expert
bonus"):

    python benchmarks/graft.py plugins/capam/models/default.pt --decision expert_bonus=8 \
        --decision expert_bonus_min_trip=0 --out runs/capam-eb8.pt
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from mrta.commands.train import arch_item
from mrta.rl.checkpoint import decision_settings, graft, load_checkpoint, save_checkpoint
from mrta.rl.learned import learned_model


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path, help="the trained model's checkpoint")
    parser.add_argument(
        "--arch",
        type=arch_item,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an architecture key to add (repeatable), e.g. distance_prior=4",
    )
    parser.add_argument(
        "--decision",
        type=arch_item,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a decision-time setting to record (repeatable), e.g. expert_bonus=8",
    )
    parser.add_argument(
        "--regraft",
        action="store_true",
        help="set graftable keys the network has already afresh (their weights too)",
    )
    parser.add_argument("--out", type=Path, required=True, help="the checkpoint written")
    args = parser.parse_args(argv)
    if not args.arch and not args.decision:
        parser.error("give --arch KEY=VALUE or --decision KEY=VALUE (or both)")
    if args.out.exists():
        parser.error(f"--out: {args.out} exists (give another path)")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        checkpoint = load_checkpoint(args.checkpoint)
        network = learned_model(checkpoint.model).network
        grafted = checkpoint
        if args.arch:
            grafted = graft(
                checkpoint, network, dict(args.arch), str(args.checkpoint), regraft=args.regraft
            )
        decision = {**decision_settings(checkpoint), **checked_decisions(network, args.decision)}
    except ValueError as exc:
        print(f"graft: error: {exc}", file=sys.stderr)
        return 2
    record: dict[str, object] = {"from": str(args.checkpoint)}
    if args.arch:
        record["arch"] = dict(args.arch)
    if args.decision:
        record["decision"] = dict(args.decision)
    if args.regraft:
        record["regraft"] = True
    training = {**grafted.training, "graft": record}
    if decision:
        training["decision"] = decision
    model_only = replace(grafted, resume=None, tensors={}, training=training)
    save_checkpoint(args.out, model_only)
    print(f"wrote {args.out}: {checkpoint.model} with {record}")
    return 0


def checked_decisions(network: Any, items: Sequence[tuple[str, Any]]) -> dict[str, float]:
    """The ``--decision`` items as numbers, each one of ``network.DECISIONS``; a ValueError
    naming the key otherwise."""
    known: tuple[str, ...] = getattr(network, "DECISIONS", ())
    out: dict[str, float] = {}
    for key, value in items:
        if key not in known:
            names = ", ".join(known) or "none"
            raise ValueError(f"--decision: {key!r} is not a decision-time setting ({names})")
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not number or not value >= 0:
            raise ValueError(f"--decision: {key} = {value!r} must be a number >= 0")
        out[key] = float(value)
    return out


if __name__ == "__main__":
    sys.exit(main())
