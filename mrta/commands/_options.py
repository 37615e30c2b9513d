"""Argument types and generator options shared by several subcommands."""

from __future__ import annotations

import argparse
import math
from typing import Any


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def nonnegative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} must be >= 0")
    return value


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None


def positive_float(text: str) -> float:
    value = _float(text)
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"{value} must be a finite number > 0")
    return value


def nonnegative_float(text: str) -> float:
    value = _float(text)
    if not value >= 0.0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{value} must be a finite number >= 0")
    return value


def probability(text: str) -> float:
    value = _float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"{value} must be in [0, 1]")
    return value


def add_generator_options(parser: argparse.ArgumentParser) -> None:
    """Options of ``generate_scenario`` (defaults: docs/problem.md, section 1.1)."""
    g = parser.add_argument_group("scenario generator")
    g.add_argument("--tasks", type=positive_int, default=50, help="N_T (default 50)")
    g.add_argument("--robots", type=positive_int, default=6, help="N_R (default 6)")
    g.add_argument("--seed", type=nonnegative_int, default=0, help="random seed (default 0)")
    g.add_argument(
        "--capacity", type=positive_int, default=6, help="robot payload C_max, units (default 6)"
    )
    g.add_argument(
        "--range",
        type=positive_float,
        default=4.0,
        dest="range_km",
        help="robot range Delta_max, km (default 4)",
    )
    g.add_argument("--speed", type=positive_float, default=0.01, help="km/s (default 0.01)")
    g.add_argument(
        "--demand",
        type=positive_int,
        nargs=2,
        default=(1, 10),
        metavar=("LOW", "HIGH"),
        help="integer demand bounds (default 1 10)",
    )
    g.add_argument(
        "--deadline",
        type=positive_float,
        nargs=2,
        default=(165.0, 550.0),
        metavar=("LOW", "HIGH"),
        help="deadline bounds, s (default 165 550)",
    )
    g.add_argument(
        "--area",
        type=positive_float,
        default=1.0,
        help="side of the square holding depot and tasks, km (default 1)",
    )


def generator_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    return {
        "capacity": args.capacity,
        "range": args.range_km,
        "speed": args.speed,
        "demand": tuple(args.demand),
        "deadline": tuple(args.deadline),
        "area": args.area,
    }
