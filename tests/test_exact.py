"""The exact solver (mrta.exact, ``mrta solve --exact``): checked against exhaustive enumeration.

The enumerator below walks the same decision tree as the solver, with no pruning, no bound and
no transposition table: every decision of a robot with a choice branches over the depot and
each feasible task, forced moves go to the depot. Its maximum is the optimum by definition.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from mrta import exact
from mrta.allocator import Allocator
from mrta.cli import main
from mrta.exact import MAX_TASKS, ExactResult, solve_exact, state_key, upper_bound
from mrta.interfaces import DEPOT
from mrta.problems.collective_transport import CollectiveTransport, State
from mrta.scenario import Scenario, generate_scenario
from mrta.testing import check_trace

PROBLEM = CollectiveTransport()
#: Short deadlines keep the exhaustive trees small (a few hundred to a few thousand nodes).
TINY: dict[str, Any] = {"deadline": (40.0, 220.0)}
#: Enumerations larger than this are skipped (hypothesis) or must not be chosen (fixed seeds).
ENUMERATION_LIMIT = 2500


class TooLarge(Exception):
    pass


def _advance(state: State) -> int | None:
    for robot, has_choice in PROBLEM.decisions(state):
        if has_choice:
            return robot
        PROBLEM.step(state, robot, DEPOT)
    return None


def enumerate_optimum(
    scenario: Scenario,
    *,
    check_bound: bool = False,
    limit: int = ENUMERATION_LIMIT,
    values: dict[bytes, set[int]] | None = None,
) -> int:
    """The most tasks any decision sequence completes, by visiting every one of them.

    With ``check_bound``, asserts at every decision point that ``upper_bound`` is at least the
    best its subtree reaches; ``values`` collects, for each ``state_key``, the bests of the
    decision points with that key. TooLarge beyond ``limit`` decision points.
    """
    count = 0

    def visit(state: State, robot: int) -> int:
        nonlocal count
        count += 1
        if count > limit:
            raise TooLarge
        best = 0
        for action in [DEPOT, *(np.flatnonzero(state.feasible[robot]) + 1).tolist()]:
            child = state.copy()
            PROBLEM.step(child, robot, action)
            following = _advance(child)
            value = int(child.completed().sum()) if following is None else visit(child, following)
            best = max(best, value)
        if check_bound:
            assert upper_bound(state) >= best, (state_key(state), best)
        if values is not None:
            values.setdefault(state_key(state), set()).add(best)
        return best

    state = PROBLEM.reset(scenario)
    robot = _advance(state)
    return int(state.completed().sum()) if robot is None else visit(state, robot)


def _check_result(result: ExactResult, scenario: Scenario) -> None:
    """The solution is a valid trace whose numbers agree with each other."""
    assert check_trace(result.trace) == []
    assert result.trace["allocator"] == "exact"
    assert result.episode.scenario == scenario
    assert result.completion_rate == pytest.approx(len(result.episode.completed) / scenario.n_tasks)
    assert result.nodes >= 0  # 0: no robot ever had a choice
    assert result.seconds >= 0
    assert result.upper_bound >= result.completion_rate
    assert result.completion_rate >= result.start_rate


#: (n_tasks, seed) of TINY scenarios whose enumeration stays under the limit, BiG-MRTA's
#: result included where it is not optimal (the solver must find better).
FIXED = [
    (1, 0),
    (2, 4),
    (2, 5),
    (3, 1),
    (3, 11),
    (4, 2),
    (4, 9),
    (4, 10),
    (5, 0),
    (5, 1),
    (5, 3),
    (5, 7),
]


@pytest.mark.parametrize(("n_tasks", "seed"), FIXED)
def test_the_solver_finds_the_enumerated_optimum_and_proves_it(n_tasks, seed):
    scenario = generate_scenario(n_tasks, 2, seed=seed, **TINY)
    optimum = enumerate_optimum(scenario)
    result = solve_exact(scenario)
    _check_result(result, scenario)
    assert result.proven and result.stopped is None
    assert len(result.episode.completed) == optimum
    assert result.upper_bound == result.completion_rate


def test_the_fixed_scenarios_include_ones_where_bigmrta_is_not_optimal():
    """Otherwise the comparison above could pass with BiG-MRTA's own answer."""
    worse = 0
    for n_tasks, seed in FIXED:
        scenario = generate_scenario(n_tasks, 2, seed=seed, **TINY)
        if len(Allocator("bigmrta").run(scenario).completed) < enumerate_optimum(scenario):
            worse += 1
    assert worse >= 3


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(n_tasks=st.integers(1, 5), seed=st.integers(0, 2**31 - 1), mixed=st.booleans())
def test_the_solver_matches_enumeration_on_drawn_scenarios(n_tasks, seed, mixed):
    options = dict(TINY)
    if mixed:  # a mixed fleet: per-robot capacity, range and speed
        options.update(capacity=(3, 8), range=(2.5, 4.0), speed=(0.008, 0.012))
    scenario = generate_scenario(n_tasks, 2, seed=seed, **options)
    try:
        optimum = enumerate_optimum(scenario, check_bound=True)
    except TooLarge:
        assume(False)
    result = solve_exact(scenario)
    _check_result(result, scenario)
    assert result.proven
    assert len(result.episode.completed) == optimum


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_bound_is_never_below_what_the_subtree_reaches(seed):
    """upper_bound is checked at every decision point of whole enumerated trees."""
    enumerate_optimum(generate_scenario(4, 2, seed=seed, **TINY), check_bound=True)


@pytest.mark.parametrize("seed", range(6))
def test_the_bound_holds_along_the_episodes_of_other_allocators(seed):
    """On paper-sized small scenarios: every state an allocator passes through is bounded by
    at least what that allocator then completes."""
    scenario = generate_scenario(8, 2 + seed % 2, seed=seed)
    for name in ("bigmrta", "feasrnd"):
        allocator = Allocator(name, seed=seed)
        allocator.reset(scenario, np.random.default_rng(seed))
        state = PROBLEM.reset(scenario)
        states = []
        for robot, has_choice in PROBLEM.decisions(state):
            states.append(state.copy())
            PROBLEM.step(state, robot, allocator.decide(state, robot) if has_choice else DEPOT)
        reached = int(state.completed().sum())
        assert all(upper_bound(s) >= reached for s in states)


@pytest.mark.parametrize("seed", [0, 3, 5])
def test_paper_size_scenarios_are_solved_and_never_worse_than_the_allocators(seed):
    scenario = generate_scenario(6, 2, seed=seed)
    result = solve_exact(scenario)
    _check_result(result, scenario)
    assert result.proven
    for name in ("bigmrta", "feasrnd"):
        for run in range(3):
            episode = Allocator(name, seed=run).run(scenario)
            assert result.completion_rate >= episode.completion_rate


def test_a_node_limit_gives_an_unproven_result_that_says_so():
    scenario = generate_scenario(8, 2, seed=5)  # BiG-MRTA: 5 of 8, the optimum 7
    result = solve_exact(scenario, max_nodes=2)
    _check_result(result, scenario)
    assert not result.proven
    assert result.stopped == "node limit"
    assert result.upper_bound > result.completion_rate
    assert result.summary()["proven"] is False
    full = solve_exact(scenario)
    assert full.proven and full.completion_rate == pytest.approx(7 / 8)
    assert result.upper_bound >= full.completion_rate >= result.completion_rate


def test_a_time_limit_gives_an_unproven_result_that_says_so():
    result = solve_exact(generate_scenario(8, 2, seed=11), time_limit=1e-6)
    assert not result.proven
    assert result.stopped == "time limit"
    assert check_trace(result.trace) == []


def _mirrored() -> Scenario:
    """Tasks 1 and 2 lie 0.25 km either side of the depot (exactly, in binary): one robot
    serving 1 then coming back is where and when it is after serving 2 instead, with full
    payload and range; only what is left to serve differs. Task 2 is due early, task 3 late."""
    return Scenario(
        depot=np.array([0.5, 0.5]),
        task_xy=np.array([[0.25, 0.5], [0.75, 0.5], [0.5, 0.875]]),
        demand=np.array([6, 6, 1]),
        deadline=np.array([200.0, 60.0, 500.0]),
        n_robots=1,
    )


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_decision_points_with_one_key_have_one_future(seed):
    """The transposition table may reuse a result only for states with the same future."""
    scenario = _mirrored() if seed is None else generate_scenario(4, 2, seed=seed, **TINY)
    values: dict[bytes, set[int]] = {}
    optimum = enumerate_optimum(scenario, values=values)
    assert all(len(seen) == 1 for seen in values.values())
    assert len(solve_exact(scenario).episode.completed) == optimum


def test_the_mirrored_scenario_meets_the_same_robots_with_different_work_left():
    """So the key test above can fail: a key blind to the demand left would merge them."""
    problem, scenario = PROBLEM, _mirrored()
    ends = []
    for first in (1, 2):
        state = problem.reset(scenario)
        robot = _advance(state)
        assert robot == 0
        problem.step(state, robot, first)
        robot = _advance(state)  # at task `first`, with its payload used up: forced home
        assert robot is not None
        ends.append(state)
    a, b = ends
    for field in ("robot_node", "robot_next_time", "robot_range", "robot_payload"):
        assert np.array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.task_unreserved, b.task_unreserved)
    assert state_key(a) != state_key(b)


def test_the_transposition_key_sees_what_the_future_depends_on():
    state = PROBLEM.reset(generate_scenario(5, 2, seed=0))
    robot = _advance(state)
    assert robot is not None
    copy = state.copy()
    assert state_key(copy) == state_key(state)
    task = int(np.flatnonzero(state.feasible[robot])[0]) + 1
    PROBLEM.step(copy, robot, task)
    assert state_key(copy) != state_key(state)
    # Each thing the rules read of a robot, and the demand left, is in the key (set by hand
    # here: the rules rarely meet two states that differ in one of them only).
    for name, change in (
        ("_next_time", 1.0),
        ("_range", -0.5),
        ("_node", 1),
        ("_payload", -1),
        ("_retired", True),
        ("_unreserved", -1),
    ):
        other = state.copy()
        getattr(other, name)[0] += change
        assert state_key(other) != state_key(state), name


def test_too_large_scenarios_are_refused_up_front():
    with pytest.raises(ValueError, match=rf"{MAX_TASKS + 1} tasks x 2 robots is too large"):
        solve_exact(generate_scenario(MAX_TASKS + 1, 2, seed=0))
    with pytest.raises(ValueError, match="too large"):
        solve_exact(generate_scenario(4, 9, seed=0))


@pytest.mark.parametrize(
    ("options", "field"),
    [({"release_fraction": 0.5}, "tasks.release"), ({"failure_fraction": 1.0}, "robots.failure")],
)
def test_releases_and_failures_are_refused(options, field):
    scenario = generate_scenario(4, 2, seed=0, **options)
    with pytest.raises(ValueError, match=rf"^{field}: the exact solver refuses"):
        solve_exact(scenario)


def test_another_problem_is_refused():
    scenario = generate_scenario(4, 2, seed=0, problem="other-problem")
    with pytest.raises(ValueError, match=r"^problem: 'other-problem'"):
        solve_exact(scenario)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"time_limit": 0}, "time_limit"),
        ({"time_limit": float("nan")}, "time_limit"),
        ({"time_limit": True}, "time_limit"),
        ({"max_nodes": 0}, "max_nodes"),
        ({"max_nodes": 2.5}, "max_nodes"),
        ({"max_nodes": True}, "max_nodes"),
    ],
)
def test_bad_limits_are_refused(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        solve_exact(generate_scenario(3, 2, seed=0), **kwargs)


def test_cli_solve_exact_writes_a_trace_and_prints_json(tmp_path, capsys):
    scenario = generate_scenario(5, 2, seed=3)
    path = scenario.save(tmp_path / "scenario.json")
    trace = tmp_path / "out" / "best.json"
    assert main(["solve", "--exact", str(path), "--trace", str(trace), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["proven"] is True
    assert summary["allocator"] == "exact"
    assert summary["nodes"] >= 1
    assert summary["completion_rate"] == pytest.approx(solve_exact(scenario).completion_rate)
    assert check_trace(trace) == []
    data = json.loads(trace.read_text())
    assert data["completion_rate"] == pytest.approx(summary["completion_rate"])


def test_cli_solve_text_says_proven_or_not(tmp_path, capsys):
    path = generate_scenario(8, 2, seed=5).save(tmp_path / "scenario.json")
    assert main(["solve", "--exact", str(path)]) == 0
    assert "proven optimal" in capsys.readouterr().out
    assert main(["solve", "--exact", str(path), "--max-nodes", "2"]) == 0
    out = capsys.readouterr().out
    assert "NOT proven optimal" in out and "node limit" in out


def test_cli_solve_errors_are_one_line(tmp_path, capsys):
    big = generate_scenario(MAX_TASKS + 1, 2, seed=0).save(tmp_path / "big.json")
    assert main(["solve", "--exact", str(big)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mrta solve: error: scenario:") and "too large" in err
    assert len(err.strip().splitlines()) == 1
    assert main(["solve", str(big)]) == 2
    assert "--exact" in capsys.readouterr().err


@pytest.mark.parametrize("seed", [1, 5, 9])
def test_the_bound_changes_the_work_never_the_optimum(seed, monkeypatch):
    """Larger trees than the enumeration takes: the same search with the bound replaced by the
    trivial one (every task may still complete) must find the same optimum."""
    scenario = generate_scenario(5, 2, seed=seed, deadline=(100.0, 350.0))
    expected = solve_exact(scenario)
    assert expected.proven

    def trivial(self, state, floor=-1, *, slack=False):
        self.slack = -np.inf
        return self.n_tasks

    monkeypatch.setattr(exact._Bound, "__call__", trivial)
    plain = solve_exact(scenario)
    assert plain.proven
    assert plain.completion_rate == expected.completion_rate
    assert plain.nodes > expected.nodes


def test_the_benchmark_script_prints_its_table(capsys):
    spec = importlib.util.spec_from_file_location(
        "exact_benchmark", Path(__file__).resolve().parents[1] / "benchmarks" / "exact.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["exact_benchmark"] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    assert module.main(["--sizes", "4/2", "--seeds", "2", "--details"]) == 0
    out = capsys.readouterr().out
    assert "4/2 seed 0: optimum" in out and "4/2 seed 1: optimum" in out
    row = next(line for line in out.splitlines() if line.startswith("| 4/2 |"))
    assert row.split("|")[2].strip() == "2"  # scenarios
    assert row.split("|")[3].strip() == "2"  # proven
    with pytest.raises(SystemExit):
        module.main(["--sizes", "4/0"])


def test_cli_solve_notes_that_larger_scenarios_may_take_long(tmp_path, capsys):
    path = generate_scenario(9, 3, seed=0).save(tmp_path / "nine.json")
    assert main(["solve", "--exact", str(path), "--json"]) == 0
    captured = capsys.readouterr()
    assert "mrta solve: note: 9 tasks can take minutes" in captured.err
    assert json.loads(captured.out)["tasks"] == 9
    assert main(["solve", "--exact", str(path), "--time-limit", "30", "--json"]) == 0
    assert capsys.readouterr().err == ""
