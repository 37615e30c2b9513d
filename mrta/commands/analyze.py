"""``mrta analyze sinkhorn``: learned vs expert bigraph weights over training checkpoints."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mrta.commands._options import nonnegative_int, positive_float, positive_int


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="analyses of allocators (sinkhorn)")
    inner = p.add_subparsers(dest="analysis", metavar="ANALYSIS", required=True)
    s = inner.add_parser(
        "sinkhorn",
        help="Sinkhorn divergence of a learned incentive's vs BiG-MRTA's weights",
        description="Average Sinkhorn divergence between a learned "
        "incentive's and BiG-MRTA's weight matrices over the same states, at "
        "every checkpoint of a folder (docs/sinkhorn.md has the definition).",
    )
    s.add_argument(
        "--checkpoints",
        required=True,
        type=Path,
        help="folder of *.pt checkpoints (or a training run folder)",
    )
    s.add_argument("--states", type=positive_int, default=1000, help="states (default 1000)")
    s.add_argument("--tasks", type=positive_int, default=50)
    s.add_argument("--robots", type=positive_int, default=6)
    s.add_argument("--seed", type=nonnegative_int, default=0)
    s.add_argument(
        "--reg",
        type=positive_float,
        default=0.05,
        help="entropic regularisation, km (default 0.05)",
    )
    s.add_argument(
        "--incentive",
        default=None,
        help="the learned incentive plugin that plays the checkpoints (default: the model "
        "the checkpoints name, e.g. bigcam)",
    )
    s.add_argument(
        "--out",
        type=Path,
        default=Path("results/sinkhorn"),
        help="output folder (sinkhorn.json, sinkhorn.csv, sinkhorn.png)",
    )
    s.add_argument("--no-progress", action="store_true")
    s.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mrta.analysis import sinkhorn
    from mrta.files import atomic_write, write_json

    checkpoints = sinkhorn.find_checkpoints(args.checkpoints)
    results = sinkhorn.analyze(
        checkpoints,
        args.states,
        args.seed,
        args.reg,
        args.tasks,
        args.robots,
        args.incentive,
        progress=not args.no_progress,
    )
    rows = [r.__dict__ for r in results]
    write_json(
        args.out / "sinkhorn.json",
        {
            "states": args.states,
            "reg_km": args.reg,
            "tasks": args.tasks,
            "robots": args.robots,
            "seed": args.seed,
            "checkpoints": rows,
        },
        indent=1,
    )
    lines = ["checkpoint,steps,mean,std,states"] + [
        f"{r.checkpoint},{r.steps},{r.mean:.6g},{r.std:.6g},{r.states}" for r in results
    ]
    atomic_write(args.out / "sinkhorn.csv", lambda f: f.write("\n".join(lines) + "\n"))
    sinkhorn.plot(results, args.out / "sinkhorn.png")
    print(f"{'steps':>10}  {'mean (km)':>10}  {'std':>8}  states  checkpoint")
    for r in results:
        print(f"{r.steps:>10}  {r.mean:>10.5f}  {r.std:>8.5f}  {r.states:>6}  {r.checkpoint}")
    print(f"wrote {args.out / 'sinkhorn.png'}, sinkhorn.csv, sinkhorn.json")
    print(json.dumps({"best_steps": min(results, key=lambda r: r.mean).steps}))
    return 0
