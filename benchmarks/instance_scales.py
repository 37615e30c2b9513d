"""How far a scenario's scales are from the paper's generator, the distribution the v0 models
were trained on (docs/env.md, "Units").

A v0 network (the shipped CapAM) reads the paper's km, s and units of demand; with
``units="scenario"`` an instance's lengths, times and demand are first mapped into the paper's
(:func:`mrta.features.units_v0`). The mapping puts the mean task distance and the horizon
where the paper has them, but not the ratios between them: how long a trip takes against the
horizon and how early the first deadlines fall stay the instance's own. This prints those
ratios per scenario file, beside the paper's generator at the same size (the mean over
``--count`` validation seeds):

- *trip / H*: the mean depot-to-task distance over (mean speed x horizon H), the share of the
  horizon a trip out takes;
- *mapped speed, km/s*: the mean robot speed as a v0 network reads it under
  ``units="scenario"`` (the paper's robots: 0.01);
- *earliest deadline / H*, *median deadline / H*: the tasks' deadlines against the horizon;
- *released later*: the share of tasks released after t = 0.

    python benchmarks/instance_scales.py results/imported/imp results/imported/imp1000
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mrta import Scenario, generate_scenario
from mrta.commands._options import positive_int
from mrta.features import PAPER_DISTANCE, TIME_SCALE

#: The first scenario seed of the paper rows (validation seeds, never the test seeds).
FIRST_SEED = 10_000
#: The columns, in the table's order.
COLUMNS = ("trip_share", "mapped_speed", "earliest_deadline", "median_deadline", "released_later")


def scales(scenario: Scenario) -> dict[str, float]:
    """The :data:`COLUMNS` of one scenario (ratios; ``mapped_speed`` in km/s)."""
    distance = np.hypot(*(scenario.task_xy - scenario.depot).T)
    horizon = float(scenario.deadline.max())
    speed = float(np.mean(scenario.robot_speed))
    mean = float(distance.mean())
    length = PAPER_DISTANCE / mean if mean > 0 else 1.0
    release = scenario.task_release
    return {
        "trip_share": mean / (speed * horizon),
        "mapped_speed": speed * length / (TIME_SCALE / horizon),
        "earliest_deadline": float(scenario.deadline.min()) / horizon,
        "median_deadline": float(np.median(scenario.deadline)) / horizon,
        "released_later": float(np.mean(release > 0)) if release is not None else 0.0,
    }


def files_of(paths: Sequence[Path]) -> list[Path]:
    """The scenario files given, a folder standing for its ``*.json`` (sorted)."""
    found: list[Path] = []
    for path in paths:
        if path.is_dir():
            inside = sorted(path.glob("*.json"))
            if not inside:
                raise ValueError(f"{path}: no scenario file (*.json) in the folder")
            found.extend(inside)
        elif path.is_file():
            found.append(path)
        else:
            raise ValueError(f"{path}: no such file or folder")
    return found


def row(name: str, n_tasks: int, n_robots: int, values: dict[str, float]) -> str:
    cells = " | ".join(
        f"{values[c]:.4f}" if c == "mapped_speed" else f"{values[c]:.3f}" for c in COLUMNS
    )
    return f"| {name} | {n_tasks} | {n_robots} | {cells} |"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("paths", nargs="+", type=Path, help="scenario files or folders of them")
    parser.add_argument(
        "--count", type=positive_int, default=10, help="paper scenarios per size (default 10)"
    )
    args = parser.parse_args(argv)
    try:
        files = files_of(args.paths)
        scenarios = [(f.stem, Scenario.load(f)) for f in files]
    except ValueError as exc:
        parser.error(str(exc))
    print(
        "| scenario | N_T | N_R | trip / H | mapped speed, km/s | earliest deadline / H "
        "| median deadline / H | released later |"
    )
    print("|---|--:|--:|--:|--:|--:|--:|--:|")
    sizes: list[tuple[int, int]] = []
    for name, scenario in scenarios:
        print(row(name, scenario.n_tasks, scenario.n_robots, scales(scenario)))
        if (scenario.n_tasks, scenario.n_robots) not in sizes:
            sizes.append((scenario.n_tasks, scenario.n_robots))
    for n_tasks, n_robots in sizes:
        paper: list[dict[str, Any]] = [
            scales(generate_scenario(n_tasks, n_robots, seed=FIRST_SEED + k))
            for k in range(args.count)
        ]
        mean = {c: float(np.mean([p[c] for p in paper])) for c in COLUMNS}
        print(row(f"paper's generator ({args.count} seeds)", n_tasks, n_robots, mean))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
