"""A run's validation score against its training steps, from `mrta analyze validate` outputs.

Each `mrta analyze validate` writes `validation.csv` (every episode: the reference's and each
candidate's, by group and scenario). Runs made at different times (a milestone now, another
later) hold the same validation scenarios when they used the same seeds and groups, so their
candidates can be put on one curve: for each checkpoint, the paired difference to the reference
(percentage points) over the groups every checkpoint was played on, with a 95 % confidence
interval and the paired t-test's p. Prints a Markdown table and draws the curve.

    python benchmarks/validation_trend.py results/val-a/validation.csv \
        results/val-b/validation.csv --out docs/img/validation_trend.png

A checkpoint is known by its training steps (the first file that holds a step count wins; give
the files oldest first); `--exclude TEXT` leaves out checkpoints whose path contains TEXT (an
older model validated alongside), `--groups` picks the groups (default: those every checkpoint
has), `--start TEXT` places the checkpoint whose path contains TEXT at 0 steps: the model a
run started from (`--init-from`), whose file records the steps of its own run.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from mrta.analysis.validate import read_episodes
from mrta.bench.stats import paired_tests


@dataclass
class Point:
    """One checkpoint's paired difference to the reference over the common groups."""

    steps: int
    checkpoint: str
    n: int
    diff: float  # mean, percentage points
    half_width: float  # 95 % confidence half-width, points
    t_pvalue: float


def read_runs(
    paths: Sequence[Path], reference: str, exclude: Sequence[str] = (), start: str | None = None
) -> dict[int, tuple[str, dict[tuple[str, str], float]]]:
    """Per training step count: (checkpoint path, {(group, scenario): candidate - reference})
    in completion fraction; the reference is paired within each file. A checkpoint whose
    path contains ``start`` is put at 0 steps (the run's starting model)."""
    runs: dict[int, tuple[str, dict[tuple[str, str], float]]] = {}
    for path in paths:
        rows = read_episodes(path)
        ref = {
            (r["group"], r["scenario"]): float(r["completion_rate"])
            for r in rows
            if r["allocator"] == reference and not r["checkpoint"]
        }
        if not ref:
            raise ValueError(f"{path}: holds no episodes of the reference {reference!r}")
        by_checkpoint: dict[str, dict[tuple[str, str], float]] = {}
        steps_of: dict[str, int] = {}
        for r in rows:
            name = r["checkpoint"]
            if not name or any(text in name for text in exclude):
                continue
            key = (r["group"], r["scenario"])
            if key not in ref:
                raise ValueError(f"{path}: {key} has no {reference} episode to pair with")
            by_checkpoint.setdefault(name, {})[key] = float(r["completion_rate"]) - ref[key]
            steps_of[name] = 0 if start is not None and start in name else int(r["steps"])
        for name, diffs in by_checkpoint.items():
            runs.setdefault(steps_of[name], (name, diffs))
    if not runs:
        raise ValueError("no candidate checkpoints in the files given")
    if start is not None and not any(start in name for name, _ in runs.values()):
        raise ValueError(f"--start {start!r}: no checkpoint's path contains it")
    return runs


def trend(
    runs: dict[int, tuple[str, dict[tuple[str, str], float]]],
    groups: Sequence[str] | None = None,
) -> tuple[list[str], list[Point]]:
    """(the groups used, one :class:`Point` per checkpoint, by steps)."""
    have = [{g for g, _ in diffs} for _, diffs in runs.values()]
    common = sorted(set.intersection(*have)) if groups is None else list(groups)
    for steps, (name, diffs) in runs.items():
        lacking = set(common) - {g for g, _ in diffs}
        if lacking:
            raise ValueError(f"{name} ({steps} steps) was not played on {sorted(lacking)}")
    if not common:
        raise ValueError("the checkpoints share no validation group")
    points = []
    for steps in sorted(runs):
        name, diffs = runs[steps]
        d = 100 * np.array([v for (g, _), v in sorted(diffs.items()) if g in common])
        n = d.size
        sem = d.std(ddof=1) / np.sqrt(n) if n > 1 else float("nan")
        half = float(stats.t.ppf(0.975, n - 1) * sem) if n > 1 else float("nan")
        if n > 1 and np.ptp(d) < 1e-9:  # every difference the same: no spread to test
            half, p = 0.0, (0.0 if abs(d[0]) > 1e-9 else 1.0)
        elif n < 2:
            p = 1.0
        else:  # the differences against zero: the benchmark's paired t-test
            p = paired_tests(d, np.zeros(n))["t_pvalue"]
        points.append(Point(steps, name, n, float(d.mean()), half, p))
    return common, points


def table(points: Sequence[Point], reference: str) -> str:
    lines = [
        f"| steps | checkpoint | scenarios | vs {reference} (points) | 95 % CI | p (t) |",
        "|--:|---|--:|--:|--:|--:|",
    ]
    for p in points:
        lines.append(
            f"| {p.steps} | {Path(p.checkpoint).name} | {p.n} | {p.diff:+.2f} | "
            f"{p.diff - p.half_width:+.2f} .. {p.diff + p.half_width:+.2f} | {p.t_pvalue:.2g} |"
        )
    return "\n".join(lines)


def plot(points: Sequence[Point], groups: Sequence[str], reference: str, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    x = [p.steps / 1000 for p in points]
    ax.errorbar(
        x, [p.diff for p in points], yerr=[p.half_width for p in points], marker="o", capsize=3
    )
    ax.axhline(0.0, color="grey", linestyle="--", linewidth=1, label=reference)
    ax.set_xlabel("PPO steps (thousands)")
    ax.set_ylabel(f"completion - {reference} (points)")
    ax.set_title(f"validation, {len(groups)} groups, {points[0].n} scenarios (95 % CI)")
    ax.legend(loc="lower right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", type=Path, help="validation.csv files, oldest first")
    parser.add_argument("--reference", default="bigmrta", help="the paired allocator (bigmrta)")
    parser.add_argument("--groups", nargs="+", help="groups to use (default: the common ones)")
    parser.add_argument("--exclude", action="append", default=[], metavar="TEXT")
    parser.add_argument(
        "--start", metavar="TEXT", help="the checkpoint (path contains TEXT) placed at 0 steps"
    )
    parser.add_argument("--out", type=Path, help="the plot (PNG)")
    args = parser.parse_args(argv)
    try:
        runs = read_runs(args.files, args.reference, args.exclude, args.start)
        groups, points = trend(runs, args.groups)
    except (OSError, ValueError) as exc:
        print(f"validation_trend: {exc}", file=sys.stderr)
        return 2
    print(f"groups ({len(groups)}): {', '.join(groups)}")
    print(table(points, args.reference))
    if args.out is not None:
        print(f"wrote {plot(points, groups, args.reference, args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
