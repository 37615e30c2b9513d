"""Learned vs expert incentives: the average Sinkhorn divergence between weight matrices.

For a state s, an incentive gives an (N_R, N_T) weight matrix W(s), 0 on infeasible edges. The
matching only sees the *relative* weights, so each matrix is normalised into a probability
distribution over the feasible edges E(s) (the same set for both incentives):

    a_e = W_e / sum_E W,   e = (r, i) in E(s)      (uniform over E(s) if every weight is 0)

The ground cost between two edges e = (r, i) and f = (s, j) is how far apart they are on the
map, in km: the distance between their tasks plus the distance between their robots'
destinations, C_ef = ||x_i - x_j|| + ||p_r - p_s||. So moving weight to a nearby task of the
same robot is cheap and moving it across the map or to another robot is dear.

The distance reported is the debiased Sinkhorn divergence (POT ``ot.sinkhorn2``, the standard
solver) with entropic regularisation ``reg`` (km, default 0.05):

    S(a, b) = OT_reg(a, b) - (OT_reg(a, a) + OT_reg(b, b)) / 2

which is 0 for identical matrices (a plain entropic OT_reg(a, a) is not) and grows as they
diverge. States are those a BiG-MRTA episode visits on seeded 50-task / 6-robot scenarios; the
same states are used for every checkpoint.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrta.problems.collective_transport import CollectiveTransport
from mrta.scenario import generate_scenario

#: Default entropic regularisation, km.
REG = 0.05


def edge_cost(state: Any, edges: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(E, E) ground cost between feasible edges, km (task distance + robot distance)."""
    robots, tasks = edges
    task_xy = state.task_xy[tasks]
    robot_xy = state.robot_xy[robots]
    return np.linalg.norm(task_xy[:, None] - task_xy[None], axis=-1) + np.linalg.norm(
        robot_xy[:, None] - robot_xy[None], axis=-1
    )


def _distribution(weights: np.ndarray) -> np.ndarray:
    weights = np.asarray(weights, dtype=np.float64)
    if not np.isfinite(weights).all() or (weights < 0).any():
        raise ValueError("weights: must be finite and >= 0")
    total = weights.sum()
    if total <= 0:
        return np.full(weights.size, 1.0 / weights.size)
    return weights / total


def _ot_cost(p: np.ndarray, q: np.ndarray, cost: np.ndarray, reg: float) -> float:
    import ot

    # Edges without mass carry nothing; leaving them out avoids 0/0 in the scaling updates.
    keep_p, keep_q = p > 0, q > 0
    return float(
        ot.sinkhorn2(
            p[keep_p],
            q[keep_q],
            cost[np.ix_(keep_p, keep_q)],
            reg,
            method="sinkhorn",
            numItermax=5000,
            stopThr=1e-8,
        )
    )


def sinkhorn_divergence(
    a_weights: np.ndarray,
    b_weights: np.ndarray,
    cost: np.ndarray,
    reg: float = REG,
    b_self: float | None = None,
) -> float:
    """Debiased Sinkhorn divergence between two non-negative weight vectors over the same
    support (normalised to distributions), with ground cost ``cost`` (E x E), km.

    ``b_self`` is OT_reg(b, b) when already known (it depends on b alone)."""
    if reg <= 0 or not np.isfinite(reg):
        raise ValueError(f"reg: {reg!r} must be a finite number > 0")
    a, b = _distribution(a_weights), _distribution(b_weights)
    if a.shape != b.shape or cost.shape != (a.size, a.size):
        raise ValueError(f"shapes: weights {a.shape}, {b.shape} and cost {cost.shape} differ")
    if a.size == 1:
        return 0.0
    if b_self is None:
        b_self = _ot_cost(b, b, cost, reg)
    return max(0.0, _ot_cost(a, b, cost, reg) - 0.5 * (_ot_cost(a, a, cost, reg) + b_self))


def matrix_divergence(
    state: Any, learned: np.ndarray, expert: np.ndarray, reg: float = REG
) -> float | None:
    """The divergence between two (N_R, N_T) matrices over ``state``'s feasible edges
    (None when the state has no feasible edge)."""
    return matrix_divergences(state, [learned], expert, reg)[0]


def matrix_divergences(
    state: Any, learned: Sequence[np.ndarray], expert: np.ndarray, reg: float = REG
) -> list[float | None]:
    """``matrix_divergence`` of several matrices against one expert matrix (its self-term
    and the ground cost computed once)."""
    robots, tasks = np.nonzero(state.feasible)
    edges = (robots, tasks)
    if robots.size == 0:
        return [None] * len(learned)
    cost = edge_cost(state, edges)
    b = np.asarray(expert)[edges]
    b_self = _ot_cost(_distribution(b), _distribution(b), cost, reg) if b.size > 1 else 0.0
    return [sinkhorn_divergence(np.asarray(w)[edges], b, cost, reg, b_self) for w in learned]


def expert_states(
    n_states: int, n_tasks: int = 50, n_robots: int = 6, seed: int = 0
) -> Iterator[Any]:
    """The first ``n_states`` decision states of BiG-MRTA episodes on scenarios seeded
    ``seed``, ``seed + 1``, ... (the state object is reused: use it before the next one)."""
    from mrta.allocator import Allocator

    expert = Allocator("bigmrta")
    problem = CollectiveTransport()
    count, k = 0, 0
    while count < n_states:
        state = problem.reset(generate_scenario(n_tasks, n_robots, seed + k))
        k += 1
        for robot, has_choice in problem.decisions(state):
            if count >= n_states:
                break
            action = 0
            if has_choice:
                yield state
                count += 1
                action = expert.decide(state, robot)
            problem.step(state, robot, action)


@dataclass
class CheckpointDivergence:
    """The average divergence of one checkpoint over the states."""

    checkpoint: str
    steps: int
    mean: float
    std: float
    states: int
    incentive: str = ""


def checkpoint_steps(path: Path) -> int:
    """Training steps of a checkpoint: its metadata, else a number in its file name."""
    try:
        from mrta.rl.checkpoint import load_checkpoint

        steps = load_checkpoint(path).training.get("steps")
        if isinstance(steps, int):
            return steps
    except (ImportError, ValueError):
        pass
    match = re.search(r"(\d+)", path.stem)
    if match is None:
        raise ValueError(f"{path}: cannot tell its training steps")
    return int(match.group(1))


def checkpoint_model(path: Path) -> str:
    """The learned model a checkpoint holds (its metadata's ``model``)."""
    from mrta.rl.checkpoint import load_checkpoint

    return load_checkpoint(path).model


def find_checkpoints(folder: str | os.PathLike[str]) -> list[Path]:
    """The ``*.pt`` files of a folder (its ``checkpoints/`` subfolder if it has one), ordered
    by training steps."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder of checkpoints")
    # A training run's folder: its checkpoints/ (model.pt there repeats the last step).
    sub = folder / "checkpoints"
    files = sorted(sub.glob("*.pt")) if sub.is_dir() else sorted(folder.glob("*.pt"))
    if not files:
        raise ValueError(f"{folder}: holds no *.pt checkpoint")
    return sorted(files, key=checkpoint_steps)


def analyze(
    checkpoints: Sequence[Path],
    n_states: int = 1000,
    seed: int = 0,
    reg: float = REG,
    n_tasks: int = 50,
    n_robots: int = 6,
    incentive: str | None = None,
    progress: bool = True,
) -> list[CheckpointDivergence]:
    """Average divergence between each checkpoint's weights and the expert's over the same
    ``n_states`` states (one pass over the states, every checkpoint at each).

    ``incentive``: the registered incentive that plays the checkpoints (default: the learned
    model the first checkpoint names, which registers an incentive of the same name).
    """
    from mrta import plugins
    from mrta.allocator import Allocator
    from mrta.progress import progress as progress_report

    if not checkpoints:
        raise ValueError("checkpoints: none given")
    if incentive is None:
        incentive = checkpoint_model(Path(checkpoints[0]))
    expert = Allocator("bigmrta")
    models = [plugins.create("incentive", incentive, checkpoint=str(p)) for p in checkpoints]
    rng = np.random.default_rng(seed)
    for model in models:
        model.reset(None, rng)
    values: list[list[float]] = [[] for _ in models]
    for state in progress_report(
        expert_states(n_states, n_tasks, n_robots, seed),
        total=n_states,
        desc="sinkhorn",
        unit="state",
        disable=not progress,
    ):
        reference = expert.weights(state).copy()
        learned = [np.asarray(model.weights(state)) for model in models]
        for k, value in enumerate(matrix_divergences(state, learned, reference, reg)):
            if value is not None:
                values[k].append(value)
    return [
        CheckpointDivergence(
            str(p), checkpoint_steps(p), float(np.mean(v)), float(np.std(v)), len(v), incentive
        )
        for p, v in zip(checkpoints, values, strict=False)
    ]


def plot(results: Sequence[CheckpointDivergence], path: str | os.PathLike[str]) -> Path:
    """Average Sinkhorn divergence against training steps (the paper's Fig. 6), PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mrta.files import atomic_write

    steps = [max(r.steps, 1) for r in results]
    means = np.array([r.mean for r in results])
    stds = np.array([r.std for r in results])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.errorbar(
        steps,
        means,
        yerr=stds / np.sqrt([max(r.states, 1) for r in results]),
        marker="o",
        capsize=3,
    )
    ax.set_xscale("log")
    ax.set_xlabel("training steps")
    ax.set_ylabel("average Sinkhorn divergence (km)")
    name = (results[0].incentive if results else "") or "learned"
    ax.set_title(f"{name} vs BiG-MRTA weights over {results[0].states if results else 0} states")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    atomic_write(out, lambda f: fig.savefig(f, format="png", dpi=120), binary=True)
    plt.close(fig)
    return out
