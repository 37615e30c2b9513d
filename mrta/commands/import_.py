"""``mrta import vrplib``: standard instances in, as scenario files (docs/optimality.md)."""

from __future__ import annotations

import argparse
from pathlib import Path

from mrta.files import atomic_path, check_writable_dir


def add_parser(sub: argparse._SubParsersAction) -> None:
    from mrta.instances import SHIPPED

    p = sub.add_parser(
        "import",
        help="read standard instances (VRPLIB) into scenario files",
        description="Read instances of another format into mrta scenario files.",
    )
    formats = p.add_subparsers(dest="format", metavar="FORMAT", required=True)
    v = formats.add_parser(
        "vrplib",
        help="a VRPLIB instance (VRPTW, multi-trip VRPTW with release dates)",
        description="Write the scenario of a VRPLIB instance to DIR/NAME.json: clients -> tasks "
        "(demand as given, deadline = time-window close, release date -> release), CAPACITY -> "
        "capacity, speed 1, a range that never binds, N_R = VEHICLES or the number of routes of "
        "--solution; service and ready times are dropped (docs/optimality.md). With --solution "
        "its routes are written beside it as DIR/NAME.sol, the plan of the routes allocator.",
    )
    v.add_argument(
        "instance",
        metavar="INSTANCE",
        help=f"a .vrp file, or the name of a shipped instance ({', '.join(SHIPPED)})",
    )
    v.add_argument(
        "--solution",
        metavar="SOL",
        default=None,
        help="its solution (a VRPLIB .sol or a JSON list of routes): N_R = its number of "
        "routes; 'best': INSTANCE's best-known solution beside it (INSTANCE.sol)",
    )
    v.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    v.set_defaults(func=run)


def _instance_path(text: str) -> Path:
    from mrta.instances import SHIPPED, shipped_instance

    path = Path(text)
    if not path.exists() and text in SHIPPED:
        return shipped_instance(text)
    return path


def run(args: argparse.Namespace) -> int:
    import vrplib

    from mrta.instances import import_vrplib

    check_writable_dir(args.out)  # fail now, not after reading
    instance = _instance_path(args.instance)
    solution = None
    if args.solution is not None:
        solution = instance.with_suffix(".sol") if args.solution == "best" else Path(args.solution)
        if args.solution == "best" and not solution.is_file():
            raise ValueError(f"--solution best: no best-known solution {solution} beside it")
    imported = import_vrplib(instance, solution)
    scenario = imported.scenario
    target = scenario.save(args.out / f"{scenario.name}.json")
    released = int((scenario.task_release > 0).sum())
    fleet = (
        f"the {scenario.n_robots} routes of {solution.name}" if solution is not None else "VEHICLES"
    )
    print(
        f"wrote {target}: {scenario.n_tasks} tasks, {scenario.n_robots} robots ({fleet}), "
        f"capacity {scenario.capacity}, range {scenario.range:.6g}, speed 1, "
        f"{released} task(s) released after t = 0"
    )
    if imported.routes is not None:
        assert solution is not None
        plan = args.out / f"{scenario.name}.sol"
        if not (plan.exists() and plan.resolve() == solution.resolve()):  # never over its source
            with atomic_path(plan) as tmp:
                vrplib.write_solution(tmp, imported.routes, {"Source": solution.name})
        print(
            f"wrote {plan}: its routes (mrta run --scenario {target} --allocator routes "
            f"--option routes.solution={plan})"
        )
    if imported.dropped:
        print(f"dropped (each only relaxes the instance): {', '.join(imported.dropped)}")
    return 0
