"""The time scale of BiG-MRTA: alpha = 550 s (the paper's) against alpha = "deadline".

BiG-MRTA weighs an edge by exp(-t / alpha) with t the arrival time (docs/problem.md, 2.1).
The paper's alpha = 550 s is its latest deadline; standard instances use other units
(deadlines up to ~3000). ``alpha="deadline"`` takes the scenario's own scale: the latest
deadline of the tasks released so far. This script plays both (docs/optimality.md, "The time
scale"):

* on the shipped VRPLIB instances (``mrta.instances``), imported with N_R = the routes of their
  best-known solutions, where 100 % is reachable (the routes replayer reaches it): the
  completion rate of each alpha, Feas-Rnd and, with ``--learned``, CapAM and BiG-CAM as shipped
  (their time normalisation is the paper's 550 s too: reported, not changed here);
* on the paper grid (seeded scenarios ``generate_scenario(N_T, N_R, seed=k)``, k = 0..count-1,
  the benchmark's test scenarios): mean completion of each alpha and the paired tests
  (``mrta.bench.stats.paired_tests``: t-test and Wilcoxon) of deadline - 550.

Run from the repository root (about a minute on one core; ``--learned`` adds CapAM and BiG-CAM
on the 100-client instances)::

    .venv/bin/python benchmarks/time_scale.py
    .venv/bin/python benchmarks/time_scale.py --count 100 --sizes 50x6 100x12 250x30 --learned
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from collections.abc import Sequence
from typing import Any

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: other jobs share this machine

import numpy as np

from mrta import Allocator, generate_scenario
from mrta.bench.stats import paired_tests
from mrta.instances import SHIPPED, import_vrplib, shipped_instance, shipped_solution
from mrta.scenario import Scenario

ALPHAS: tuple[float | str, ...] = (550.0, "deadline")


def _size(text: str) -> tuple[int, int]:
    try:
        n_t, n_r = (int(v) for v in text.lower().replace("/", "x").split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} must be NTxNR, e.g. 50x6") from None
    if n_t < 1 or n_r < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: N_T and N_R must be >= 1")
    return n_t, n_r


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def completion(name: str, scenario: Scenario, seed: int = 0, **options: Any) -> float:
    """The completion rate of one episode of allocator ``name`` on ``scenario``."""
    return Allocator(name, seed=seed, **options).run(scenario).completion_rate


def with_fleet(scenario: Scenario, fleet: float) -> Scenario:
    """``scenario`` with round(fleet x N_R) robots (at least 1)."""
    if fleet == 1.0:
        return scenario
    data = scenario.to_dict()
    data["robots"]["count"] = max(1, round(fleet * scenario.n_robots))
    return Scenario.from_dict(data, name=scenario.name)


def instance_rows(
    learned: bool, learned_max_tasks: int, fleets: Sequence[float] = (1.0,)
) -> list[list[str]]:
    """One row per shipped instance and fleet: its size, largest deadline and each allocator's
    rate (%). A fleet f < 1 keeps round(f x routes) robots: 100 % may then be out of reach."""
    rows = []
    for name in SHIPPED:
        imported = import_vrplib(shipped_instance(name), shipped_solution(name))
        for fleet in fleets:
            scenario = with_fleet(imported.scenario, fleet)
            best = "-"
            if fleet == 1.0:
                with warnings.catch_warnings():
                    warnings.simplefilter("error")  # a skipped step: the plan did not replay
                    rate = completion("routes", scenario, routes=imported.routes)
                best = f"{100 * rate:.1f}"
            row = [
                name,
                str(scenario.n_tasks),
                str(scenario.n_robots),
                f"{float(scenario.deadline.max()):g}",
                best,
            ]
            row += [f"{100 * completion('bigmrta', scenario, alpha=a):.1f}" for a in ALPHAS]
            row.append(f"{100 * completion('feasrnd', scenario):.1f}")
            if learned:
                for model in ("capam", "bigcam"):
                    small = scenario.n_tasks <= learned_max_tasks
                    row.append(f"{100 * completion(model, scenario):.1f}" if small else "-")
            rows.append(row)
        print(f"  {name}: done", file=sys.stderr)
    return rows


def grid_rows(sizes: Sequence[tuple[int, int]], count: int) -> list[list[str]]:
    """One row per size: mean completion (%) of each alpha and the paired tests."""
    rows = []
    for n_t, n_r in sizes:
        rates: dict[float | str, list[float]] = {a: [] for a in ALPHAS}
        scales = []
        for k in range(count):
            scenario = generate_scenario(n_t, n_r, seed=k)
            scales.append(float(scenario.deadline.max()))
            for a in ALPHAS:
                rates[a].append(completion("bigmrta", scenario, alpha=a))
        base, new = np.array(rates[550.0]), np.array(rates["deadline"])
        test = paired_tests(new, base)
        diff = new - base
        rows.append(
            [
                f"{n_t}/{n_r}",
                str(count),
                f"{np.mean(scales):.1f}",
                f"{100 * base.mean():.2f}",
                f"{100 * new.mean():.2f}",
                f"{100 * test['mean_diff']:+.2f}",
                f"{test['t_pvalue']:.3g}",
                f"{test['w_pvalue']:.3g}",
                f"{int((diff > 1e-12).sum())}/{int((np.abs(diff) <= 1e-12).sum())}/"
                f"{int((diff < -1e-12).sum())}",
            ]
        )
        print(f"  {n_t}/{n_r}: done", file=sys.stderr)
    return rows


def table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--sizes", type=_size, nargs="+", default=[(50, 6), (100, 12)], metavar="NTxNR"
    )
    parser.add_argument("--count", type=_positive, default=20, help="scenarios per size")
    parser.add_argument("--learned", action="store_true", help="also CapAM and BiG-CAM (torch)")
    parser.add_argument(
        "--learned-max-tasks",
        type=_positive,
        default=100,
        help="play the learned models only on instances of at most this many tasks",
    )
    parser.add_argument(
        "--fleets",
        type=float,
        nargs="+",
        default=[1.0, 0.5],
        metavar="F",
        help="fleet sizes as fractions of the best-known routes (default 1 0.5; 1: 100 %% "
        "reachable)",
    )
    parser.add_argument("--no-instances", action="store_true")
    parser.add_argument("--no-grid", action="store_true")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    shown = sys.argv[1:] if argv is None else list(argv)
    print(f"command: {' '.join(['benchmarks/time_scale.py', *shown])}\n")
    if not args.no_instances:
        header = ["instance", "N_T", "N_R", "largest deadline", "best-known routes"]
        header += ["BiG-MRTA alpha=550", "BiG-MRTA alpha=deadline", "Feas-Rnd"]
        if args.learned:
            header += ["CapAM", "BiG-CAM"]
        print(
            "Completion (%) on the shipped VRPLIB instances (N_R = the routes of the best-known "
            "solution, or that times a fleet fraction)\n"
        )
        print(table(header, instance_rows(args.learned, args.learned_max_tasks, args.fleets)))
        print()
    if not args.no_grid:
        header = [
            "size",
            "scenarios",
            "mean largest deadline (s)",
            "alpha=550 (%)",
            "alpha=deadline (%)",
            "deadline - 550 (points)",
            "t-test p",
            "Wilcoxon p",
            "better/same/worse",
        ]
        print("BiG-MRTA on the paper grid (seeds 0..count-1)\n")
        print(table(header, grid_rows(args.sizes, args.count)))
        print()
    print(f"wall time {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
