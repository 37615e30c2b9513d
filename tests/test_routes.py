"""The ``routes`` policy: external route plans replayed under mrta's rules (docs/optimality.md,
"Route plans"): the best-known routes reach 100 % and the referee accepts their traces; JSON
plans; releases make a trip wait at the depot; infeasible steps are skipped or refused."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from mrta import Allocator, Scenario, plugins
from mrta.cli import main
from mrta.instances import (
    SHIPPED,
    import_vrplib,
    read_routes,
    shipped_instance,
    shipped_solution,
)
from mrta.plugins import PluginError
from mrta.testing import check_policy, check_trace


def line(n_tasks=3, **fields):
    """Tasks on the x axis at 10, 20, 30 ... (depot at 0), speed 1, demand 1 each."""
    base = {
        "depot": [0.0, 0.0],
        "task_xy": [[10.0 * (i + 1), 0.0] for i in range(n_tasks)],
        "demand": [1] * n_tasks,
        "deadline": [1000.0] * n_tasks,
        "n_robots": 2,
        "capacity": 5,
        "range": 1e4,
        "speed": 1.0,
    }
    base.update(fields)
    return Scenario(**base)


def replay(scenario, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no step may be skipped
        allocator = Allocator("routes", **options)
        return allocator, allocator.run(scenario)


@pytest.mark.parametrize("name", SHIPPED)
def test_best_known_routes_reach_every_task_and_the_referee_agrees(name):
    imported = import_vrplib(shipped_instance(name), shipped_solution(name))
    _, episode = replay(imported.scenario, solution=shipped_solution(name))
    assert episode.completion_rate == 1.0
    assert check_trace(episode) == []
    # Every robot served exactly the tasks of its route, in its order.
    served = {r: [] for r in range(imported.scenario.n_robots)}
    for record in episode.decisions:
        if record["action"]:
            served[record["robot"]].append(record["action"])
    for r, route in enumerate(imported.routes):
        assert served[r] == [step for step in route if step]


def test_a_json_plan_plays_like_the_same_routes_given_directly(tmp_path):
    s = line(4)
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps({"routes": [[1, 0, 3], [2, 4]]}))
    _, from_file = replay(s, solution=plan)
    _, direct = replay(s, routes=[[1, 0, 3], [2, 4]])
    assert from_file.decisions == direct.decisions
    assert from_file.completion_rate == 1.0 and check_trace(from_file) == []
    robot0 = [(d["action"], d["time"]) for d in from_file.decisions if d["robot"] == 0]
    assert robot0[:3] == [(1, 0.0), (0, 10.0), (3, 20.0)]  # 0 inside a route: back to reload


def test_a_trip_waits_at_the_depot_until_all_its_tasks_are_released():
    s = line(3, release=[0.0, 40.0, 0.0], n_robots=1)
    _, episode = replay(s, routes=[[1, 2, 0, 3]])
    assert episode.completion_rate == 1.0 and check_trace(episode) == []
    first_task = next(d for d in episode.decisions if d["action"])
    assert first_task["action"] == 1 and first_task["time"] == 40.0  # task 2 is released at 40
    assert episode.decisions[0]["action"] == 0 and episode.decisions[0]["time"] == 0.0


def test_the_replay_uses_nothing_of_an_unreleased_task():
    plan = [[1, 0, 2, 3], [3, 1]]
    s = line(3, release=[0.0, 60.0, 0.0])
    data = s.to_dict()
    data["tasks"]["x"][1], data["tasks"]["deadline"][1] = 5.0, 70.0  # task 2, unreleased
    changed = Scenario.from_dict(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        first, second = (Allocator("routes", routes=plan).run(x) for x in (s, changed))
    before = [[d for d in e.decisions if d["time"] < 60.0] for e in (first, second)]
    assert before[0] == before[1] and before[0]


def test_infeasible_steps_are_skipped_with_a_warning_or_refused():
    s = line(3, deadline=[1000.0, 15.0, 1000.0])  # task 2 (at 20) is out of reach by t = 15
    allocator = Allocator("routes", routes=[[1, 2, 3], [1]])  # task 1 twice
    with pytest.warns(RuntimeWarning) as caught:
        episode = allocator.run(s)
    messages = sorted(str(w.message) for w in caught)
    assert len(messages) == 2
    assert "robot 0 at t=10: task 2 of its route is skipped (it would arrive" in messages[0]
    assert "robot 1 at t=0: task 1 of its route is skipped (its demand is already" in messages[1]
    assert check_trace(episode) == []
    assert sorted(episode.completed) == [1, 3]
    skipped = allocator.policy.skipped
    assert [(x["robot"], x["task"]) for x in skipped] == [(1, 1), (0, 2)]
    assert "after its deadline 15" in skipped[1]["why"]
    strict = Allocator("routes", routes=[[1, 2, 3]], on_infeasible="error")
    with pytest.raises(PluginError, match=r"task 2 of its route is infeasible .*deadline 15"):
        strict.run(s)


def test_a_trip_over_the_capacity_is_sent_home_by_the_rules_and_goes_on_from_there():
    s = line(3, capacity=2, demand=[1, 2, 1], n_robots=1)
    _, episode = replay(s, routes=[[1, 2, 3]])
    # Task 2 gets the 1 unit left; the spent robot has no choice but the depot (a forced
    # move), and the plan goes on from there with task 3.
    assert [d["action"] for d in episode.decisions] == [1, 2, 0, 3, 0]
    assert episode.completed == [1, 3]
    assert check_trace(episode) == []


def test_robots_without_a_route_and_unfinished_plans_still_end_the_episode():
    s = line(3, n_robots=3)
    _, episode = replay(s, routes=[[2]])
    assert episode.completed == [2] and check_trace(episode) == []


def test_plans_that_do_not_fit_the_scenario_are_refused(tmp_path):
    s = line(3)
    with pytest.raises(ValueError, match="the plan has 3 routes but the scenario has 2 robots"):
        Allocator("routes", routes=[[1], [2], [3]]).run(s)
    with pytest.raises(ValueError, match=r"task 7 is not a task number 1\.\.3"):
        Allocator("routes", routes=[[1, 7]]).run(s)
    with pytest.raises(ValueError, match="give the plan"):
        Allocator("routes")
    with pytest.raises(ValueError, match="not both"):
        Allocator("routes", routes=[[1]], solution=tmp_path / "x.sol")
    with pytest.raises(ValueError, match="no such route file"):
        Allocator("routes", solution=tmp_path / "x.sol")
    with pytest.raises(ValueError, match="on_infeasible"):
        Allocator("routes", routes=[[1]], on_infeasible="ignore")


def test_a_folder_holds_one_plan_per_scenario(tmp_path):
    s = line(3)
    (tmp_path / "mine.sol").write_text("Route #1: 1 2\nRoute #2: 3\n")
    named = Scenario.from_dict(s.to_dict(), name="mine")
    _, episode = replay(named, solution=tmp_path)
    assert episode.completion_rate == 1.0
    with pytest.raises(ValueError, match=r"no plan other\.sol or other\.routes\.json"):
        Allocator("routes", solution=tmp_path).run(Scenario.from_dict(s.to_dict(), name="other"))


def test_the_replayer_keeps_the_policy_contract():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # short ranges skip steps
        check_policy("routes", routes=[[1, 2, 0, 3], [4]])
    entry = plugins.registry().get("policy", "routes")
    assert entry.factory.problems == ("collective-transport",)


# ---- mrta run --option ---------------------------------------------------------------------------


def test_mrta_run_takes_the_plan_as_an_allocator_option(tmp_path, capsys):
    out = tmp_path / "in"
    assert main(["import", "vrplib", "RC201R0.75", "--solution", "best", "--out", str(out)]) == 0
    capsys.readouterr()
    argv = ["run", "--scenario", str(out / "RC201R0.75.json"), "--allocator", "routes"]
    trace = tmp_path / "trace.json"
    plan = f"routes.solution={out / 'RC201R0.75.sol'}"
    assert main([*argv, "--option", plan, "--trace", str(trace), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["completion_rate"] == 1.0
    assert check_trace(trace) == []
    assert main([*argv, "--option", plan, "--option", "routes.on_infeasible=maybe"]) == 2
    assert "option on_infeasible='maybe': must be one of 'skip', 'error'" in capsys.readouterr().err
    assert main([*argv, "--option", plan, "--option", "bigmrta.alpha=1"]) == 2
    assert "'bigmrta' is not the allocator run (--allocator routes)" in capsys.readouterr().err
    assert main([*argv, "--option", plan, "--option", f"routes.solution={plan}"]) == 2
    assert "given twice" in capsys.readouterr().err


def test_mrta_run_types_the_options_of_an_incentive(capsys):
    argv = ["run", "--allocator", "bigmrta", "--tasks", "12", "--robots", "2", "--json"]
    assert main([*argv, "--option", "bigmrta.alpha=deadline"]) == 0
    by_deadline = json.loads(capsys.readouterr().out)["completion_rate"]
    assert 0 <= by_deadline <= 1
    assert main([*argv, "--option", "bigmrta.alpha=-3"]) == 2
    assert "alpha" in capsys.readouterr().err
    assert main([*argv, "--checkpoint", "x.pt", "--option", "bigmrta.checkpoint=y.pt"]) == 2
    assert "unknown option 'checkpoint'" in capsys.readouterr().err


def test_the_shipped_plans_read_back_as_routes():
    for name in SHIPPED:
        routes = read_routes(shipped_solution(name))
        assert routes and all(isinstance(step, int) for route in routes for step in route)
        assert np.unique([step for route in routes for step in route if step]).size == sum(
            1 for route in routes for step in route if step
        )  # each client once
