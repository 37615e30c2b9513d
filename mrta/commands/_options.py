"""Argument types, generator options and plugin options shared by several subcommands.

Plugin options (``--option NAME.KEY=VALUE``): :func:`plugin_option` splits one (an argparse
type), :func:`group_plugin_options` gathers them per plugin as raw text, and
:func:`typed_plugin_options` converts each plugin's values by its factory's declared signature
(``plugins.registry().parse_options``: ``bool`` takes true/false/yes/no/on/off/1/0, numbers
must be numbers, ``Literal`` values must be among the allowed ones, an unknown option is an
error), so that ``capam.sample=False`` is the boolean False, not the text ``'False'``.

Scenario groups of the benchmark scripts (``--sizes`` generated on validation seeds, or
``--files``): :func:`add_scenario_group_options` and :func:`scenario_groups`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from mrta.scenario import Scenario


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


def size(text: str) -> Any:
    """An ``NTxNR`` size (``50x6``) for argparse."""
    from mrta.bench.grid import Size

    try:
        return Size.parse(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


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
        "--capacity",
        type=positive_int,
        nargs="+",
        default=[6],
        metavar="C",
        help="robot payload C_max, units (default 6); LOW HIGH: a mixed fleet, each robot's "
        "drawn uniformly",
    )
    g.add_argument(
        "--range",
        type=positive_float,
        nargs="+",
        default=[4.0],
        dest="range_km",
        metavar="KM",
        help="robot range Delta_max, km (default 4); LOW HIGH: per robot, uniform",
    )
    g.add_argument(
        "--speed",
        type=positive_float,
        nargs="+",
        default=[0.01],
        metavar="KM_S",
        help="km/s (default 0.01); LOW HIGH: per robot, uniform",
    )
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
    g.add_argument(
        "--clusters",
        type=nonnegative_int,
        default=0,
        metavar="K",
        help="task locations around K cluster centres (default 0: uniform, the paper's)",
    )
    g.add_argument(
        "--cluster-spread",
        type=positive_float,
        default=0.05,
        metavar="KM",
        help="standard deviation of a task's offset from its cluster centre, km (default 0.05)",
    )
    g.add_argument(
        "--cluster-deadline-width",
        type=positive_float,
        default=1.0,
        metavar="W",
        help="each cluster's deadline window, a fraction (0, 1] of the deadline range "
        "(default 1: deadlines independent of the layout)",
    )
    g.add_argument(
        "--route-slack",
        type=nonnegative_float,
        nargs=2,
        default=None,
        metavar=("LOW", "HIGH"),
        help="deadlines laid along a greedy plan of the fleet: the time it completes a task "
        "plus a slack uniform in [LOW, HIGH] s (default: --deadline's uniform draw)",
    )
    g.add_argument(
        "--problem",
        default="collective-transport",
        metavar="NAME",
        help="the registered Problem that plays the scenario (default collective-transport; "
        "see mrta plugins)",
    )
    v = parser.add_argument_group(
        "variants (scenario format 2; docs/problem.md, section 3)",
        "Drawn after the depot and tasks: the same seed gives the plain scenario's tasks.",
    )
    v.add_argument(
        "--release-fraction",
        type=probability,
        default=0.0,
        metavar="F",
        help="fraction of tasks released after t = 0 (default 0)",
    )
    v.add_argument(
        "--release-window",
        type=nonnegative_float,
        nargs=2,
        default=(0.0, 300.0),
        metavar=("A", "B"),
        help="release times uniform in [A, min(B, deadline)), s (default 0 300)",
    )
    v.add_argument(
        "--failure-fraction",
        type=probability,
        default=0.0,
        metavar="F",
        help="fraction of robots that fail (default 0)",
    )
    v.add_argument(
        "--failure-window",
        type=nonnegative_float,
        nargs=2,
        default=(50.0, 400.0),
        metavar=("A", "B"),
        help="failure times uniform in (A, B], s (default 50 400)",
    )


def _fleet_value(option: str, values: Sequence[float]) -> Any:
    """One value: the fleet's; two: (LOW, HIGH) per-robot draws; else a ValueError."""
    if len(values) == 1:
        return values[0]
    if len(values) == 2:
        if values[0] > values[1]:
            raise ValueError(f"{option}: {values[0]} {values[1]} must be LOW HIGH with LOW <= HIGH")
        return (values[0], values[1])
    raise ValueError(f"{option}: give one value (the fleet) or LOW HIGH, not {len(values)}")


def generator_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    """``generate_scenario`` keywords from the generator options (variants only when asked)."""
    kwargs = {
        "capacity": _fleet_value("--capacity", args.capacity),
        "range": _fleet_value("--range", args.range_km),
        "speed": _fleet_value("--speed", args.speed),
        "demand": tuple(args.demand),
        "deadline": tuple(args.deadline),
        "area": args.area,
    }
    if getattr(args, "problem", "collective-transport") != "collective-transport":
        kwargs["problem"] = args.problem
    if getattr(args, "clusters", 0):
        kwargs["clusters"] = args.clusters
        kwargs["cluster_spread"] = args.cluster_spread
    if getattr(args, "cluster_deadline_width", 1.0) != 1.0:
        kwargs["cluster_deadline_width"] = args.cluster_deadline_width
    if getattr(args, "route_slack", None) is not None:
        kwargs["route_slack"] = tuple(args.route_slack)
    if getattr(args, "release_fraction", 0.0):
        kwargs["release_fraction"] = args.release_fraction
        kwargs["release_window"] = tuple(args.release_window)
    if getattr(args, "failure_fraction", 0.0):
        kwargs["failure_fraction"] = args.failure_fraction
        kwargs["failure_window"] = tuple(args.failure_window)
    return kwargs


def add_option_argument(parser: argparse.ArgumentParser, example: str) -> None:
    """``--option NAME.KEY=VALUE`` (repeatable, gathered in ``args.options``), as ``mrta run``
    and ``mrta benchmark`` take it; ``example`` ends the help text."""
    parser.add_argument(
        "--option",
        action="append",
        type=plugin_option,
        default=[],
        dest="options",
        metavar="ALLOCATOR.KEY=VALUE",
        help="an option of an allocator, checked against the options its plugin declares "
        f"(types and allowed values; booleans true/false), e.g. {example}; repeatable",
    )


def plugin_option(text: str) -> tuple[str, str, str]:
    """``NAME.KEY=VALUE`` -> (name, key, value text); an argparse error otherwise.

    The first dot ends the name (plugin names hold none), so a value may hold dots:
    ``bigcam.checkpoint=runs/a.b/model.pt``. The value stays text: see
    :func:`typed_plugin_options`.
    """
    name, dot, rest = text.partition(".")
    key, eq, value = rest.partition("=")
    if not (name.strip() and dot and key.strip() and eq):
        raise argparse.ArgumentTypeError(
            f"{text!r} must be NAME.KEY=VALUE, e.g. bigcam.checkpoint=runs/bigcam/model.pt"
        )
    return name.strip(), key.strip(), value


def group_plugin_options(items: Iterable[tuple[str, str, str]]) -> dict[str, dict[str, str]]:
    """(name, key, value) triples -> {name: {key: value text}}; a key given twice for one
    plugin is a ValueError naming it."""
    out: dict[str, dict[str, str]] = {}
    for name, key, value in items:
        mine = out.setdefault(name, {})
        if key in mine:
            raise ValueError(f"--option {name}.{key} is given twice ({mine[key]!r} and {value!r})")
        mine[key] = value
    return out


def typed_plugin_options(
    raw: Mapping[str, Mapping[str, str]], kinds: Sequence[str] = ("incentive", "policy")
) -> dict[str, dict[str, Any]]:
    """Convert each plugin's option texts by its declared signature.

    ``raw``: plugin name -> option -> text; the plugin is looked up among ``kinds`` in order
    (an allocator name is an incentive before a policy, as ``Allocator`` takes it). ValueError
    naming the plugin and the option when a name is not installed, an option is unknown, or a
    value does not fit its type or allowed values.
    """
    from mrta import plugins

    reg = plugins.registry()
    out: dict[str, dict[str, Any]] = {}
    for name, values in raw.items():
        kind = next((k for k in kinds if name in reg.entries[k]), None)
        if kind is None:
            known = sorted({n for k in kinds for n in reg.entries[k]})
            raise ValueError(
                f"--option {name}.{next(iter(values), 'KEY')}=...: {name!r} is not an installed "
                f"{' or '.join(kinds)}; installed: {', '.join(known) or 'none'}"
            )
        out[name] = reg.parse_options(kind, name, values)
    return out


def add_scenario_group_options(parser: argparse.ArgumentParser) -> None:
    """``--sizes``, ``--files``, ``--count``, ``--seed``: what :func:`scenario_groups` plays."""
    from mrta.analysis.validate import SEED

    parser.add_argument("--sizes", type=size, nargs="+", metavar="NTxNR")
    parser.add_argument("--files", nargs="+", metavar="PATH", help="scenario files or folders")
    parser.add_argument("--count", type=positive_int, default=10, help="scenarios per size")
    parser.add_argument(
        "--seed", type=int, default=SEED, help="scenario k of a size has seed SEED + k"
    )


def scenario_groups(
    parser: argparse.ArgumentParser, args: argparse.Namespace, **generator: Any
) -> dict[str, list[Scenario]]:
    """Each group's scenarios, by label: a size's generated ones (``NTxNR``, seeds SEED + k,
    ``generator`` passed to :func:`mrta.generate_scenario`), then a file's or folder's (its name).

    Refuses (``parser.error``) no group at all, seeds that reach the benchmark's test seeds, and
    a path that is no scenario file or folder of them.
    """
    from mrta.analysis.validate import TEST_SEEDS
    from mrta.scenario import Scenario, generate_scenario, load_scenarios

    if not args.sizes and not args.files:
        parser.error("give --sizes or --files")
    if args.sizes and args.seed < TEST_SEEDS:
        parser.error(
            f"--seed: {args.seed} would play the benchmark's test seeds 0..{TEST_SEEDS - 1}"
        )
    out = {
        f"{g.n_tasks}x{g.n_robots}": [
            generate_scenario(g.n_tasks, g.n_robots, seed=args.seed + k, **generator)
            for k in range(args.count)
        ]
        for g in args.sizes or []
    }
    for path in map(Path, args.files or []):
        try:
            out[path.name] = [Scenario.load(path)] if path.is_file() else load_scenarios(path)
        except (OSError, ValueError) as exc:
            parser.error(f"--files: {exc}")
        if not out[path.name]:
            parser.error(f"--files: {path} holds no *.json scenario file")
    return out
