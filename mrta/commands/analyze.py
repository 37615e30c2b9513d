"""``mrta analyze sinkhorn``: learned vs expert bigraph weights over training checkpoints;
``mrta analyze validate``: choose a learned model's checkpoint on validation scenarios;
``mrta analyze curves``: training runs' completion and throughput against steps."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from mrta.commands._options import nonnegative_int, positive_float, positive_int, size


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "analyze", help="analyses of allocators and training runs (sinkhorn, validate, curves)"
    )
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
    add_validate_parser(inner)
    c = inner.add_parser(
        "curves",
        help="training runs' completion and throughput against PPO steps",
        description="Plot the curve.csv of one or more `mrta train` run folders: the mean "
        "completion of the training episodes (sampled actions) with a moving average, and "
        "the env steps per second of each update (collection and update together); print "
        "each run's last step, recent completion and median throughput.",
    )
    c.add_argument("runs", nargs="+", type=Path, metavar="RUN", help="run folders (or curve.csv)")
    c.add_argument(
        "--window", type=positive_int, default=10, help="updates in the moving average (10)"
    )
    c.add_argument("--out", type=Path, default=Path("results/curves.png"), help="the PNG to write")
    c.set_defaults(func=run_curves)


def run_curves(args: argparse.Namespace) -> int:
    from mrta.analysis import curves
    from mrta.files import check_writable

    found = [curves.read(run) for run in args.runs]
    check_writable(args.out)
    curves.plot(found, args.out, window=args.window)
    print(f"{'run':<20} {'steps':>10} {'updates':>8} {'completion':>11} {'steps/s':>8}")
    for c in found:
        s = c.summary()
        print(
            f"{s['run']:<20} {s['steps']:>10} {s['updates']:>8} "
            f"{100 * s['completion_recent']:>10.1f}% {s['steps_per_s_median']:>8.1f}"
        )
    print(f"wrote {args.out}")
    return 0


def add_validate_parser(inner: argparse._SubParsersAction) -> None:
    from mrta.analysis.validate import SEED, TEST_SEEDS
    from mrta.bench.suites import SUITES

    v = inner.add_parser(
        "validate",
        help="choose a learned model's checkpoint on validation scenarios",
        description="Play every candidate checkpoint (a training run's milestones and latest "
        "model.pt, or the files given) and a reference allocator on the same validation "
        f"scenarios (seeds from {SEED}; the benchmark's test seeds 0..{TEST_SEEDS - 1} are "
        "refused), print each candidate's mean completion per group and its paired "
        "difference to the reference, and name the best; --ship writes the best as a "
        "model-only checkpoint. Writes validation.csv (every episode), validation.json, "
        "validation.md and validation.png to --out.",
    )
    v.add_argument(
        "--checkpoints",
        required=True,
        nargs="+",
        type=Path,
        metavar="PATH",
        help="checkpoint files, or folders (a training run: its checkpoints/ and model.pt)",
    )
    v.add_argument(
        "--model",
        default=None,
        help="the allocator that plays them (default: the learned model they name)",
    )
    v.add_argument(
        "--suites",
        nargs="+",
        default=["paper"],
        choices=list(SUITES),
        metavar="SUITE",
        help=f"suites to validate on ({', '.join(SUITES)}; default paper)",
    )
    v.add_argument(
        "--sizes",
        nargs="+",
        type=size,
        default=None,
        metavar="NTxNR",
        help="only these sizes of the suites (default: every size of each suite)",
    )
    v.add_argument(
        "--count", type=positive_int, default=20, help="scenarios per group (default 20)"
    )
    v.add_argument(
        "--seed",
        type=nonnegative_int,
        default=SEED,
        help=f"scenario k of a group has seed SEED + k (default {SEED}; >= {TEST_SEEDS})",
    )
    v.add_argument(
        "--reference", default="bigmrta", help="allocator to pair against (default bigmrta)"
    )
    v.add_argument(
        "--workers", type=positive_int, default=None, help="parallel episodes (default: cores)"
    )
    v.add_argument("--out", type=Path, default=Path("results/validate"), help="output folder")
    v.add_argument(
        "--ship",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the best candidate's model alone (no optimizer state) to FILE, e.g. "
        "plugins/capam/models/default.pt",
    )
    v.add_argument(
        "--cache",
        type=Path,
        default=None,
        metavar="FILE",
        help="a CSV file of episodes already played (the same allocator, checkpoint contents, "
        "scenario and episode seed): read instead of played; new episodes are appended "
        "(created if missing), so validating a run's next milestone plays only the new "
        "candidate and an interrupted validation keeps what it played",
    )
    v.add_argument("--no-progress", action="store_true")
    v.set_defaults(func=run_validate)


def run_validate(args: argparse.Namespace) -> int:
    import csv

    from mrta.analysis import validate
    from mrta.files import atomic_write, check_writable, check_writable_dir, write_json

    validate.check_seed(args.seed, args.count)
    validate.groups_of(args.suites, args.sizes)
    candidates = validate.run_candidates(args.checkpoints)
    check_writable_dir(args.out)
    if args.ship is not None:
        check_writable(args.ship)
    cache = None
    if args.cache is not None:
        check_writable(args.cache)
        cache = validate.EpisodeCache(args.cache)  # a bad file is refused before any episode
    result = validate.validate(
        candidates,
        model=args.model,
        suites=args.suites,
        sizes=args.sizes,
        count=args.count,
        seed=args.seed,
        reference=args.reference,
        workers=args.workers,
        progress=not args.no_progress,
        cache=cache,
    )

    def write_rows(f: Any) -> None:
        writer = csv.DictWriter(f, fieldnames=validate.EPISODE_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(result.rows)

    atomic_write(args.out / "validation.csv", write_rows)
    write_json(args.out / "validation.json", result.to_dict(), indent=1)
    table = result.report()
    atomic_write(args.out / "validation.md", lambda f: f.write(table + "\n"))
    validate.plot(result, args.out / "validation.png")
    print(table)
    best = result.best
    print(
        f"best: {best.checkpoint} ({best.steps} steps): {100 * best.completion:.2f} %, "
        f"{best.diff:+.2f} points vs {result.reference} (t-test p = {best.t_pvalue:.2g})"
    )
    if args.ship is not None:
        validate.ship(best.checkpoint, args.ship)
        print(f"shipped {best.checkpoint} to {args.ship}")
    print(f"wrote {args.out / 'validation.md'}, validation.csv, validation.json, validation.png")
    return 0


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
