"""``mrta generate``: write seeded scenario files."""

from __future__ import annotations

import argparse
from pathlib import Path

from mrta.commands._options import add_generator_options, generator_kwargs, positive_int
from mrta.scenario import generate_scenario


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "generate",
        help="write scenario files (mrta-scenario/1)",
        description="Write COUNT scenario files; file k uses seed SEED + k.",
    )
    add_generator_options(p)
    p.add_argument("--count", type=positive_int, default=1, help="number of scenarios")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    kwargs = generator_kwargs(args)
    for k in range(args.count):
        seed = args.seed + k
        name = f"scenario_{args.tasks}_{args.robots}_{seed:05d}"
        generate_scenario(args.tasks, args.robots, seed, **kwargs).save(args.out / f"{name}.json")
    print(
        f"wrote {args.count} scenario(s) of {args.tasks} tasks / {args.robots} robots to {args.out}"
    )
    return 0
