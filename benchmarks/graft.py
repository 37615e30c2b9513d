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
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from mrta.commands.train import arch_item
from mrta.rl.checkpoint import graft, load_checkpoint, save_checkpoint
from mrta.rl.learned import learned_model


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path, help="the trained model's checkpoint")
    parser.add_argument(
        "--arch",
        type=arch_item,
        action="append",
        required=True,
        metavar="KEY=VALUE",
        help="an architecture key to add (repeatable), e.g. distance_prior=4",
    )
    parser.add_argument(
        "--regraft",
        action="store_true",
        help="set graftable keys the network has already afresh (their weights too)",
    )
    parser.add_argument("--out", type=Path, required=True, help="the checkpoint written")
    args = parser.parse_args(argv)
    if args.out.exists():
        parser.error(f"--out: {args.out} exists (give another path)")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        checkpoint = load_checkpoint(args.checkpoint)
        network = learned_model(checkpoint.model).network
        grafted = graft(
            checkpoint, network, dict(args.arch), str(args.checkpoint), regraft=args.regraft
        )
    except ValueError as exc:
        print(f"graft: error: {exc}", file=sys.stderr)
        return 2
    record: dict[str, object] = {"from": str(args.checkpoint), "arch": dict(args.arch)}
    if args.regraft:
        record["regraft"] = True
    model_only = replace(
        grafted, resume=None, tensors={}, training={**grafted.training, "graft": record}
    )
    save_checkpoint(args.out, model_only)
    print(f"wrote {args.out}: {checkpoint.model} with {dict(args.arch)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
