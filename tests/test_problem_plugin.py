"""A second Problem, defined only here, plays through the core unchanged (docs/design.md).

``one-shot``: every robot decides once, at t = 0, in index order; a robot takes one task that
no robot has taken yet (or none) and then retires. A task is completed when it is taken.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from mrta import Allocator, Problem, generate_scenario, load_trace, plugins
from mrta.hookspecs import hookimpl
from mrta.scenario import Scenario


class OneShotState:
    """The DecisionState of ``one-shot`` (robot, time, sizes, feasible, completion)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.n_tasks, self.n_robots = scenario.n_tasks, scenario.n_robots
        self.robot, self.time = -1, 0.0
        self.taken = np.zeros(self.n_tasks, dtype=bool)
        self.done = np.zeros(self.n_robots, dtype=bool)
        self._feasible = np.ones((self.n_robots, self.n_tasks), dtype=bool)

    @property
    def feasible(self) -> np.ndarray:
        view = self._feasible.view()
        view.flags.writeable = False
        return view

    def completed(self) -> np.ndarray:
        return self.taken.copy()

    def completion_rate(self) -> float:
        return float(self.taken.mean())


class OneShot(Problem[OneShotState]):
    name = "one-shot"

    def reset(self, scenario: Any) -> OneShotState:
        return OneShotState(scenario)

    def next_robot(self, state: OneShotState) -> int | None:
        left = np.flatnonzero(~state.done)
        state.robot = int(left[0]) if left.size else -1
        return None if state.robot < 0 else state.robot

    def step(self, state: OneShotState, robot: int, action: int) -> tuple[dict | None, float]:
        action = self.check_action(state, robot, action)
        reward = 0.0
        if action:
            state.taken[action - 1] = True
            state._feasible[:, action - 1] = False
            reward = 1.0 / state.n_tasks
        state.done[robot] = True
        state._feasible[robot] = False
        record = {"time": 0.0, "robot": robot, "action": action, "delivered": 0, "arrival": 0.0}
        return record, reward


class _OneShotPlugin:
    @staticmethod
    @hookimpl
    def register_problems(register):
        register("one-shot", OneShot)


@pytest.fixture
def with_one_shot(monkeypatch):
    registry = plugins.load_registry()
    registry.add_plugin(_OneShotPlugin, "one-shot-tests", "tests", "0")
    monkeypatch.setattr(plugins, "_registry", registry)
    return registry


def test_a_second_problem_plays_through_allocator_run_and_trace_files(with_one_shot, tmp_path):
    scenario = generate_scenario(10, 4, seed=0, problem="one-shot")
    assert scenario.to_dict()["problem"] == "one-shot"
    episode = Allocator("feasrnd").run(scenario)
    assert len(episode.decisions) == 4 and len(episode.completed) == 4
    assert episode.completion_rate == 0.4 and np.isclose(episode.total_reward, 0.4)
    assert {p["name"] for p in episode.plugins} == {"one-shot", "feasrnd"}
    path = episode.save_trace(tmp_path / "t.json")
    trace = load_trace(path)
    assert trace["scenario"] == scenario and trace["scenario"].problem == "one-shot"
    again = Allocator("feasrnd").run(trace["scenario"])  # replayed under its own problem
    assert again.decisions == episode.decisions


def test_a_plugin_for_another_problem_is_one_clear_error(with_one_shot):
    scenario = generate_scenario(10, 4, seed=0, problem="one-shot")
    with pytest.raises(
        ValueError,
        match=r"incentive 'bigmrta' .*supports the problems "
        r"collective-transport; the scenario is a 'one-shot' scenario",
    ):
        Allocator("bigmrta").run(scenario)


def test_an_unknown_problem_names_itself():
    scenario = generate_scenario(5, 2, seed=0, problem="no-such-problem")
    with pytest.raises(ValueError, match="problem 'no-such-problem' is not installed"):
        Allocator("feasrnd").run(scenario)


def test_a_second_problem_runs_through_the_benchmark(with_one_shot, tmp_path):
    from mrta.bench import BenchmarkConfig, run_benchmark

    for k in range(3):
        generate_scenario(10, 4, seed=k, problem="one-shot").save(tmp_path / "toy" / f"{k}.json")
    config = BenchmarkConfig(
        files=(tmp_path / "toy",),
        allocators=["feasrnd"],
        out=tmp_path / "out",
        backend="serial",
        progress=False,
    )
    result = run_benchmark(config, echo=lambda _: None)
    assert [float(r["completion_rate"]) for r in result.rows] == [0.4, 0.4, 0.4]
    assert "problem one-shot: tests 0" in result.rows[0]["plugins"]


def test_the_cli_and_the_env_take_the_problem(with_one_shot, tmp_path, capsys):
    import json

    from mrta.cli import main
    from mrta.env import CollectiveTransportEnv

    code = main(
        [
            "run",
            "--problem",
            "one-shot",
            "--allocator",
            "feasrnd",
            "--tasks",
            "10",
            "--robots",
            "4",
            "--json",
        ]
    )
    assert code == 0 and json.loads(capsys.readouterr().out)["completion_rate"] == 0.4
    main(
        [
            "generate",
            "--problem",
            "one-shot",
            "--tasks",
            "10",
            "--robots",
            "4",
            "--out",
            str(tmp_path / "g"),
        ]
    )
    (path,) = (tmp_path / "g").glob("*.json")
    assert json.loads(path.read_text())["problem"] == "one-shot"
    assert main(["run", "--scenario", str(path), "--problem", "other"]) == 2
    assert "is a 'one-shot' scenario" in capsys.readouterr().err
    with pytest.raises(ValueError, match="'one-shot' is not collective transport"):
        CollectiveTransportEnv(10, 2, problem="one-shot")
    assert CollectiveTransportEnv(10, 2, problem="collective-transport").problem.name
