"""The ``mrta`` command line. Each subcommand is a module of ``mrta.commands`` with
``add_parser(subparsers)``; it sets ``func(args) -> int`` on its parser."""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import mrta.commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mrta", description="Multi-robot task allocation by maximum-weight bigraph matching."
    )
    parser.add_argument("--version", action="version", version=f"mrta {mrta.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(mrta.commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"mrta.commands.{info.name}")
        module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"mrta {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"mrta {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
