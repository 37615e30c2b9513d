"""Pictures of one episode from its trace (``mrta-trace/1``): routes (PNG) and an animation (GIF).

Routes are rebuilt from the trace decisions alone: every robot starts at the depot at t = 0; a
record ``{time, robot, action, delivered, arrival}`` sends ``robot``, standing at its previous
destination at ``time``, in a straight line to node ``action`` (0 = depot, i = task i), where it
arrives at ``arrival`` (its next decision). A robot that retires leaves no record and stays where
it is (at the depot).

Tasks are drawn with an area proportional to their demand and coloured by outcome: completed
(whole demand delivered by the deadline) or failed. In the animation a task is grey while open,
turns green when its last delivery lands and red when its deadline passes unserved.

Importing this module changes nothing in matplotlib (no backend is chosen, pyplot is not
imported): :func:`draw_routes` draws on an ``ax`` you pass (or on a new, unmanaged
``matplotlib.figure.Figure``), and the file writers render with their own Agg canvas, so they
work headless whatever backend is active.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from mrta.files import atomic_path, atomic_write
from mrta.scenario import Scenario
from mrta.simulate import load_trace, parse_trace

COMPLETED_COLOUR = "#2ca02c"
FAILED_COLOUR = "#d62728"
OPEN_COLOUR = "#bbbbbb"


def _trace(trace: Mapping[str, Any] | str | os.PathLike[str]) -> dict[str, Any]:
    """A checked trace: a path is read, a dict is parsed (its scenario becomes a Scenario)."""
    if isinstance(trace, (str, os.PathLike)):
        return load_trace(trace)
    if isinstance(trace.get("scenario"), Scenario):
        return dict(trace)
    return parse_trace(trace)


def robot_legs(trace: Mapping[str, Any]) -> list[np.ndarray]:
    """Per robot, its legs as a (legs, 6) array of [t0 s, t1 s, x0, y0, x1, y1 km], in order.

    A wait at the depot is a leg that does not move.
    """
    trace = _trace(trace)
    scenario: Scenario = trace["scenario"]
    node_xy = scenario.node_xy()
    at = np.zeros(scenario.n_robots, dtype=np.int64)  # current node of each robot
    legs: list[list[list[float]]] = [[] for _ in range(scenario.n_robots)]
    for rec in trace["decisions"]:
        r, a = int(rec["robot"]), int(rec["action"])
        (x0, y0), (x1, y1) = node_xy[at[r]], node_xy[a]
        legs[r].append([float(rec["time"]), float(rec["arrival"]), x0, y0, x1, y1])
        at[r] = a
    return [np.asarray(leg, dtype=np.float64).reshape(-1, 6) for leg in legs]


def robot_positions(legs: list[np.ndarray], t: float, depot: np.ndarray) -> np.ndarray:
    """(N_R, 2) where every robot is at time ``t`` (s), interpolating along its legs (km)."""
    out = np.repeat(np.asarray(depot, dtype=np.float64)[None, :], len(legs), axis=0)
    for r, leg in enumerate(legs):
        if leg.shape[0] == 0 or t <= leg[0, 0]:
            continue
        k = int(np.searchsorted(leg[:, 0], t, side="right")) - 1
        t0, t1 = leg[k, 0], leg[k, 1]
        frac = 1.0 if t1 <= t0 else float(np.clip((t - t0) / (t1 - t0), 0.0, 1.0))
        out[r] = leg[k, 2:4] + frac * (leg[k, 4:6] - leg[k, 2:4])
    return out


def completion_times(trace: Mapping[str, Any]) -> np.ndarray:
    """(N_T,) time each completed task's last delivery landed, s; NaN for failed tasks."""
    trace = _trace(trace)
    n_t = trace["scenario"].n_tasks
    out = np.full(n_t, np.nan)
    done = np.zeros(n_t, dtype=bool)
    done[np.asarray(trace["completed"], dtype=np.int64) - 1] = True
    for rec in trace["decisions"]:
        a = int(rec["action"])
        if a > 0 and rec["delivered"] > 0 and done[a - 1]:
            out[a - 1] = np.fmax(out[a - 1], float(rec["arrival"]))
    return out


#: Robot colours: tab10, then tab20, without their greens and reds (the task outcomes).
_ROBOT_PALETTES = (
    ("tab10", (0, 1, 4, 5, 6, 7, 8, 9)),
    ("tab20", tuple(k for k in range(20) if k not in (4, 5, 6, 7))),
)


def _colours(n: int) -> np.ndarray:
    """(n, 4) RGBA colours, one per robot, distinct from the outcome colours where possible."""
    for name, picks in _ROBOT_PALETTES:
        if n <= len(picks):
            cmap = matplotlib.colormaps[name]  # an int picks the listed colour of that index
            return np.asarray([cmap(picks[k]) for k in range(n)])
    cmap = matplotlib.colormaps["turbo"]
    return np.asarray([cmap(k / max(n - 1, 1)) for k in range(n)])


def _figure() -> tuple[Figure, Axes]:
    """A new figure with one axes and its own Agg canvas (not managed by pyplot)."""
    fig = Figure(figsize=(7.5, 6))
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot()


def _base(ax: Axes, scenario: Scenario) -> Any:
    """Draw the depot and the tasks (sized by demand); returns the tasks' scatter."""
    sizes = 12.0 + 14.0 * scenario.demand
    tasks = ax.scatter(
        scenario.task_xy[:, 0],
        scenario.task_xy[:, 1],
        s=sizes,
        c=OPEN_COLOUR,
        edgecolors="black",
        linewidths=0.5,
        zorder=3,
    )
    ax.scatter([scenario.depot[0]], [scenario.depot[1]], marker="s", s=120, c="black", zorder=4)
    ax.set_aspect("equal")
    ax.set_xlabel("x, km")
    ax.set_ylabel("y, km")
    lo = np.minimum(scenario.task_xy.min(axis=0), scenario.depot)
    hi = np.maximum(scenario.task_xy.max(axis=0), scenario.depot)
    pad = 0.05 * float(max(hi - lo)) or 0.05
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    return tasks


def _legend(ax: Axes, colours: np.ndarray) -> None:
    handles = [
        Line2D([], [], marker="s", ls="", color="black", label="depot"),
        Line2D(
            [],
            [],
            marker="o",
            ls="",
            markerfacecolor=COMPLETED_COLOUR,
            markeredgecolor="black",
            label="task completed",
        ),
        Line2D(
            [],
            [],
            marker="o",
            ls="",
            markerfacecolor=FAILED_COLOUR,
            markeredgecolor="black",
            label="task failed",
        ),
    ]
    if len(colours) <= 8:
        handles += [Line2D([], [], color=c, label=f"robot {r}") for r, c in enumerate(colours)]
    ax.legend(
        handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0
    )


def _outcome_colours(trace: Mapping[str, Any]) -> np.ndarray:
    n_t = trace["scenario"].n_tasks
    colours = np.full(n_t, FAILED_COLOUR, dtype=object)
    colours[np.asarray(trace["completed"], dtype=np.int64) - 1] = COMPLETED_COLOUR
    return colours


def _title(trace: Mapping[str, Any]) -> str:
    s = trace["scenario"]
    return (
        f"{trace['allocator']}: {s.n_tasks} tasks, {s.n_robots} robots, "
        f"{100 * trace['completion_rate']:.1f}% completed"
    )


def draw_routes(trace: Mapping[str, Any] | str | os.PathLike[str], ax: Axes | None = None) -> Axes:
    """Draw the episode's routes on ``ax`` (default: a new figure, ``ax.figure``); returns ``ax``.

    The depot (black square), the tasks (area by demand; green completed, red failed), each
    robot's route in its own colour, a title and a legend outside the axes on the right.
    """
    trace = _trace(trace)
    scenario: Scenario = trace["scenario"]
    if ax is None:
        _, ax = _figure()
    legs = robot_legs(trace)
    colours = _colours(scenario.n_robots)
    tasks = _base(ax, scenario)
    tasks.set_facecolor(list(_outcome_colours(trace)))
    for r, leg in enumerate(legs):
        if leg.shape[0] == 0:
            continue
        xy = np.vstack([leg[:1, 2:4], leg[:, 4:6]])
        ax.plot(xy[:, 0], xy[:, 1], "-", color=colours[r], lw=1.2, alpha=0.75, zorder=2)
    ax.set_title(_title(trace), fontsize=10)
    _legend(ax, colours)
    return ax


def plot_routes(
    trace: Mapping[str, Any] | str | os.PathLike[str], path: str | os.PathLike[str], dpi: int = 120
) -> Path:
    """Draw the episode's routes (:func:`draw_routes`) to a PNG, written atomically; returns its
    path."""
    fig, ax = _figure()
    draw_routes(trace, ax)
    fig.tight_layout()
    return atomic_write(path, lambda f: fig.savefig(f, format="png", dpi=dpi), binary=True)


def animate_routes(
    trace: Mapping[str, Any] | str | os.PathLike[str],
    path: str | os.PathLike[str],
    frames: int = 80,
    fps: int = 10,
    dpi: int = 80,
) -> Path:
    """Animate the episode over time to a GIF (Pillow writer); returns its path.

    ``frames`` evenly spaced instants from t = 0 to the last arrival; each shows the robots, the
    trails of their routes so far and the tasks' state at that instant.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
        raise ValueError(f"frames: {frames!r} must be an integer >= 1")
    if isinstance(fps, bool) or not isinstance(fps, int) or fps < 1:
        raise ValueError(f"fps: {fps!r} must be an integer >= 1")
    trace = _trace(trace)
    scenario: Scenario = trace["scenario"]
    legs = robot_legs(trace)
    done_at = completion_times(trace)
    end = max([float(leg[-1, 1]) for leg in legs if leg.shape[0]] + [1.0])
    times = np.linspace(0.0, end, frames)
    colours = _colours(scenario.n_robots)
    fig, ax = _figure()
    tasks = _base(ax, scenario)
    trails = [ax.plot([], [], "-", color=c, lw=1.0, alpha=0.6, zorder=2)[0] for c in colours]
    robots = ax.scatter(
        np.full(scenario.n_robots, scenario.depot[0]),
        np.full(scenario.n_robots, scenario.depot[1]),
        s=55,
        c=colours,
        marker="D",
        edgecolors="black",
        linewidths=0.6,
        zorder=5,
    )
    _legend(ax, colours)
    ax.set_title(f"{_title(trace)}\nt = {0.0:6.1f} s", fontsize=10)
    fig.tight_layout()

    def draw(k: int) -> list[Any]:
        t = float(times[k])
        where = robot_positions(legs, t, scenario.depot)
        robots.set_offsets(where)
        for r, leg in enumerate(legs):
            passed = leg[leg[:, 0] < t] if leg.shape[0] else leg
            xy = (
                np.vstack([scenario.depot[None, :], passed[:, 4:6][:-1], where[r][None, :]])
                if passed.shape[0]
                else scenario.depot[None, :]
            )
            trails[r].set_data(xy[:, 0], xy[:, 1])
        state = np.full(scenario.n_tasks, OPEN_COLOUR, dtype=object)
        state[(scenario.deadline < t) & np.isnan(done_at)] = FAILED_COLOUR
        state[done_at <= t] = COMPLETED_COLOUR
        tasks.set_facecolor(list(state))
        ax.set_title(f"{_title(trace)}\nt = {t:6.1f} s", fontsize=10)
        return [robots, tasks, *trails]

    animation = FuncAnimation(fig, draw, frames=frames, blit=False)
    path = Path(path)
    with atomic_path(path, suffix=".gif") as tmp:
        animation.save(tmp, writer=PillowWriter(fps=fps), dpi=dpi)
    return path
