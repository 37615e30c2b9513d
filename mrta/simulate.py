"""Running a Policy on a scenario: ``run_episode`` -> Episode (trace, metrics, timings).

The trace format (``mrta-trace/1``, JSON)::

    {"format": "mrta-trace/1", "scenario": {...}, "allocator": "name",
     "decisions": [{"time": t, "robot": r, "action": a, "delivered": q, "arrival": t2}, ...],
     "completed": [task numbers 1..N_T], "completion_rate": rate}

Decisions are in the order taken; ``delivered`` is what the decision reserves; ``arrival`` is the
robot's next decision time; a robot that retires leaves no record; the trace runs until every
robot has retired.
"""

from __future__ import annotations

import os
import time as _time
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mrta import plugins
from mrta.files import read_json, write_json
from mrta.interfaces import DEPOT, Policy, Problem
from mrta.plugins import PluginError
from mrta.scenario import DEFAULT_PROBLEM, Scenario, number_field

TRACE_FORMAT = "mrta-trace/1"
#: An episode warns once its decisions pass this many per robot and task: ordinary episodes take
#: 1-25 (BiG-MRTA at 500/120: 16); an incentive whose weights tie everywhere can make waiting
#: robots re-decide at every other robot's decision (docs/performance.md, "Ties").
DECISIONS_PER_LINE_WARNING = 50
_RECORD_KEYS = ("time", "robot", "action", "delivered", "arrival")


@dataclass
class Episode:
    """The outcome of one episode.

    Attributes:
        scenario: the scenario played.
        allocator: the policy's name.
        decisions: trace records, in the order taken.
        completed: task numbers (1..N_T) whose whole demand was delivered by its deadline.
        completion_rate: len(completed) / N_T.
        decision_times: (policy calls,) seconds the policy took at each decision it was asked
            (a robot whose only option is the depot is not asked: it goes there).
        wall_time: seconds the whole episode took (simulator included).
        total_reward: sum of the rewards (equals completion_rate).
        plugins: the kind, name, plugin, package and version of every part that played
            (``Allocator.provenance()``; empty for a bare Policy).
    """

    scenario: Scenario
    allocator: str
    decisions: list[dict[str, Any]]
    completed: list[int]
    completion_rate: float
    decision_times: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wall_time: float = 0.0
    total_reward: float = 0.0
    plugins: list[dict[str, str]] = field(default_factory=list)

    @property
    def policy_calls(self) -> int:
        """How many times the policy was asked to decide."""
        return int(self.decision_times.size)

    @property
    def decision_time_total(self) -> float:
        """Seconds spent in the policy over the episode."""
        return float(self.decision_times.sum())

    @property
    def decision_time_mean(self) -> float:
        """Mean seconds per policy decision (0 if it was never asked)."""
        return float(self.decision_times.mean()) if self.decision_times.size else 0.0

    def summary(self) -> dict[str, Any]:
        """The metrics as a JSON-ready dict (the ``mrta run --json`` object)."""
        return {
            "allocator": self.allocator,
            "completion_rate": self.completion_rate,
            "decisions": len(self.decisions),
            "policy_calls": self.policy_calls,
            "decision_time_total_s": self.decision_time_total,
            "decision_time_mean_s": self.decision_time_mean,
        }

    def to_trace(self) -> dict[str, Any]:
        """The ``mrta-trace/1`` object of this episode."""
        return {
            "format": TRACE_FORMAT,
            "scenario": self.scenario.to_dict(),
            "allocator": self.allocator,
            "decisions": self.decisions,
            "completed": self.completed,
            "completion_rate": self.completion_rate,
            **({"plugins": self.plugins} if self.plugins else {}),
        }

    def save_trace(self, path: str | os.PathLike[str]) -> Path:
        """Write the trace file atomically."""
        return write_json(path, self.to_trace())


def run_episode(
    scenario: Scenario,
    policy: Policy[Any],
    seed: int | None = 0,
    *,
    problem: Problem[Any] | None = None,
    name: str | None = None,
) -> Episode:
    """Play ``policy`` on ``scenario`` until every robot has retired.

    Args:
        scenario: the scenario.
        policy: any Policy (an Allocator included).
        seed: seeds the generator handed to ``policy.reset`` (same seed, same trace).
        problem: the rules (default: the registered Problem the scenario names,
            ``scenario.problem``, collective-transport unless it says otherwise).
        name: the allocator name written into the trace (default: ``policy.name``).
    """
    if problem is None:
        problem = plugins.create("problem", getattr(scenario, "problem", DEFAULT_PROBLEM))
    rng = np.random.default_rng(seed)
    state = problem.reset(scenario)
    label = name or getattr(policy, "name", "") or type(policy).__name__
    policy.reset(scenario, rng)
    decisions: list[dict[str, Any]] = []
    times: list[float] = []
    total_reward = 0.0
    clock = _time.perf_counter
    start = clock()
    explosion = DECISIONS_PER_LINE_WARNING * (scenario.n_tasks + scenario.n_robots)
    for robot, has_choice in problem.decisions(state):
        if has_choice:
            t0 = clock()
            try:
                action = policy.decide(state, robot)
            except PluginError:
                raise
            except Exception as exc:
                raise PluginError(
                    f"policy {label!r}, decision of robot {robot} at t={state.time:.3f} s: "
                    f"{type(exc).__name__}: {exc}"
                ) from exc
            times.append(clock() - t0)
        else:
            action = DEPOT
        record, reward = problem.step(state, robot, action)
        total_reward += reward + problem.collect_reward(state)
        if record is not None:
            decisions.append(record)
            if len(decisions) == explosion:
                warnings.warn(
                    f"mrta: {label!r} has taken {explosion} decisions on a {scenario.n_tasks}-task "
                    f"/ {scenario.n_robots}-robot scenario ({DECISIONS_PER_LINE_WARNING} per task "
                    "and robot) and goes on: robots waiting at the depot re-decide at every other "
                    "robot's decision, which weights that tie everywhere make endless "
                    "(docs/performance.md, 'Ties')",
                    RuntimeWarning,
                    stacklevel=2,
                )
    total_reward += problem.collect_reward(state)  # events after the last decision
    wall = clock() - start
    completed = (np.flatnonzero(state.completed()) + 1).tolist()
    provenance = getattr(policy, "provenance", None)
    return Episode(
        scenario=scenario,
        allocator=label,
        decisions=decisions,
        completed=completed,
        completion_rate=len(completed) / scenario.n_tasks,
        decision_times=np.asarray(times),
        wall_time=wall,
        total_reward=total_reward,
        plugins=list(provenance()) if callable(provenance) else [],
    )


def load_trace(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a trace file; returns its object with ``scenario`` as a Scenario."""
    path = Path(path)
    try:
        return parse_trace(read_json(path))
    except ValueError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path}: {exc}") from None


def parse_trace(data: object) -> dict[str, Any]:
    """Check a ``mrta-trace/1`` object field by field (ValueError names the bad one)."""
    if not isinstance(data, Mapping):
        raise ValueError(f"trace: {type(data).__name__} must be a JSON object")
    if data.get("format") != TRACE_FORMAT:
        raise ValueError(
            f"format: {data.get('format')!r} is not supported (expected {TRACE_FORMAT!r})"
        )
    for key in ("scenario", "allocator", "decisions", "completed", "completion_rate"):
        if key not in data:
            raise ValueError(f"{key}: missing from the trace")
    try:
        scenario = Scenario.from_dict(data["scenario"])
    except ValueError as exc:
        raise ValueError(f"scenario.{exc}") from None
    if not isinstance(data["allocator"], str):
        raise ValueError(f"allocator: {data['allocator']!r} must be a string")
    decisions = data["decisions"]
    if not isinstance(decisions, list):
        raise ValueError(f"decisions: {type(decisions).__name__} must be a list")
    n_t, n_r = scenario.n_tasks, scenario.n_robots
    for k, rec in enumerate(decisions):
        if not isinstance(rec, Mapping):
            raise ValueError(f"decisions[{k}]: {type(rec).__name__} must be an object")
        for key in _RECORD_KEYS:
            if key not in rec:
                raise ValueError(f"decisions[{k}].{key}: missing from the record")
            number_field(f"decisions[{k}].{key}", rec[key])
        for key, high in (("robot", n_r - 1), ("action", n_t), ("delivered", None)):
            value = rec[key]
            if value != int(value) or value < 0 or (high is not None and value > high):
                bound = f"an integer in 0..{high}" if high is not None else "an integer >= 0"
                raise ValueError(f"decisions[{k}].{key}: {value!r} must be {bound}")
    completed = data["completed"]
    if not isinstance(completed, list) or any(
        isinstance(c, bool) or not isinstance(c, int) or not 1 <= c <= n_t for c in completed
    ):
        raise ValueError(f"completed: must be a list of task numbers 1..{n_t}")
    rate = data["completion_rate"]
    if (
        isinstance(rate, bool)
        or not isinstance(rate, (int, float))
        or not 0 <= rate <= 1
        or rate != rate
    ):
        raise ValueError(f"completion_rate: {rate!r} must be a number in [0, 1]")
    if len(set(completed)) != len(completed):
        raise ValueError("completed: lists a task more than once")
    if abs(rate - len(completed) / n_t) > 1e-9:
        raise ValueError(
            f"completion_rate: {rate!r} disagrees with completed ({len(completed)} of {n_t} "
            f"tasks is {len(completed) / n_t!r})"
        )
    if "plugins" in data:
        parts = data["plugins"]
        if not isinstance(parts, list) or not all(
            isinstance(p, Mapping) and all(isinstance(v, str) for v in p.values()) for p in parts
        ):
            raise ValueError(
                "plugins: must be a list of objects of strings (kind, name, package...)"
            )
    out = dict(data)
    out["scenario"] = scenario
    return out
