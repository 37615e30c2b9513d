"""``mrta benchmark``: the paper's evaluation (docs/evaluation.md) for the installed allocators."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from mrta.commands._options import (
    add_option_argument,
    group_plugin_options,
    nonnegative_int,
    positive_float,
    positive_int,
    size,
    typed_plugin_options,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "benchmark",
        help="compare allocators on the paper's evaluation grid",
        description="Play every allocator on the same scenario sets (the paper's 8 sizes x 100 "
        "scenarios by default), then write results.csv, summary.json, report.md and PNG plots "
        "to --out and print a summary (the full tables are in report.md). Scenario files are "
        "written once to --scenarios and reused. Ctrl-C stops handing out episodes and waits "
        "for the running ones (a second Ctrl-C stops at once); the rows done are saved and "
        "--resume continues.",
    )
    p.add_argument(
        "--quick",
        action="store_true",
        help="a few scenarios at the small sizes (50x6 50x12 100x12 100x24, 10 "
        "each; --sizes and --count override); output in results/quick",
    )
    p.add_argument(
        "--sizes",
        type=size,
        nargs="+",
        default=None,
        metavar="NTxNR",
        help="sizes N_TxN_R (default: the paper's 50x6 50x12 100x12 100x24 250x30 "
        "250x60 500x60 500x120)",
    )
    p.add_argument(
        "--count", type=positive_int, default=None, help="scenarios per size (default 100)"
    )
    p.add_argument(
        "--suite",
        choices=("paper", "mixed-fleet", "dynamic", "faults", "all-variants", "routes"),
        default="paper",
        help="the scenario distribution (docs/benchmarks.md): the paper's grid (default), a "
        "variant suite at 50x6 100x12 250x30 500x60 (mixed fleets, tasks that appear, robots "
        "that fail, all three) or routes at 100x10 250x25 500x50 (VRPLIB units, deadlines "
        "along routes)",
    )
    p.add_argument(
        "--problem",
        default="collective-transport",
        metavar="NAME",
        help="the registered Problem the generated scenarios name (default collective-transport)",
    )
    p.add_argument(
        "--files",
        type=Path,
        nargs="+",
        default=None,
        metavar="DIR",
        help="play the scenario files (*.json) of each folder instead, one group per folder "
        "(e.g. instances imported with `mrta import vrplib`); --sizes, --count, --suite and "
        "--seed do not apply",
    )
    p.add_argument(
        "--allocators",
        nargs="+",
        default=None,
        metavar="NAME",
        help="allocators to run (default: every installed incentive and policy; "
        "those that cannot be built are skipped with a warning)",
    )
    add_option_argument(p, "bigcam.checkpoint=runs/bigcam/model.pt")
    p.add_argument(
        "--scenarios",
        type=Path,
        default=Path("results/scenarios"),
        help="folder of the scenario sets (default results/scenarios)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        help="output folder (default results/benchmark, or results/quick)",
    )
    p.add_argument(
        "--seed",
        type=nonnegative_int,
        default=0,
        help="scenario k of each size has seed SEED + k (default 0)",
    )
    p.add_argument(
        "--workers", type=positive_int, default=None, help="parallel workers (default: all cores)"
    )
    p.add_argument(
        "--backend",
        choices=("serial", "process", "ray"),
        default=None,
        help="where episodes run (default process; ray with --address)",
    )
    p.add_argument(
        "--address",
        default=None,
        help="Ray cluster address (ray backend; default: a local Ray instance)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep the rows of an existing results.csv in --out and play the rest; refused "
        "if they were made with other settings (run.json beside it)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the rows saved in --out (without it, or --resume, saved rows are kept "
        "and the command refuses to run)",
    )
    p.add_argument(
        "--episode-timeout",
        type=positive_float,
        default=None,
        metavar="S",
        help="stop an episode that plays longer than S seconds; its row gets status "
        "'timeout' and stays out of the statistics (default: no limit)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from mrta.bench import (
        QUICK_COUNT,
        QUICK_SIZES,
        BenchmarkConfig,
        BenchmarkInterrupted,
        run_benchmark,
    )
    from mrta.bench.grid import PAPER_COUNT

    backend = args.backend or ("ray" if args.address else "process")
    if args.address and backend != "ray":
        raise ValueError(f"--address applies only to --backend ray, not {backend}")
    options: dict[str, dict[str, Any]] = typed_plugin_options(group_plugin_options(args.options))
    from mrta.bench.suites import suite

    chosen = suite(args.suite)
    if args.files and (args.sizes or args.count or args.suite != "paper" or args.quick):
        raise ValueError(
            "--files: plays the given folders; --sizes, --count, --suite and "
            "--quick do not apply to it"
        )
    quick_sizes = QUICK_SIZES if chosen.name == "paper" else chosen.sizes[:2]
    sizes = args.sizes or (quick_sizes if args.quick else chosen.sizes)
    count = args.count or (QUICK_COUNT if args.quick else PAPER_COUNT)
    out = args.out or Path("results/quick" if args.quick else "results/benchmark")
    config = BenchmarkConfig(
        sizes=tuple(sizes),
        count=count,
        suite=chosen.name,
        files=tuple(args.files or ()),
        problem=args.problem,
        allocators=args.allocators,
        options=options,
        scenarios=args.scenarios,
        out=out,
        seed=args.seed,
        backend=backend,
        workers=args.workers,
        address=args.address,
        resume=args.resume,
        overwrite=args.overwrite,
        episode_timeout=args.episode_timeout,
        progress=not args.no_progress,
        command=" ".join(["mrta"] + [shlex.quote(a) for a in sys.argv[1:]])
        if sys.argv and sys.argv[0].endswith("mrta")
        else "mrta benchmark",
    )
    try:
        result = run_benchmark(config)
    except BenchmarkInterrupted as stop:
        print(
            f"mrta benchmark: interrupted: {stop.done}/{stop.total} rows saved in "
            f"{stop.path}; run the same command with --resume to continue",
            file=sys.stderr,
        )
        return 130
    print(result.summary())
    print()
    print(
        f"{result.episodes_run} episodes in {result.wall_time_s:.1f} s; wrote "
        + ", ".join(
            str(result.files[k]) for k in ("csv", "summary", "report", "boxplot", "time_plot")
        )
    )
    return 0
