"""Distil a teacher into a trained CapAM on some scenarios; it keeps its own decisions on others.

`mrta train --init-from M --init-from-expert --teacher T` fits a trained model on T's decisions
over the whole training mix. Where T is better only on part of the mix (BiG-MRTA on deadlines
laid along routes, C1_10_1's structure; docs/training.md, "Session 25"), that fit pulls the
rest toward T too: the distilled model lost 9.5 points on the paper's sizes. This script
anchors the rest: it records T's decisions on the ``--teach`` mix and the model's own greedy
decisions on the ``--keep`` mix (self-distillation), fits the model on both at once
(:func:`mrta.rl.expert.warm_start`), and writes the result as a model-only checkpoint that
keeps the input's training metadata (its units among them), ready for `mrta train
--init-from`.

    python benchmarks/anchored_distil.py training/capam-routes/checkpoints/step-0000106496.pt \\
        --teach training/mixes/routes-only.json --keep training/mixes/wide.json \\
        --teach-episodes 60 --keep-episodes 120 --epochs 8 --lr 1e-4 --out runs/anchored.pt

``--train-only PREFIX`` fits only the weights whose names start with PREFIX and leaves the rest
as trained: ``--train-only distance_head`` on a model grafted with CapAM's distance head
(docs/learned.md) teaches only the state-dependent gain (docs/training.md, "Session 27").
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from mrta import Allocator
from mrta.commands._options import positive_int
from mrta.interfaces import DEPOT
from mrta.rl.checkpoint import Checkpoint, load_network, save_checkpoint, trained_units
from mrta.rl.expert import ExpertData, collect_expert_states, warm_start
from mrta.rl.mix import ScenarioMix


def concatenate(parts: Sequence[ExpertData], teacher: str) -> ExpertData:
    """One dataset of several, episodes renumbered so that none is shared (the last part's
    last episodes are the ones :func:`warm_start` holds out)."""
    episodes, offset = [], 0
    for part in parts:
        episodes.append(part.episode + offset)
        offset += int(part.episode.max()) + 1 if len(part) else 0
    return ExpertData(
        [o for part in parts for o in part.observations],
        np.concatenate([part.actions for part in parts]),
        [w for part in parts for w in part.weights],
        np.concatenate([part.returns for part in parts]),
        np.concatenate(episodes),
        [m for part in parts for m in part.matching],
        teacher,
    )


def load_mix(path: Path) -> ScenarioMix:
    try:
        return ScenarioMix.from_dict(json.loads(path.read_text()))
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path}: {exc}") from None


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("checkpoint", type=Path, help="the trained CapAM (v0) to distil into")
    parser.add_argument("--teach", type=Path, required=True, help="mix (JSON) the teacher plays")
    parser.add_argument("--keep", type=Path, required=True, help="mix (JSON) the model keeps")
    parser.add_argument("--teacher", default="bigmrta", help="the teacher allocator (bigmrta)")
    parser.add_argument("--teach-episodes", type=positive_int, default=60)
    parser.add_argument("--keep-episodes", type=positive_int, default=120)
    parser.add_argument("--epochs", type=positive_int, default=8)
    parser.add_argument("--lr", type=float, default=1e-4, help="Adam learning rate (1e-4)")
    parser.add_argument(
        "--drop-depot",
        action="store_true",
        help="leave out the teacher's depot choices (a matching's robot left without a task "
        "waits; a policy that imitates it may send every robot home at once)",
    )
    parser.add_argument(
        "--train-only",
        metavar="PREFIX",
        help="fit only the weights whose names start with PREFIX (the rest stays as trained)",
    )
    parser.add_argument("--seed", type=int, default=13)
    parser.add_argument("--threads", type=positive_int, default=2)
    parser.add_argument("--out", type=Path, required=True, help="the checkpoint written")
    args = parser.parse_args(argv)
    if not args.lr > 0:
        parser.error(f"--lr: {args.lr} must be > 0")
    if args.out.exists():
        parser.error(f"--out: {args.out} exists (give another path)")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        teach, keep = load_mix(args.teach), load_mix(args.keep)
        net, checkpoint = load_network(args.checkpoint, "capam")
        units = trained_units(checkpoint)
        if checkpoint.observation != "v0":
            raise ValueError(f"{args.checkpoint}: reads {checkpoint.observation}; this needs v0")
        teacher = None if args.teacher == "bigmrta" else Allocator(args.teacher)
        # the network's own decisions, without a bonus the file may record for play
        own = Allocator("capam", checkpoint=str(args.checkpoint), expert_bonus=0)
        if args.train_only is not None:
            if not any(n.startswith(args.train_only) for n, _ in net.named_parameters()):
                tops = sorted({n.split(".")[0] for n, _ in net.named_parameters()})
                raise ValueError(
                    f"--train-only: no weight starts with {args.train_only!r} "
                    f"(the network's: {', '.join(tops)})"
                )
            for name, weight in net.named_parameters():
                weight.requires_grad_(name.startswith(args.train_only))
    except ValueError as exc:
        print(f"anchored_distil: error: {exc}", file=sys.stderr)
        return 2
    torch.set_num_threads(args.threads)  # a learned plugin sets its own (1)
    seed = 1_000_003 * (args.seed + 1)
    kept = collect_expert_states(
        episodes=args.keep_episodes, seed=seed, mix=keep, teacher=own, units=units
    )
    taught = collect_expert_states(
        episodes=args.teach_episodes, seed=seed + 7919, mix=teach, teacher=teacher, units=units
    )
    if args.drop_depot:
        taught = taught.subset(np.flatnonzero(taught.actions != DEPOT))
    print(f"{len(kept)} states of the model's own, {len(taught)} of {args.teacher}'s")
    data = concatenate([kept, taught], f"{args.teacher} on {args.teach}, own on {args.keep}")
    report = warm_start(
        net, data, model="capam", epochs=args.epochs, lr=args.lr, seed=args.seed, log=print
    )
    print(f"agreement on the held-out (teacher's) states: {report['agreement']:.3f}")
    training = dict(checkpoint.training)
    training["anchored_distil"] = {
        "from": str(args.checkpoint),
        "teach": str(args.teach),
        "keep": str(args.keep),
        "teacher": args.teacher,
        "teach_episodes": args.teach_episodes,
        "keep_episodes": args.keep_episodes,
        "epochs": args.epochs,
        "lr": args.lr,
        "seed": args.seed,
        "drop_depot": args.drop_depot,
        "train_only": args.train_only,
        "agreement": report["agreement"],
    }
    out = Checkpoint(
        checkpoint.model,
        dict(checkpoint.arch),
        {k: v.detach().clone() for k, v in net.state_dict().items()},
        training,
        observation=checkpoint.observation,
    )
    save_checkpoint(args.out, out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
