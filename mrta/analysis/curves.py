"""Training curves of ``mrta train`` runs: completion and throughput against PPO steps.

A run folder's ``curve.csv`` has one row per PPO update (docs/training.md). :func:`plot`
draws, for one or more runs, the mean completion of each rollout's training episodes (sampled
actions, so below the greedy completion the benchmark measures) with a moving average, and the
overall throughput of each update: env steps per second of wall time, collection and update
together (what a long run sustains).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class Curve:
    """One run's curve: steps, completion, overall steps/s per update."""

    name: str
    steps: np.ndarray
    completion: np.ndarray
    steps_per_s: np.ndarray

    def summary(self) -> dict[str, Any]:
        """Last step, recent completion (mean of the last 10 updates), median throughput."""
        recent = self.completion[-10:]
        return {
            "run": self.name,
            "steps": int(self.steps[-1]) if self.steps.size else 0,
            "updates": int(self.steps.size),
            "completion_recent": float(recent.mean()) if recent.size else float("nan"),
            "steps_per_s_median": (
                float(np.nanmedian(self.steps_per_s)) if self.steps.size else float("nan")
            ),
        }


def read(run: str | os.PathLike[str]) -> Curve:
    """The curve of a run folder (or of a ``curve.csv`` file); ValueError if it has none."""
    from mrta.rl.train import read_curve

    path = Path(run)
    csv_path = path / "curve.csv" if path.is_dir() else path
    rows = read_curve(csv_path)
    if not rows:
        raise ValueError(f"{run}: holds no training curve (curve.csv with at least one update)")
    steps = np.array([r["timesteps"] for r in rows], dtype=np.int64)
    completion = np.array([float(r["completion_mean"] or "nan") for r in rows])
    wall = np.array([float(r["wall_s"] or "nan") for r in rows])
    # The first update's wall time includes the warm start and the setup: left out (NaN).
    rate = np.full(steps.size, np.nan)
    if steps.size > 1:
        dt = np.diff(wall)
        with np.errstate(divide="ignore", invalid="ignore"):
            rate[1:] = np.where(dt > 0, np.diff(steps) / dt, np.nan)
    name = path.name if path.is_dir() else path.parent.name
    return Curve(name, steps, completion, rate)


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over up to ``window`` values (NaNs skipped; NaN where all are NaN)."""
    out = np.full(values.size, np.nan)
    for k in range(values.size):
        part = values[max(0, k - window + 1) : k + 1]
        part = part[np.isfinite(part)]
        if part.size:
            out[k] = part.mean()
    return out


def plot(curves: Sequence[Curve], path: str | os.PathLike[str], window: int = 10) -> Path:
    """Completion (thin: per update, thick: moving average over ``window`` updates) and
    throughput against PPO steps, one colour per run (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mrta.bench.plots import save_figure

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    for k, c in enumerate(curves):
        colour = f"C{k % 10}"
        top.plot(c.steps, 100 * c.completion, color=colour, lw=0.6, alpha=0.4)
        top.plot(
            c.steps, 100 * moving_average(c.completion, window), color=colour, lw=2, label=c.name
        )
        bottom.plot(c.steps, c.steps_per_s, color=colour, marker=".", lw=0.8, label=c.name)
    top.set_ylabel("training completion (%, sampled)")
    top.set_title(f"training curves (thick: mean of the last {window} updates)")
    top.grid(alpha=0.3)
    top.legend(fontsize=8)
    bottom.set_xlabel("PPO env steps")
    bottom.set_ylabel("env steps / s (overall)")
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    out = save_figure(fig, path)
    plt.close(fig)
    return out
