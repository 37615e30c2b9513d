"""mrta.instances and ``mrta import vrplib``: the VRPLIB mapping, bad files, the routes count of
a solution, the shipped instances; and BiG-MRTA's time scale ``alpha="deadline"``."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import vrplib

from mrta import Allocator, Scenario, generate_scenario, plugins
from mrta.cli import main
from mrta.instances import (
    RANGE_FACTOR,
    SHIPPED,
    from_vrplib,
    import_vrplib,
    read_routes,
    shipped_instance,
    shipped_solution,
)
from mrta.scenario import MAX_MAGNITUDE

#: A three-client multi-trip VRPTW with release dates (node 1 is the depot).
SMALL = """NAME: tiny
TYPE: MTVRPTWR
EDGE_WEIGHT_TYPE: EUC_2D
DIMENSION: 4
VEHICLES: 3
CAPACITY: 10
SERVICE_TIME: 5
NODE_COORD_SECTION
1 0 0
2 3 4
3 6 8
4 0 10
DEMAND_SECTION
1 0
2 4
3 6
4 10
TIME_WINDOW_SECTION
1 0 500
2 10 100
3 0 200
4 20 300
RELEASE_TIME_SECTION
1 0
2 0
3 50
4 0
DEPOT_SECTION
1
-1
EOF
"""


def write(tmp_path, text=SMALL, name="tiny.vrp"):
    path = tmp_path / name
    path.write_text(text)
    return path


def edit(text, old, new):
    assert old in text
    return text.replace(old, new)


# ---- the mapping ---------------------------------------------------------------------------------


def test_every_field_is_mapped_as_documented(tmp_path):
    imported = import_vrplib(write(tmp_path))
    s = imported.scenario
    assert s.name == "tiny"
    np.testing.assert_array_equal(s.depot, [0, 0])
    np.testing.assert_array_equal(s.task_xy, [[3, 4], [6, 8], [0, 10]])
    np.testing.assert_array_equal(s.demand, [4, 6, 10])  # as given
    np.testing.assert_array_equal(s.deadline, [100, 200, 300])  # the windows' close
    np.testing.assert_array_equal(s.release, [0, 50, 0])  # format 2
    assert s.to_dict()["format"] == "mrta-scenario/2"
    assert (s.n_robots, s.capacity, s.speed) == (3, 10, 1.0)
    # The range never binds: twice the longest trip a feasible plan makes (deadline + way home).
    longest = max(100 + 5, 200 + 10, 300 + 10)
    assert s.range == pytest.approx(RANGE_FACTOR * longest)
    assert "SERVICE_TIME" in imported.dropped
    assert "TIME_WINDOW_SECTION opens (ready times)" in imported.dropped
    assert imported.vehicles == 3 and imported.routes is None


def test_without_release_dates_a_plain_scenario_is_written(tmp_path):
    text = edit(SMALL, "3 50\n", "3 0\n")
    s = from_vrplib(write(tmp_path, text))
    assert s.release is None and s.to_dict()["format"] == "mrta-scenario/1"


def test_the_range_stays_within_the_scenario_limit(tmp_path):
    text = edit(SMALL, "4 20 300\n", "4 20 999999999\n")  # + the way home: above 1e9
    with pytest.raises(ValueError, match=r"TIME_WINDOW_SECTION: .*range above the scenario"):
        from_vrplib(write(tmp_path, text))
    text = edit(SMALL, "4 20 300\n", "4 20 900000000\n")  # twice that is capped: still enough
    assert from_vrplib(write(tmp_path, text)).range == MAX_MAGNITUDE


def test_a_solution_sets_the_fleet_to_its_number_of_routes(tmp_path):
    plan = tmp_path / "tiny.json"
    plan.write_text(json.dumps([[1, 0, 2], [3]]))
    imported = import_vrplib(write(tmp_path), plan)
    assert imported.scenario.n_robots == 2  # not VEHICLES = 3
    assert imported.routes == [[1, 0, 2], [3]]
    assert from_vrplib(write(tmp_path), [[1, 2, 3]]).n_robots == 1


@pytest.mark.parametrize("name", [n for n in SHIPPED if n != "C1_10_1"])
def test_shipped_instances_match_their_files(name):
    path = shipped_instance(name)
    raw = vrplib.read_instance(path, compute_edge_weights=False)
    s = from_vrplib(path)
    assert s.n_robots == raw["vehicles"] and s.capacity == raw["capacity"]
    np.testing.assert_array_equal(s.demand, raw["demand"][1:])
    np.testing.assert_array_equal(s.deadline, raw["time_window"][1:, 1])
    np.testing.assert_array_equal(s.task_release, raw["release_time"][1:])
    routes = read_routes(shipped_solution(name))
    assert from_vrplib(path, shipped_solution(name)).n_robots == len(routes)


def test_the_large_instance_takes_its_fleet_from_the_best_known_routes():
    s = from_vrplib(shipped_instance("C1_10_1"), shipped_solution("C1_10_1"))
    assert (s.n_tasks, s.n_robots, s.capacity, s.release) == (1000, 100, 200, None)
    assert from_vrplib(shipped_instance("C1_10_1")).n_robots == 250  # VEHICLES


def test_shipped_data_is_package_data_with_its_licence():
    folder = shipped_instance(SHIPPED[0]).parent
    assert "mrta" in folder.parts and "shared" not in folder.parts
    for name in SHIPPED:
        assert shipped_instance(name).is_file() and shipped_solution(name).is_file()
    assert "MIT License" in (folder / "LICENSE").read_text()
    assert "PyVRP" in (folder / "README.md").read_text()
    with pytest.raises(ValueError, match="not shipped"):
        shipped_instance("X999")


# ---- bad files -----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("CAPACITY: 10\n", "", "CAPACITY: missing"),
        ("CAPACITY: 10\n", "CAPACITY: 2.5\n", "CAPACITY: 2.5 must be an integer"),
        ("CAPACITY: 10\n", "CAPACITY: 0\n", "CAPACITY: 0 must be an integer >= 1"),
        ("2 4\n", "2 0\n", "DEMAND_SECTION: client 1 .* has demand 0"),
        ("3 6\n", "3 1.5\n", "DEMAND_SECTION: client 2 .* has demand 1.5"),
        ("EUC_2D", "EXPLICIT", "EDGE_WEIGHT_TYPE: 'EXPLICIT' is not supported"),
        ("DIMENSION: 4", "DIMENSION: 5", "NODE_COORD_SECTION: has 4 nodes but DIMENSION"),
        ("1\n-1\n", "1\n2\n-1\n", r"DEPOT_SECTION: \[1, 2\] is not supported"),
        ("1\n-1\n", "2\n-1\n", r"DEPOT_SECTION: \[2\] is not supported"),
        ("3 0 200\n", "3 0 0\n", "TIME_WINDOW_SECTION: client 2 .* closes at 0"),
        ("3 50\n", "3 200\n", "RELEASE_TIME_SECTION: client 2 .* released at 200"),
        ("VEHICLES: 3\n", "", "VEHICLES: missing from the instance; give a solution"),
        ("VEHICLES: 3\n", "VEHICLES: -1\n", "VEHICLES: -1 must be an integer >= 1"),
        ("4 0\nDEPOT", "DEPOT", "RELEASE_TIME_SECTION: has 3 rows but there are 4 nodes"),
    ],
)
def test_a_bad_field_is_one_value_error_naming_it(tmp_path, old, new, field):
    with pytest.raises(ValueError, match=field):
        from_vrplib(write(tmp_path, edit(SMALL, old, new)))


def test_missing_sections_are_named(tmp_path):
    cut = SMALL[: SMALL.index("TIME_WINDOW_SECTION")] + SMALL[SMALL.index("RELEASE_TIME") :]
    with pytest.raises(ValueError, match="TIME_WINDOW_SECTION: missing"):
        from_vrplib(write(tmp_path, cut))
    cut = SMALL[: SMALL.index("DEMAND_SECTION")] + SMALL[SMALL.index("TIME_WINDOW") :]
    with pytest.raises(ValueError, match="DEMAND_SECTION: missing"):
        from_vrplib(write(tmp_path, cut))


def test_files_that_are_not_vrplib_are_refused(tmp_path):
    with pytest.raises(ValueError, match="no such instance file"):
        from_vrplib(tmp_path / "absent.vrp")
    with pytest.raises(ValueError, match="not a VRPLIB instance"):
        from_vrplib(write(tmp_path, "hello world\nthis is no instance\n"))
    with pytest.raises(ValueError, match="not a VRPLIB instance"):
        from_vrplib(write(tmp_path, ""))
    (tmp_path / "bin.vrp").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ValueError, match=r"bin\.vrp"):
        from_vrplib(tmp_path / "bin.vrp")


def test_bad_solutions_are_refused(tmp_path):
    vrp = write(tmp_path)
    sol = tmp_path / "tiny.sol"
    sol.write_text("Route #1: 1 2\nRoute #2: 9\nCost 3\n")
    with pytest.raises(ValueError, match=r"solution\[1\]: task 9 is not a task number 1..3"):
        from_vrplib(vrp, sol)
    sol.write_text("Cost 3\n")
    with pytest.raises(ValueError, match=r"no 'Route #k: \.\.\.' line"):
        from_vrplib(vrp, sol)
    sol.write_text("Route #1: 1 x\n")
    with pytest.raises(ValueError, match="not a VRPLIB solution"):
        from_vrplib(vrp, sol)
    plan = tmp_path / "plan.json"
    for bad, why in (
        ({"paths": []}, "routes: missing"),
        ([[1, True]], r"routes\[0\]: True is not a task number"),
        ([[1, -2]], "task -2 is not a task number"),
        ([3], r"routes\[0\]: 3 must be a list"),
        ("1 2", "must be a list of routes"),
    ):
        plan.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=why):
            read_routes(plan)
    plan.write_text(json.dumps({"routes": []}))
    with pytest.raises(ValueError, match="solution: has no routes"):
        from_vrplib(vrp, plan)
    with pytest.raises(ValueError, match="no such route file"):
        read_routes(tmp_path / "absent.sol")


# ---- the command line ----------------------------------------------------------------------------


def test_import_writes_the_scenario_and_its_plan(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["import", "vrplib", "R201R0.5", "--solution", "best", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "100 tasks, 8 robots (the 8 routes of R201R0.5.sol)" in printed
    assert "dropped (each only relaxes the instance): SERVICE_TIME" in printed
    scenario = Scenario.load(out / "R201R0.5.json")
    assert scenario == from_vrplib(shipped_instance("R201R0.5"), shipped_solution("R201R0.5"))
    assert read_routes(out / "R201R0.5.sol") == read_routes(shipped_solution("R201R0.5"))
    assert sorted(p.name for p in out.iterdir()) == ["R201R0.5.json", "R201R0.5.sol"]


def test_import_of_a_file_without_solution_uses_vehicles(tmp_path, capsys):
    vrp = write(tmp_path)
    assert main(["import", "vrplib", str(vrp), "--out", str(tmp_path / "o")]) == 0
    assert "3 robots (VEHICLES)" in capsys.readouterr().out
    assert Scenario.load(tmp_path / "o" / "tiny.json").n_robots == 3
    assert not (tmp_path / "o" / "tiny.sol").exists()


def test_import_errors_are_one_line(tmp_path, capsys):
    bad = write(tmp_path, edit(SMALL, "CAPACITY: 10\n", ""))
    assert main(["import", "vrplib", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mrta import: error: ") and "CAPACITY: missing" in err
    assert err.count("\n") == 1
    vrp = write(tmp_path)
    assert main(["import", "vrplib", str(vrp), "--solution", "best", "--out", str(tmp_path)]) == 2
    assert "no best-known solution" in capsys.readouterr().err


# ---- the time scale (alpha="deadline") -----------------------------------------------------------


def test_alpha_deadline_parses_from_the_command_line():
    reg = plugins.registry()
    assert reg.parse_options("incentive", "bigmrta", {"alpha": "deadline"}) == {"alpha": "deadline"}
    assert reg.parse_options("incentive", "bigmrta", {"alpha": "300"}) == {"alpha": 300.0}
    with pytest.raises(ValueError, match="option alpha='soon'"):
        reg.parse_options("incentive", "bigmrta", {"alpha": "soon"})
    with pytest.raises(ValueError, match="alpha"):
        Allocator("bigmrta", alpha="soon")


def test_alpha_deadline_is_the_scenarios_latest_deadline():
    s = generate_scenario(30, 4, seed=5, deadline=(1000.0, 3000.0))
    by_deadline = Allocator("bigmrta", alpha="deadline").run(s)
    fixed = Allocator("bigmrta", alpha=float(s.deadline.max())).run(s)
    assert by_deadline.decisions == fixed.decisions
    assert (
        Allocator("bigmrta").run(s).decisions == Allocator("bigmrta", alpha=550.0).run(s).decisions
    )


def test_alpha_deadline_reads_only_released_deadlines():
    s = generate_scenario(20, 3, seed=2, release_fraction=0.5, release_window=(100.0, 300.0))
    late = int(np.argmax(np.where(s.task_release > 0, s.task_release, -1)))
    data = s.to_dict()
    data["tasks"]["deadline"][late] = 5000.0  # a later deadline, unknown until its release
    changed = Scenario.from_dict(data)
    before = [Allocator("bigmrta", alpha="deadline").run(x).decisions for x in (s, changed)]
    t = s.task_release[late]
    assert [d for d in before[0] if d["time"] < t] == [d for d in before[1] if d["time"] < t]
    incentive = plugins.create("incentive", "bigmrta", alpha="deadline")
    problem = plugins.create("problem", "collective-transport")
    state = problem.reset(changed)
    for robot, has_choice in problem.decisions(state):
        incentive.weights(state)
        known = state.deadline[state.task_released]
        assert incentive.alpha == (known.max() if known.size else 550.0)
        problem.step(state, robot, Allocator("feasrnd").decide(state, robot) if has_choice else 0)
    assert math.isclose(incentive.alpha, 5000.0)
