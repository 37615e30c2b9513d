"""Rollout benchmark: rollout(base) against its base on the same seeded scenarios.

For each size it plays ``--scenarios`` seeded scenarios (``generate_scenario(N_T, N_R,
seed=SEED + i)``) with the base allocator and with ``Allocator("rollout", base=BASE, k=K,
...)``, and prints one markdown table row per size:

* the mean completion rate of each (%), the paired difference rollout - base (mean and
  standard deviation, in percentage points, with a paired t-test on the tasks completed:
  ``scipy.stats.ttest_rel``; "-" when every difference is the same), and the scenarios where
  rollout wins, ties and loses (on plain scenarios it never loses: docs/optimality.md, "The
  rollout planner");
* the time of one rollout decision (mean, 95th percentile and maximum, ms, over every
  decision of every episode) and of one base decision (mean, ms);
* the mean wall time of a rollout episode (s).

Run from the repository root (a few minutes; the table of docs/optimality.md)::

    .venv/bin/python benchmarks/rollout.py --sizes 50/6 50/12 --scenarios 50
    .venv/bin/python benchmarks/rollout.py --sizes 100/12 100/24 --scenarios 20
    .venv/bin/python benchmarks/rollout.py --sizes 100/24 --scenarios 5 --processes 2

Timings are wall-clock (``time.perf_counter``) on one thread per process; run it on a quiet
machine.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: other jobs share this machine

import numpy as np
from scipy import stats

from mrta import Allocator, generate_scenario

COLUMNS = (
    "size",
    "scenarios",
    "base_pct",
    "rollout_pct",
    "diff_pp",
    "diff_sd_pp",
    "t",
    "p",
    "wins",
    "ties",
    "losses",
    "decision_mean_ms",
    "decision_p95_ms",
    "decision_max_ms",
    "base_decision_mean_ms",
    "episode_s",
)


def _size(text: str) -> tuple[int, int]:
    tasks, slash, robots = text.partition("/")
    try:
        n_t, n_r = int(tasks), int(robots)
    except ValueError:
        n_t = n_r = 0
    if not slash or n_t < 1 or n_r < 1:
        raise argparse.ArgumentTypeError(f"size {text!r} must be TASKS/ROBOTS, e.g. 50/6")
    return n_t, n_r


def measure(
    n_tasks: int,
    n_robots: int,
    scenarios: int,
    *,
    base: str = "bigmrta",
    k: int = 5,
    horizon: int | None = None,
    processes: int = 1,
    seed: int = 0,
) -> dict[str, float | int | str]:
    """One table row: ``scenarios`` seeded scenarios of one size, base and rollout on each."""
    base_allocator = Allocator(base)
    rollout = Allocator("rollout", base=base, k=k, horizon=horizon, processes=processes)
    warm = generate_scenario(10, 2, seed=10**6)  # first-call costs out of the timings
    base_allocator.run(warm)
    rollout.run(warm)
    base_rate, rollout_rate, times, base_times, walls = [], [], [], [], []
    base_done: list[int] = []
    rollout_done: list[int] = []
    for i in range(scenarios):
        scenario = generate_scenario(n_tasks, n_robots, seed=seed + i)
        plain = base_allocator.run(scenario)
        start = time.perf_counter()
        planned = rollout.run(scenario)
        walls.append(time.perf_counter() - start)
        base_rate.append(plain.completion_rate)
        rollout_rate.append(planned.completion_rate)
        base_done.append(len(plain.completed))
        rollout_done.append(len(planned.completed))
        times.append(planned.decision_times)
        base_times.append(plain.decision_times)
    close = getattr(rollout.policy, "close", None)
    if callable(close):
        close()
    # Paired differences in whole tasks (exact integers), reported in percentage points.
    gained = np.array(rollout_done) - np.array(base_done)
    diff = 100.0 * gained / n_tasks
    t_stat, p_value = float("nan"), float("nan")
    if gained.size > 1 and np.ptp(gained) > 0:
        test = stats.ttest_rel(rollout_done, base_done)
        t_stat, p_value = float(test.statistic), float(test.pvalue)
    decisions = 1e3 * np.concatenate(times)
    return {
        "size": f"{n_tasks}/{n_robots}",
        "scenarios": scenarios,
        "base_pct": 100.0 * float(np.mean(base_rate)),
        "rollout_pct": 100.0 * float(np.mean(rollout_rate)),
        "diff_pp": float(diff.mean()),
        "diff_sd_pp": float(diff.std(ddof=1)) if diff.size > 1 else 0.0,
        "t": t_stat,
        "p": p_value,
        "wins": int((diff > 0).sum()),
        "ties": int((diff == 0).sum()),
        "losses": int((diff < 0).sum()),
        "decision_mean_ms": float(decisions.mean()),
        "decision_p95_ms": float(np.percentile(decisions, 95)),
        "decision_max_ms": float(decisions.max()),
        "base_decision_mean_ms": 1e3 * float(np.concatenate(base_times).mean()),
        "episode_s": float(np.mean(walls)),
    }


def _p(value: float) -> str:
    if value != value:  # nan: no spread in the differences
        return "-"
    return f"{value:.1e}" if value < 1e-3 else f"{value:.3f}"


def table(rows: Sequence[dict[str, float | int | str]], base: str) -> str:
    """The markdown table of ``rows`` (see the module docstring for the columns)."""
    head = (
        f"| size | scenarios | {base} % | rollout % | diff (pp) | t | p | wins/ties/losses "
        "| decision mean (ms) | p95 (ms) | max (ms) | base decision (ms) | episode (s) |"
    )
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for r in rows:
        t = "-" if r["t"] != r["t"] else f"{r['t']:.2f}"
        lines.append(
            f"| {r['size']} | {r['scenarios']} | {r['base_pct']:.1f} | {r['rollout_pct']:.1f} "
            f"| {r['diff_pp']:+.2f} (sd {r['diff_sd_pp']:.2f}) | {t} | {_p(float(r['p']))} "
            f"| {r['wins']}/{r['ties']}/{r['losses']} | {r['decision_mean_ms']:.2f} "
            f"| {r['decision_p95_ms']:.2f} | {r['decision_max_ms']:.1f} "
            f"| {r['base_decision_mean_ms']:.3f} | {r['episode_s']:.2f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--sizes", nargs="+", type=_size, default=[(50, 6), (50, 12)], metavar="TASKS/ROBOTS"
    )
    parser.add_argument("--scenarios", type=int, default=20, help="scenarios per size")
    parser.add_argument("--base", default="bigmrta", help="the base allocator (default bigmrta)")
    parser.add_argument("--k", type=int, default=5, help="candidate tasks (default 5)")
    parser.add_argument("--horizon", type=int, default=None, help="truncate continuations")
    parser.add_argument("--processes", type=int, default=1, help="worker processes")
    parser.add_argument("--seed", type=int, default=0, help="scenario i has seed SEED + i")
    parser.add_argument("--csv", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    if args.scenarios < 1:
        parser.error(f"--scenarios: {args.scenarios} must be >= 1")
    print(
        "command: python benchmarks/rollout.py " + " ".join(sys.argv[1:] if argv is None else argv)
    )
    rows = []
    for n_t, n_r in args.sizes:
        rows.append(
            measure(
                n_t,
                n_r,
                args.scenarios,
                base=args.base,
                k=args.k,
                horizon=args.horizon,
                processes=args.processes,
                seed=args.seed,
            )
        )
        print(f"  {n_t}/{n_r}: done", file=sys.stderr, flush=True)
    print(table(rows, args.base))
    if args.csv is not None:
        args.csv.parent.mkdir(parents=True, exist_ok=True)
        with open(args.csv, "w", newline="", encoding="utf-8") as f:
            writer = csv.DictWriter(f, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
