"""``mrta generate``: write seeded scenario files."""

from __future__ import annotations

import argparse
from pathlib import Path

from mrta.commands._options import add_generator_options, generator_kwargs, positive_int
from mrta.files import check_writable_dir
from mrta.scenario import generate_scenario

#: Most scenario files one ``mrta generate`` writes without ``--yes`` (the paper's grid is 800).
MAX_COUNT = 100_000


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "generate",
        help="write scenario files (mrta-scenario/1, or /2 with variants)",
        description="Write COUNT scenario files; file k uses seed SEED + k.",
    )
    add_generator_options(p)
    p.add_argument(
        "--count",
        type=positive_int,
        default=1,
        help=f"number of scenarios (default 1; more than {MAX_COUNT:,} needs --yes)",
    )
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument(
        "--yes",
        "--force",
        action="store_true",
        dest="yes",
        help=f"write more than {MAX_COUNT:,} files",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.count > MAX_COUNT and not args.yes:
        raise ValueError(
            f"--count: {args.count} scenario files is more than {MAX_COUNT:,}; "
            "add --yes if you mean it"
        )
    check_writable_dir(args.out)  # fail now, not after the first file
    kwargs = generator_kwargs(args)
    for k in range(args.count):
        seed = args.seed + k
        name = f"scenario_{args.tasks}_{args.robots}_{seed:05d}"
        generate_scenario(args.tasks, args.robots, seed, **kwargs).save(args.out / f"{name}.json")
    print(
        f"wrote {args.count} scenario(s) of {args.tasks} tasks / {args.robots} robots to {args.out}"
    )
    return 0
