"""Decision-time benchmark: per-decision and per-episode computing time of every allocator.

For each installed allocator (every incentive and policy in ``mrta.plugins.registry()`` that
constructs with its defaults; the others are skipped with the reason) and each size, it plays
``--scenarios`` seeded scenarios and reports:

* the median and mean time of one decision (one call of the allocator's ``decide``, ms),
* the total decision time of an episode (the sum of those calls, s): the figure compared with
  the paper's "total" (docs/evaluation.md, Table I), which counts the method's computing time,
* the whole episode's wall time (simulator included, s), for reference,
* the paper's figures beside them and the ratios ours / paper (total, and mean per decision).

A "simulator alone" row gives the decisions per second of the simulator with a trivial policy
(first feasible task) at 50/6. ``--matchers hungarian scipy dynamic`` runs every incentive
allocator once per matcher (rows ``bigmrta``, ``bigmrta+scipy``, ``bigmrta+dynamic``): the
whole-episode measurement behind the default matcher's rule. ``--compare-matchers`` also
replays the bigraphs of one BiG-MRTA episode per size through scipy's dense
``linear_sum_assignment``, scipy's sparse
``min_weight_full_bipartite_matching`` and, if installed, ``lap.lapjv``, each solving every
bigraph from scratch (docs/performance.md).

Run from the repository root::

    .venv/bin/python benchmarks/decision_time.py                # the paper's 8 sizes: minutes
    .venv/bin/python benchmarks/decision_time.py --sizes all    # + 1000/240 and 2000/480 (~20 min)
    .venv/bin/python benchmarks/decision_time.py --sizes 50/6 500/120 --allocators bigmrta
    .venv/bin/python benchmarks/decision_time.py --out results/decision_time   # md, csv, png

Timings are wall-clock (``time.perf_counter``) on one thread; run it on a quiet machine.
"""

from __future__ import annotations

import argparse
import csv
import io
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core: other jobs share this machine

import numpy as np

from mrta import Allocator, generate_scenario, plugins
from mrta.bench import paper as paper_figures
from mrta.files import atomic_write
from mrta.interfaces import DEPOT, Policy
from mrta.simulate import run_episode

#: The paper's sizes (its Table I, :mod:`mrta.bench.paper`: the one copy of its figures).
PAPER_SIZES = tuple(paper_figures.TABLE_I)
EXTRA_SIZES = ((1000, 240), (2000, 480))
#: Sizes above this many robot-task pairs play ``--large-scenarios`` episodes (long ones).
LARGE_PAIRS = 500 * 120
SIM_SIZE = (50, 6)
DEFAULT_MATCHER = "hungarian"


class FirstFeasible(Policy):
    """The trivial policy of the "simulator alone" row: the lowest-numbered feasible task."""

    name = "first-feasible"

    def decide(self, state: Any, robot: int) -> int:
        row = state.feasible[robot]
        task = int(row.argmax())
        return task + 1 if row[task] else DEPOT


@dataclass
class Row:
    """One allocator at one size, over its episodes."""

    allocator: str
    n_tasks: int
    n_robots: int
    episodes: int = 0
    calls: list[int] = field(default_factory=list)  # policy calls per episode
    times: list[np.ndarray] = field(default_factory=list)  # per-decision times, s
    walls: list[float] = field(default_factory=list)  # episode wall times, s

    @property
    def all_times(self) -> np.ndarray:
        return np.concatenate(self.times) if self.times else np.zeros(0)

    def stats(self) -> dict[str, Any]:
        """The row's figures (times in s) and the paper's, with the ratios ours / paper."""
        t = self.all_times
        totals = [float(x.sum()) for x in self.times]
        base = self.allocator.split("+")[0]  # "bigmrta+scipy": the paper's bigmrta figures
        paper = paper_figures.table_i(self.n_tasks, self.n_robots, base)
        out: dict[str, Any] = {
            "allocator": self.allocator,
            "n_tasks": self.n_tasks,
            "n_robots": self.n_robots,
            "episodes": self.episodes,
            "calls_per_episode": float(np.mean(self.calls)),
            "median_decision_s": float(np.median(t)) if t.size else float("nan"),
            "mean_decision_s": float(t.mean()) if t.size else float("nan"),
            "p95_decision_s": float(np.percentile(t, 95)) if t.size else float("nan"),
            "total_per_episode_s": float(np.mean(totals)),
            "wall_per_episode_s": float(np.mean(self.walls)),
            "paper_total_s": paper[0] if paper else float("nan"),
            "paper_decision_s": paper[1] if paper else float("nan"),
        }
        out["ratio_total"] = out["total_per_episode_s"] / out["paper_total_s"]
        out["ratio_decision"] = out["mean_decision_s"] / out["paper_decision_s"]
        return out


SIZE_GROUPS = {"paper": PAPER_SIZES, "extra": EXTRA_SIZES, "all": PAPER_SIZES + EXTRA_SIZES}
#: The default sizes: the paper's (a few minutes with every allocator). The extra sizes take
#: long: at 1000/240 a BiG-CAM episode takes ~5 minutes, at 2000/480 a BiG-MRTA episode ~8
#: (its early dense matchings, docs/performance.md): ask for them with ``--sizes all``.
DEFAULT_SIZES = PAPER_SIZES


def parse_sizes(items: Sequence[str]) -> list[tuple[int, int]]:
    """Sizes and groups (paper, extra, all) -> the sizes, in order, without repeats."""
    out: list[tuple[int, int]] = []
    for item in items:
        for size in SIZE_GROUPS.get(item.lower()) or [parse_size(item)]:
            if size not in out:
                out.append(size)
    return out


def parse_size(text: str) -> tuple[int, int]:
    """``"500/120"`` or ``"500x120"`` -> (500, 120); argparse error otherwise."""
    parts = text.lower().replace("x", "/").split("/")
    try:
        n_t, n_r = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {text!r}: expected N_T/N_R, e.g. 500/120") from None
    if n_t < 1 or n_r < 1:
        raise argparse.ArgumentTypeError(f"size {text!r}: N_T and N_R must be >= 1")
    return n_t, n_r


def installed_allocators(
    names: Sequence[str] | None, matchers: Sequence[str] | None = None
) -> tuple[dict[str, Allocator], dict[str, str]]:
    """The allocators that construct with their defaults, and why the others were skipped.

    With ``matchers``, every incentive allocator comes once per matcher, labelled
    ``name+matcher`` (just ``name`` for the default, hungarian); direct policies come once.
    """
    from mrta.bench import installed_allocators as default_set

    reg = plugins.registry()
    chosen = list(names) if names else sorted(default_set())  # planners opt out: benchmark=False
    made: dict[str, Allocator] = {}
    skipped: dict[str, str] = {}
    for name in chosen:
        variants = [DEFAULT_MATCHER]
        if matchers and name in reg.entries["incentive"]:
            variants = list(matchers)
        for matcher in variants:
            label = name if matcher == DEFAULT_MATCHER else f"{name}+{matcher}"
            try:
                made[label] = (
                    Allocator(name, matcher=matcher)
                    if name in reg.entries["incentive"]
                    else Allocator(name)
                )
                made[label].name = label
            except Exception as exc:
                skipped[label] = f"{type(exc).__name__}: {exc}".splitlines()[0][:160]
    return made, skipped


def warm_up(allocator: Allocator) -> None:
    """Pay the one-time costs before timing: imports, and the matcher's compiled code (the
    dynamic matcher loads numba's cached machine code, ~1 s once per process)."""
    play(allocator, 20, 3, [0])
    if allocator.matcher is not None:
        allocator.matcher.match(np.random.default_rng(0).random((60, 250)))
        allocator.matcher.reset()


def play(allocator: Allocator, n_t: int, n_r: int, seeds: Sequence[int]) -> Row:
    """Episodes of ``allocator`` on the scenarios of ``seeds`` at N_T/N_R."""
    row = Row(allocator.name, n_t, n_r)
    for seed in seeds:
        episode = allocator.run(generate_scenario(n_t, n_r, seed), seed=seed)
        row.episodes += 1
        row.calls.append(episode.policy_calls)
        row.times.append(episode.decision_times)
        row.walls.append(episode.wall_time)
    return row


def simulator_alone(episodes: int) -> dict[str, Any]:
    """Decisions per second of the simulator with a trivial policy at 50/6 (reset excluded)."""
    decisions, wall = 0, 0.0
    for seed in range(episodes):
        episode = run_episode(generate_scenario(*SIM_SIZE, seed), FirstFeasible(), seed)
        decisions += len(episode.decisions)
        wall += episode.wall_time
    return {
        "n_tasks": SIM_SIZE[0],
        "n_robots": SIM_SIZE[1],
        "episodes": episodes,
        "decisions": decisions,
        "decisions_per_s": decisions / wall,
        "us_per_decision": wall / decisions * 1e6,
    }


# ---- matcher comparison (--compare-matchers) -------------------------------------------------
def record_bigraphs(n_t: int, n_r: int, seed: int, every: int) -> list[np.ndarray]:
    """The positive-edge sub-bigraphs BiG-MRTA's matcher solves in one episode (every k-th)."""
    allocator = Allocator("bigmrta")
    matcher = allocator.matcher
    assert matcher is not None  # an incentive allocator has one
    seen: list[np.ndarray] = []
    calls = [0]
    inner = matcher.match

    def match(weights: np.ndarray) -> np.ndarray:
        if calls[0] % every == 0:
            edges = weights > 0
            rows, cols = np.flatnonzero(edges.any(axis=1)), np.flatnonzero(edges.any(axis=0))
            if rows.size:
                seen.append(np.ascontiguousarray(weights[np.ix_(rows, cols)]))
        calls[0] += 1
        return inner(weights)

    matcher.match = match  # type: ignore[method-assign]
    allocator.run(generate_scenario(n_t, n_r, seed), seed=seed)
    return seen


def _dense(w: np.ndarray) -> float:
    from scipy.optimize import linear_sum_assignment

    r, c = linear_sum_assignment(w, maximize=True)
    return float(w[r, c].sum())


def _sparse(w: np.ndarray) -> float:
    """Max weight = min cost full matching on the edges plus a private dummy column per row."""
    from scipy.sparse import csr_matrix, hstack, identity
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    big = 2.0 * float(w.max()) + 1.0
    edges = csr_matrix(w)
    edges.data = big - edges.data
    graph = hstack([edges, identity(w.shape[0], format="csr") * big], format="csr")
    rows, cols = min_weight_full_bipartite_matching(graph)
    real = cols < w.shape[1]
    return float(w[rows[real], cols[real]].sum())


def _lapjv(w: np.ndarray) -> float:
    import lap  # type: ignore[import-not-found]  # optional: timed only when installed

    _, x, _ = lap.lapjv(-w, extend_cost=True)
    rows = np.flatnonzero(x >= 0)
    return float(w[rows, x[rows]].sum())


def compare_matchers(sizes: Sequence[tuple[int, int]], every: int) -> list[dict[str, Any]]:
    """Time each matcher on the same recorded bigraphs; the totals must agree."""
    solvers = {"scipy dense": _dense, "scipy sparse": _sparse}
    try:
        import lap  # noqa: F401

        solvers["lap.lapjv"] = _lapjv
    except ImportError:
        pass
    out = []
    for n_t, n_r in sizes:
        graphs = record_bigraphs(n_t, n_r, 0, every)
        best = [_dense(w) for w in graphs]
        for name, solve in solvers.items():
            times, worst = [], 0.0
            for w, ref in zip(graphs, best, strict=False):
                t0 = time.perf_counter()
                got = solve(w)
                times.append(time.perf_counter() - t0)
                worst = max(worst, abs(got - ref) / max(ref, 1e-300))
            t = np.asarray(times)
            density = np.mean([(w > 0).mean() for w in graphs])
            out.append(
                {
                    "n_tasks": n_t,
                    "n_robots": n_r,
                    "matcher": name,
                    "bigraphs": len(graphs),
                    "mean_density": float(density),
                    "median_s": float(np.median(t)),
                    "mean_s": float(t.mean()),
                    "total_s": float(t.sum()),
                    "max_rel_gap": worst,
                }
            )
    return out


# ---- output ----------------------------------------------------------------------------------
def _ms(seconds: float) -> str:
    if not np.isfinite(seconds):
        return "-"
    ms = seconds * 1e3
    return f"{ms:.4f}" if ms < 0.01 else f"{ms:.3f}" if ms < 10 else f"{ms:.1f}"


def _s(seconds: float) -> str:
    return (
        "-" if not np.isfinite(seconds) else f"{seconds:.4f}" if seconds < 1 else f"{seconds:.2f}"
    )


def _x(ratio: float) -> str:
    return "-" if not np.isfinite(ratio) else f"{ratio:.3g}"


def markdown(
    stats: list[dict[str, Any]],
    sim: dict[str, Any] | None,
    skipped: dict[str, str],
    matchers: list[dict[str, Any]],
    note: str,
) -> str:
    """The results as markdown tables."""
    lines = [
        f"Decision time ({note})",
        "",
        (
            "| allocator | N_T | N_R | episodes | calls/episode | median/decision ms | "
            "mean/decision ms | p95 ms | total/episode s | wall/episode s | "
            "paper total s (per decision) | total ratio | per-decision ratio |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in stats:
        paper = (
            f"{s['paper_total_s']:g} ({s['paper_decision_s']:g})"
            if np.isfinite(s["paper_total_s"])
            else "-"
        )
        lines.append(
            f"| {s['allocator']} | {s['n_tasks']} | {s['n_robots']} | {s['episodes']} | "
            f"{s['calls_per_episode']:.0f} | {_ms(s['median_decision_s'])} | "
            f"{_ms(s['mean_decision_s'])} | {_ms(s['p95_decision_s'])} | "
            f"{_s(s['total_per_episode_s'])} | {_s(s['wall_per_episode_s'])} | {paper} | "
            f"{_x(s['ratio_total'])} | {_x(s['ratio_decision'])} |"
        )
    if sim:
        count = f", {sim['decisions']} decisions" if sim["decisions"] else ""
        lines += [
            "",
            (
                f"Simulator alone (trivial policy, {sim['n_tasks']}/{sim['n_robots']}, "
                f"{sim['episodes']} episodes{count}): "
                f"{sim['decisions_per_s']:.0f} decisions/s "
                f"({sim['us_per_decision']:.1f} us per decision)."
            ),
        ]
    if matchers:
        lines += [
            "",
            (
                "| N_T | N_R | matcher | bigraphs | mean density | median ms | mean ms | "
                "total s | max relative gap to dense |"
            ),
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for m in matchers:
            lines.append(
                f"| {m['n_tasks']} | {m['n_robots']} | {m['matcher']} | "
                f"{m['bigraphs']} | {m['mean_density']:.2f} | {_ms(m['median_s'])} | "
                f"{_ms(m['mean_s'])} | {_s(m['total_s'])} | {m['max_rel_gap']:.1e} |"
            )
    for name, why in skipped.items():
        lines += ["", f"Skipped {name}: {why}"]
    return "\n".join(lines) + "\n"


def write_csv(path: Path, stats: list[dict[str, Any]], sim: dict[str, Any] | None) -> None:
    columns = list(stats[0]) if stats else ["allocator"]

    def write(handle: Any) -> None:
        writer = csv.DictWriter(
            handle, fieldnames=[*columns, "decisions_per_s"], lineterminator="\n"
        )
        writer.writeheader()
        for s in stats:
            writer.writerow(s)
        if sim:
            writer.writerow(
                {
                    "allocator": "simulator alone",
                    "n_tasks": sim["n_tasks"],
                    "n_robots": sim["n_robots"],
                    "episodes": sim["episodes"],
                    "calls_per_episode": sim["decisions"] / sim["episodes"],
                    "mean_decision_s": sim["us_per_decision"] * 1e-6,
                    "decisions_per_s": sim["decisions_per_s"],
                }
            )

    atomic_write(path, write)


def read_csv(paths: Sequence[Path]) -> tuple[list[dict[str, Any]], dict[str, Any] | None]:
    """The rows and the simulator row of earlier ``decision_time.csv`` files (later files win
    for the same allocator and size), to render several runs as one table and plot."""
    rows: dict[tuple[str, int, int], dict[str, Any]] = {}
    sim = None
    for path in paths:
        try:
            with open(path, encoding="utf-8", newline="") as handle:
                records = list(csv.DictReader(handle))
        except OSError as exc:
            raise ValueError(f"{path}: cannot read ({exc.strerror})") from None
        for k, record in enumerate(records):
            try:
                row: dict[str, Any] = {
                    key: (
                        value
                        if key == "allocator"
                        else int(value)
                        if key in ("n_tasks", "n_robots", "episodes")
                        else float(value)
                        if value != ""
                        else float("nan")
                    )
                    for key, value in record.items()
                }
            except ValueError:
                raise ValueError(f"{path}: row {k + 1} is not a decision_time.csv row") from None
            if row["allocator"] == "simulator alone":
                sim = {
                    "n_tasks": row["n_tasks"],
                    "n_robots": row["n_robots"],
                    "episodes": row["episodes"],
                    "decisions": (
                        round(row["calls_per_episode"] * row["episodes"])
                        if np.isfinite(row["calls_per_episode"])
                        else 0
                    ),
                    "decisions_per_s": row["decisions_per_s"],
                    "us_per_decision": row["mean_decision_s"] * 1e6,
                }
            else:
                row.pop("decisions_per_s", None)
                rows[(row["allocator"], row["n_tasks"], row["n_robots"])] = row
    return sorted(
        rows.values(), key=lambda r: (r["allocator"], r["n_tasks"] * r["n_robots"], r["n_tasks"])
    ), sim


def write_plot(path: Path, stats: list[dict[str, Any]], note: str) -> None:
    """Log-log per-decision time (median, and mean dotted) against N_T x N_R; paper hollow.

    A matcher variant (``bigmrta+scipy``) shares its allocator's colour, with triangles and a
    dashed line, and no second copy of the paper's figures; allocators compared with the same
    figures of the paper (``bigcam`` and ``bigcam-nearest``) share one paper line. The legend
    sits right of the axes, clear of every line. Drawn on a ``matplotlib.figure.Figure``
    (no pyplot, no backend switch).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 5.5), layout="constrained")
    ax = fig.subplots()
    names = sorted({s["allocator"] for s in stats})
    bases = sorted({n.split("+")[0] for n in names})
    drawn_paper: set[str] = set()
    for name in names:
        base, variant = name.split("+")[0], "+" in name
        color = f"C{bases.index(base)}"
        rows = sorted(
            (s for s in stats if s["allocator"] == name), key=lambda s: s["n_tasks"] * s["n_robots"]
        )
        x = [s["n_tasks"] * s["n_robots"] for s in rows]
        ax.plot(
            x,
            [s["median_decision_s"] for s in rows],
            "^--" if variant else "o-",
            color=color,
            alpha=0.6 if variant else 1.0,
            label=f"{name} (median)",
        )
        ax.plot(
            x,
            [s["mean_decision_s"] for s in rows],
            ":",
            color=color,
            alpha=0.7,
            label=f"{name} (mean)",
        )
        method = paper_figures.paper_method(base)
        if variant or method is None or method in drawn_paper:
            continue
        sizes = sorted(paper_figures.TABLE_I, key=lambda size: size[0] * size[1])
        theirs = [
            (n_t * n_r, figures[1])
            for n_t, n_r in sizes
            if (figures := paper_figures.table_i(n_t, n_r, method)) is not None
            and any(s["n_tasks"] == n_t and s["n_robots"] == n_r for s in rows)
        ]
        if theirs:
            drawn_paper.add(method)
            sharing = [n for n in names if "+" not in n and paper_figures.paper_method(n) == method]
            ax.plot(
                *zip(*theirs, strict=True),
                "s--",
                color=color,
                markerfacecolor="none",
                alpha=0.6,
                label=f"paper's {method} (for {', '.join(sharing)})"
                if len(sharing) > 1
                else f"{name} (paper)",
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("N_T x N_R (robot-task pairs)")
    ax.set_ylabel("time per decision (s)")
    ax.set_title(f"Per-decision time ({note})", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(fontsize=7, loc="outside right center")
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    atomic_write(path, lambda f: f.write(buffer.getvalue()), binary=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--sizes",
        nargs="+",
        default=None,
        metavar="N_T/N_R",
        help="sizes (N_T/N_R) or groups: paper (the paper's 8), extra "
        "(1000/240, 2000/480), all (default: paper; the extra sizes take "
        "minutes per episode)",
    )
    parser.add_argument(
        "--scenarios",
        type=int,
        default=2,
        help="scenarios (seeds 0..N-1) per size up to 500/120 (default 2)",
    )
    parser.add_argument(
        "--large-scenarios",
        type=int,
        default=1,
        help="scenarios per size above 500/120 (default 1)",
    )
    parser.add_argument(
        "--allocators",
        nargs="+",
        default=None,
        help="allocator names (default: every one installed that constructs)",
    )
    parser.add_argument(
        "--matchers",
        nargs="+",
        default=None,
        help="run every incentive allocator once per matcher (e.g. hungarian "
        "scipy dynamic); rows are labelled name+matcher",
    )
    parser.add_argument(
        "--no-simulator", action="store_true", help="leave out the 'simulator alone' row"
    )
    parser.add_argument(
        "--sim-episodes",
        type=int,
        default=50,
        help="episodes of the 'simulator alone' row (default 50)",
    )
    parser.add_argument(
        "--compare-matchers",
        nargs="*",
        type=parse_size,
        default=None,
        metavar="N_T/N_R",
        help="also time dense vs sparse matchers on the "
        "bigraphs of one BiG-MRTA episode of these sizes (default 500/120)",
    )
    parser.add_argument(
        "--every",
        type=int,
        default=5,
        help="--compare-matchers keeps every k-th bigraph (default 5)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder for decision_time.md, decision_time.csv and decision_time.png",
    )
    parser.add_argument("--note", default="", help="text for the table title and plot")
    parser.add_argument(
        "--merge",
        nargs="+",
        type=Path,
        default=None,
        metavar="CSV",
        help="run nothing: render earlier decision_time.csv files as one "
        "table (and, with --out, one plot)",
    )
    args = parser.parse_args(argv)
    try:
        args.sizes = parse_sizes(args.sizes) if args.sizes else list(DEFAULT_SIZES)
    except argparse.ArgumentTypeError as exc:
        parser.error(f"--sizes: {exc}")
    for name in ("scenarios", "large_scenarios", "sim_episodes", "every"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')}: must be >= 1")

    note = args.note or f"{os.cpu_count()}-core machine, numpy {np.__version__}"
    if args.merge:
        try:
            stats, sim = read_csv(args.merge)
        except ValueError as exc:
            parser.error(f"--merge: {exc}")
        return _report(stats, sim, {}, [], note, args.out)

    allocators, skipped = installed_allocators(args.allocators, args.matchers)
    if "torch" in sys.modules:  # learned allocators: one thread, as the rest
        sys.modules["torch"].set_num_threads(1)
    for name, why in skipped.items():
        print(f"skipping {name}: {why}", file=sys.stderr)

    stats = []
    for name, allocator in allocators.items():
        try:
            warm_up(allocator)
        except Exception as exc:
            skipped[name] = f"{type(exc).__name__}: {exc}".splitlines()[0][:160]
            print(f"skipping {name}: {skipped[name]}", file=sys.stderr)
            continue
        for n_t, n_r in args.sizes:
            count = args.scenarios if n_t * n_r <= LARGE_PAIRS else args.large_scenarios
            t0 = time.perf_counter()
            s = play(allocator, n_t, n_r, range(count)).stats()
            stats.append(s)
            print(
                f"{name} {n_t}/{n_r}: median {_ms(s['median_decision_s'])} ms, mean "
                f"{_ms(s['mean_decision_s'])} ms, total {_s(s['total_per_episode_s'])} s per "
                f"episode ({count} episodes, {time.perf_counter() - t0:.1f} s)",
                file=sys.stderr,
                flush=True,
            )
    sim = None if args.no_simulator else simulator_alone(args.sim_episodes)
    matchers = []
    if args.compare_matchers is not None:
        matchers = compare_matchers(args.compare_matchers or [(500, 120)], args.every)
    return _report(stats, sim, skipped, matchers, note, args.out)


def _report(
    stats: list[dict[str, Any]],
    sim: dict[str, Any] | None,
    skipped: dict[str, str],
    matchers: list[dict[str, Any]],
    note: str,
    out: Path | None,
) -> int:
    """Print the tables; with ``out``, write decision_time.md, .csv and .png there."""
    text = markdown(stats, sim, skipped, matchers, note)
    print(text)
    if out is not None:
        atomic_write(out / "decision_time.md", lambda f: f.write(text))
        write_csv(out / "decision_time.csv", stats, sim)
        if stats:
            write_plot(out / "decision_time.png", stats, note)
        print(f"wrote {out}/decision_time.{{md,csv,png}}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
