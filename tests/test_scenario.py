"""Scenario: generator, file round trip and validation of every field."""

from __future__ import annotations

import dataclasses
import json
import os
import stat

import numpy as np
import pytest

from mrta import Scenario, generate_scenario
from mrta.interfaces import DEPOT, Policy
from mrta.scenario import load_scenarios, plan_completion_times
from mrta.simulate import run_episode


def _valid() -> dict:
    return generate_scenario(4, 2, seed=0).to_dict()


def test_generator_is_seeded_and_follows_the_distribution():
    a, b = generate_scenario(200, 6, seed=7), generate_scenario(200, 6, seed=7)
    assert a == b and a != generate_scenario(200, 6, seed=8)
    assert a.demand.min() >= 1 and a.demand.max() <= 10 and a.demand.dtype == np.int64
    assert (a.deadline >= 165).all() and (a.deadline <= 550).all()
    assert (a.task_xy >= 0).all() and (a.task_xy <= 1).all()
    assert (a.n_robots, a.capacity, a.range, a.speed) == (6, 6, 4.0, 0.01)


def test_generator_parameters():
    s = generate_scenario(
        10, 3, seed=1, capacity=2, range=1.5, speed=0.02, demand=(3, 3), deadline=(10, 20), area=5.0
    )
    assert (s.demand == 3).all() and s.capacity == 2 and s.range == 1.5 and s.speed == 0.02
    assert (s.deadline >= 10).all() and (s.deadline <= 20).all() and s.task_xy.max() > 1


def test_clustered_tasks_keep_the_plain_demand_deadlines_and_depot():
    plain = generate_scenario(300, 6, seed=4)
    a = generate_scenario(300, 6, seed=4, clusters=5, cluster_spread=0.02)
    assert a == generate_scenario(300, 6, seed=4, clusters=5, cluster_spread=0.02)
    assert np.array_equal(a.demand, plain.demand) and np.array_equal(a.deadline, plain.deadline)
    assert np.array_equal(a.depot, plain.depot) and not np.array_equal(a.task_xy, plain.task_xy)
    assert (a.task_xy >= 0).all() and (a.task_xy <= 1).all()

    def mean_nearest(xy: np.ndarray) -> float:
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        return float(d.min(axis=1).mean())

    # five tight clusters: neighbours far closer than uniform tasks' (about 0.029 km at 300)
    assert mean_nearest(a.task_xy) < 0.5 * mean_nearest(plain.task_xy)
    # tasks sit within a few spreads of one of only five centres: at most 5 big groups
    groups = np.unique(np.round(a.task_xy / 0.2), axis=0)
    assert len(groups) <= 20 < len(np.unique(np.round(plain.task_xy / 0.2), axis=0))
    # the fleet variants are drawn from streams of their own: clusters do not move them
    mixed = generate_scenario(30, 6, seed=4, speed=(0.005, 0.015))
    both = generate_scenario(30, 6, seed=4, speed=(0.005, 0.015), clusters=3)
    assert np.array_equal(mixed.speed, both.speed)
    with pytest.raises(ValueError, match="clusters"):
        generate_scenario(5, 1, clusters=-1)
    with pytest.raises(ValueError, match="cluster_spread"):
        generate_scenario(5, 1, clusters=2, cluster_spread=0.0)


def _neighbour_deadline_correlation(s) -> float:
    """Correlation of each task's deadline with its nearest neighbour's."""
    d = np.linalg.norm(s.task_xy[:, None] - s.task_xy[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return float(np.corrcoef(s.deadline, s.deadline[d.argmin(axis=1)])[0, 1])


def test_cluster_deadline_windows_give_neighbours_alike_deadlines():
    layout = generate_scenario(300, 6, seed=4, clusters=10, cluster_spread=0.02)
    a = generate_scenario(
        300, 6, seed=4, clusters=10, cluster_spread=0.02, cluster_deadline_width=0.2
    )
    assert a == generate_scenario(
        300, 6, seed=4, clusters=10, cluster_spread=0.02, cluster_deadline_width=0.2
    )
    # the layout, demand and depot are the clustered scenario's; only the deadlines move
    assert np.array_equal(a.task_xy, layout.task_xy) and np.array_equal(a.demand, layout.demand)
    assert not np.array_equal(a.deadline, layout.deadline)
    assert (a.deadline >= 165.0).all() and (a.deadline <= 550.0).all()
    assert _neighbour_deadline_correlation(layout) < 0.3 < 0.6 < _neighbour_deadline_correlation(a)
    # a width of 1 is the plain deadline draw, bit for bit
    assert generate_scenario(300, 6, seed=4, clusters=10, cluster_deadline_width=1.0) == (
        generate_scenario(300, 6, seed=4, clusters=10)
    )
    # releases are drawn from the moved deadlines: each still before its task's deadline
    dyn = generate_scenario(
        200, 6, seed=2, clusters=8, cluster_deadline_width=0.1, release_fraction=1.0
    )
    assert (dyn.release < dyn.deadline).all()
    for bad in (0.0, 1.5):
        with pytest.raises(ValueError, match="cluster_deadline_width"):
            generate_scenario(5, 1, clusters=2, cluster_deadline_width=bad)
    with pytest.raises(ValueError, match="needs clusters"):
        generate_scenario(5, 1, cluster_deadline_width=0.5)


class _Nearest(Policy):
    """The nearest feasible task (ties: the lowest), else the depot: the plan's greedy rule."""

    def reset(self, scenario, rng) -> None:
        pass

    def decide(self, state, robot) -> int:
        tasks = state.feasible[robot].nonzero()[0]
        if not tasks.size:
            return DEPOT
        node = state.robot_node[robot]
        return int(tasks[np.argmin(state.dist[node, tasks + 1])]) + 1


def test_route_deadlines_follow_a_plan_the_fleet_can_play():
    kw = dict(capacity=(20, 40), demand=(3, 12), speed=0.007, clusters=12, cluster_spread=0.03)
    plain = generate_scenario(120, 8, seed=3, **kw)
    a = generate_scenario(120, 8, seed=3, route_slack=(1.0, 60.0), **kw)
    assert a == generate_scenario(120, 8, seed=3, route_slack=(1.0, 60.0), **kw)
    # layout, demand, depot and fleet are the scenario's without the option: only deadlines move
    for field in ("task_xy", "demand", "depot", "capacity"):
        assert np.array_equal(getattr(a, field), getattr(plain, field)), field
    done = plan_completion_times(a.depot, a.task_xy, a.demand, 8, a.capacity, a.range, a.speed)
    assert np.isfinite(done).all() and (done > 0).all()
    slack = a.deadline - done
    assert (slack >= 1.0).all() and (slack <= 60.0).all()
    # the greedy plan itself completes every task under the rules, with a second of slack
    assert run_episode(a, _Nearest(), seed=0).completion_rate == 1.0
    # neighbours are served one after another: alike deadlines (the plain draw: none)
    assert _neighbour_deadline_correlation(a) > 0.6 > 0.3 > _neighbour_deadline_correlation(plain)
    # a task no robot can reach and get home from keeps its plain deadline
    short = generate_scenario(60, 3, seed=1, range=0.8, route_slack=(0.0, 10.0))
    base = generate_scenario(60, 3, seed=1, range=0.8)
    far = 2 * np.linalg.norm(short.task_xy - short.depot, axis=1) > 0.8
    assert far.any() and np.array_equal(short.deadline[far], base.deadline[far])
    assert not np.array_equal(short.deadline[~far], base.deadline[~far])
    with pytest.raises(ValueError, match="route_slack"):
        generate_scenario(5, 1, route_slack=(10.0, 5.0))


def test_the_plan_splits_a_task_larger_than_a_payload():
    # one task of demand 10, robots of capacity 4: three deliveries, two robots, two trips
    done = plan_completion_times(
        np.zeros(2), np.array([[0.3, 0.4]]), np.array([10]), 2, 4, 4.0, 0.01
    )
    # robots 0 and 1 arrive at 50 s (4 + 4 units), robot 0 is back at the depot at 100 s and
    # delivers the last 2 units at 150 s
    assert done == pytest.approx([150.0])
    # out of range: never
    assert (
        plan_completion_times(np.zeros(2), np.array([[3.0, 4.0]]), np.array([1]), 1, 6, 4.0, 0.01)[
            0
        ]
        == np.inf
    )


def _played_plan(scenario):
    """plan_completion_times' greedy plan played through the Problem itself (deadlines that
    never bind), completion times read off the trace."""
    from mrta.problems.collective_transport import CollectiveTransport
    from mrta.scenario import MAX_MAGNITUDE

    free = dataclasses.replace(scenario, deadline=np.full(scenario.n_tasks, MAX_MAGNITUDE))
    problem = CollectiveTransport()
    state = problem.reset(free)
    done = np.full(scenario.n_tasks, np.inf)
    while (robot := problem.next_robot(state)) is not None:
        action = _Nearest().decide(state, robot)
        record, _ = problem.step(state, robot, action)
        if action != DEPOT and state.task_unreserved[action - 1] == 0:
            done[action - 1] = record["arrival"]
    return done


@pytest.mark.parametrize(
    "kw",
    [
        dict(
            n_tasks=100,
            n_robots=10,
            area=500.0,
            speed=1.0,
            capacity=200,
            range=3500.0,
            demand=(10, 26),
            clusters=10,
            cluster_spread=8.0,
        ),
        dict(
            n_tasks=120,
            n_robots=8,
            capacity=(20, 40),
            demand=(3, 12),
            speed=0.007,
            clusters=12,
            cluster_spread=0.03,
        ),
        dict(n_tasks=60, n_robots=3, range=0.8),
        dict(n_tasks=50, n_robots=6, capacity=(3, 9), range=(2.0, 6.0), speed=(0.005, 0.015)),
    ],
)
def test_the_plan_is_the_rules_own_bit_for_bit(kw):
    # plan_completion_times sits in the data layer, below the rules (docs/design.md, "Layers"),
    # so it restates them; played through the Problem, the same plan gives the same floats
    for seed in range(6):
        a = generate_scenario(seed=seed, **kw)
        done = plan_completion_times(
            a.depot, a.task_xy, a.demand, a.n_robots, a.capacity, a.range, a.speed
        )
        assert np.array_equal(done, _played_plan(a)), seed


def test_file_round_trip(tmp_path):
    s = generate_scenario(30, 5, seed=3)
    path = s.save(tmp_path / "s.json")
    assert Scenario.load(path) == s
    data = json.loads(path.read_text())
    assert data["format"] == "mrta-scenario/1"
    assert set(data["tasks"]) == {"x", "y", "demand", "deadline"}
    assert set(data["robots"]) == {"count", "capacity", "range", "speed"}
    assert load_scenarios(tmp_path) == [s]


def test_distances_are_euclidean_in_node_order():
    s = generate_scenario(5, 1, seed=0)
    d = s.distances()
    assert d.shape == (6, 6) and np.allclose(d, d.T) and np.allclose(np.diag(d), 0)
    assert np.isclose(d[0, 3], np.linalg.norm(s.depot - s.task_xy[2]))


def _set(data: dict, path: str, value) -> dict:
    *head, last = path.split(".")
    node = data
    for key in head:
        node = node[key]
    node[last] = value
    return data


BAD = [
    ("tasks.x", [float("nan"), 0.1, 0.2, 0.3], r"tasks\.x\[0\]: nan must be finite"),
    ("tasks.y", [0.1, float("inf"), 0.2, 0.3], r"tasks\.y\[1\]: inf must be finite"),
    ("depot", [0.5, float("nan")], r"depot\[1\]: nan must be finite"),
    ("tasks.demand", [1, -2, 3, 4], r"tasks\.demand\[1\]: -2.* must be > 0"),
    ("tasks.demand", [1, 2.5, 3, 4], r"tasks\.demand\[1\]: 2\.5 .*must be an integer"),
    ("tasks.deadline", [100, 0, 3, 4], r"tasks\.deadline\[1\]: 0 .*must be > 0"),
    ("tasks.deadline", [100, -5.0, 3, 4], r"tasks\.deadline\[1\]: -5\.0 .*must be > 0"),
    ("robots.count", 0, r"robots\.count: 0 must be > 0"),
    ("robots.count", 2.5, r"robots\.count: 2\.5 must be an integer"),
    ("robots.capacity", -1, r"robots\.capacity: -1 must be > 0"),
    ("robots.range", "far", r"robots\.range: 'far' must be a number"),
    ("robots.speed", True, r"robots\.speed: True must be a number"),
    ("tasks.demand", [1, 2, 3], r"tasks\.demand: has 3 values but tasks\.x has 4"),
    ("tasks.y", [0.1, 0.2], r"tasks\.y: has 2 values but tasks\.x has 4"),
    ("format", "mrta-scenario/3", r"format: 'mrta-scenario/3' is not supported"),
    ("tasks.x", "abc", r"tasks\.x: 'abc' must be a list of numbers"),
    ("tasks.x", [], r"tasks\.y: has 4 values but tasks\.x has 0"),
    ("depot", [1, 2, 3], r"depot: \[1, 2, 3\] must be \[x, y\]"),
    ("tasks.x", [1e300, 0, 0, 0], r"tasks\.x\[0\]: 1e\+300 is out of range"),
]


@pytest.mark.parametrize("path,value,message", BAD, ids=[f"{b[0]}={b[1]!r}"[:40] for b in BAD])
def test_bad_fields_name_the_field_and_value(path, value, message):
    with pytest.raises(ValueError, match=message):
        Scenario.from_dict(_set(_valid(), path, value))


@pytest.mark.parametrize(
    "text,message",
    [
        ("{not json", "malformed JSON"),
        ("[1, 2]", "scenario: 'list' must be a JSON object"),
        ('{"format": "mrta-scenario/1"}', "depot: missing"),
        (
            '{"format": "mrta-scenario/1", "depot": [0, 0], "tasks": {}, "robots": {}}',
            "tasks.x: missing",
        ),
        ("", "malformed JSON"),
        ('{"format": NaN}', "NaN is not valid JSON"),
        ("[" * 100000 + "]" * 100000, "nested too deeply|malformed"),
    ],
)
def test_bad_files_are_clean_value_errors(tmp_path, text, message):
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        Scenario.load(path)
    assert str(path) in str(info.value)


def test_missing_file_and_binary_file(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        Scenario.load(tmp_path / "nope.json")
    (tmp_path / "bin.json").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ValueError, match="not UTF-8"):
        Scenario.load(tmp_path / "bin.json")


def test_generator_refuses_bad_arguments():
    with pytest.raises(ValueError, match="n_robots: 0 must be > 0"):
        generate_scenario(5, 0)
    with pytest.raises(ValueError, match="demand bounds"):
        generate_scenario(5, 1, demand=(5, 2))
    with pytest.raises(ValueError, match="deadline bounds"):
        generate_scenario(5, 1, deadline=(float("nan"), 2))


def test_arrays_are_read_only():
    s = generate_scenario(5, 1, seed=0)
    with pytest.raises(ValueError):
        s.demand[0] = 3


def test_a_key_given_twice_is_refused(tmp_path):
    text = json.dumps(_valid())
    path = tmp_path / "dup.json"
    # JSON parsers keep the last of two "deadline" lists silently: mrta refuses the file.
    path.write_text(text.replace('"deadline": [', '"deadline": [1, 1, 1, 1], "deadline": [', 1))
    with pytest.raises(ValueError, match=r"dup\.json: duplicate key 'deadline'"):
        Scenario.load(path)


def test_special_files_are_refused_in_a_scenario_folder(tmp_path):
    generate_scenario(4, 2, seed=0).save(tmp_path / "a.json")
    (tmp_path / "b.json").mkdir()
    with pytest.raises(ValueError, match=r"b\.json: is a directory, not a regular file"):
        load_scenarios(tmp_path)
    (tmp_path / "b.json").rmdir()
    try:  # a device node like /dev/null, made here (never the real /dev)
        os.mknod(tmp_path / "c.json", stat.S_IFCHR | 0o666, os.makedev(1, 3))
    except (AttributeError, OSError) as exc:
        pytest.skip(f"cannot make a device node here ({exc})")
    with pytest.raises(ValueError, match=r"c\.json: is a character device, not a regular file"):
        load_scenarios(tmp_path)


def test_a_symlinked_scenario_is_read_and_written_through(tmp_path):
    real = generate_scenario(4, 2, seed=1).save(tmp_path / "real.json")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    assert Scenario.load(link) == Scenario.load(real)
    other = generate_scenario(5, 2, seed=2)
    other.save(link)
    assert link.is_symlink() and Scenario.load(real) == other


@pytest.mark.parametrize("path", ["tasks.y", "robots.range"])
def test_an_integer_beyond_the_float_range_is_a_clean_error(path):
    data = _valid()
    where, key = path.split(".")
    if where == "tasks":
        data[where][key][0] = 10**400
    else:
        data[where][key] = 10**400
    with pytest.raises(ValueError, match="is out of range"):
        Scenario.from_dict(data)
