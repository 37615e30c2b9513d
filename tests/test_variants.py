"""The variants of docs/problem.md, section 3: mixed fleets, releases, failures (format 2)."""

from __future__ import annotations

import hashlib
import json
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta import DEPOT, Allocator, CollectiveTransport, Scenario, generate_scenario, run_episode

ALL = dict(
    capacity=(3, 9),
    range=(2.0, 5.0),
    speed=(0.005, 0.02),
    release_fraction=0.5,
    release_window=(0.0, 300.0),
    failure_fraction=0.5,
    failure_window=(50.0, 400.0),
)


def _scenario(n_t=4, n_r=2, **variants):
    """A hand-made scenario: tasks on a line from the depot at (0, 0)."""
    base = dict(
        depot=[0.0, 0.0],
        task_xy=[[0.1 * (i + 1), 0.0] for i in range(n_t)],
        demand=[2] * n_t,
        deadline=[500.0] * n_t,
        n_robots=n_r,
        capacity=6,
        range=4.0,
        speed=0.01,
    )
    base.update(variants)
    return Scenario(**base)


# ---- the file format -------------------------------------------------------------------------
def test_the_plain_generator_and_writer_do_not_change_by_one_bit():
    """Digests of generate_scenario(...).to_dict() taken before the variants existed."""
    before = {
        (50, 6, 0): "3e2b673cdf3257c5d6a8faa5977e9bac8fb857347eafa12969b049af024ca9a4",
        (100, 24, 7): "0f25f4c0d49876187dea95f62d8265569b21a2a6172617fea1a6430ee6f83f66",
        (10, 2, 123): "ecdff19ae75353a470bfabfc1d014abde69f3e9d8b9a2ac8f87ab260c4fd6c89",
    }
    for (n_t, n_r, seed), digest in before.items():
        data = generate_scenario(n_t, n_r, seed=seed).to_dict()
        assert data["format"] == "mrta-scenario/1"
        assert hashlib.sha256(json.dumps(data).encode()).hexdigest() == digest


def test_a_variant_scenario_has_the_plain_ones_depot_and_tasks():
    plain = generate_scenario(40, 8, seed=5)
    for key, value in ALL.items():
        if key.endswith("window"):
            continue
        variant = generate_scenario(40, 8, seed=5, **{key: value})
        assert np.array_equal(variant.depot, plain.depot)
        assert np.array_equal(variant.task_xy, plain.task_xy)
        assert np.array_equal(variant.demand, plain.demand)
        assert np.array_equal(variant.deadline, plain.deadline)
        assert variant.variant_fields and variant != plain
    both = generate_scenario(40, 8, seed=5, **ALL)
    assert set(both.variant_fields) == {
        "robots.capacity",
        "robots.range",
        "robots.speed",
        "tasks.release",
        "robots.failure",
    }
    assert both == generate_scenario(40, 8, seed=5, **ALL)  # seeded
    assert (both.task_release < both.deadline).all() and (both.task_release >= 0).all()
    assert (both.task_release > 0).any() and np.isfinite(both.robot_failure).any()
    assert both.robot_capacity.min() >= 3 and both.robot_capacity.max() <= 9


def test_format_2_round_trips_and_nulls_mean_never(tmp_path):
    scenario = generate_scenario(30, 6, seed=2, **ALL)
    path = scenario.save(tmp_path / "v.json")
    data = json.loads(path.read_text())
    assert data["format"] == "mrta-scenario/2"
    assert isinstance(data["robots"]["capacity"], list) and len(data["tasks"]["release"]) == 30
    assert None in data["robots"]["failure"] or all(data["robots"]["failure"])
    back = Scenario.load(path)
    assert back == scenario and back.variant_fields == scenario.variant_fields
    one = _scenario(release=[0.0, 10.0, 0.0, 0.0])
    assert one.to_dict()["format"] == "mrta-scenario/2"
    assert set(one.to_dict()["robots"]) == {"count", "capacity", "range", "speed"}


def _v2(**changes):
    data = _scenario(release=[0.0, 10.0, 0.0, 0.0], failure=[None, 100.0]).to_dict()
    for path, value in changes.items():
        where, key = path.split(".")
        data[where][key] = value
    return data


BAD = [
    ({"robots.capacity": [6, 6, 6]}, r"robots\.capacity: has 3 values but robots\.count is 2"),
    ({"robots.range": [4.0, -1.0]}, r"robots\.range\[1\]: -1\.0 range \(km\) must be > 0"),
    ({"robots.speed": [0.01, "fast"]}, r"robots\.speed\[1\]: 'fast' must be a number"),
    ({"tasks.release": [0.0, 10.0]}, r"tasks\.release: has 2 values but tasks\.x has 4"),
    ({"tasks.release": [0, 500.0, 0, 0]}, r"tasks\.release\[1\]: 500\.0 must be >= 0 and <"),
    ({"tasks.release": [0, -1.0, 0, 0]}, r"tasks\.release\[1\]: -1\.0 must be >= 0"),
    ({"tasks.release": None}, r"tasks\.release: must be a list"),
    ({"robots.failure": [0.0, None]}, r"robots\.failure\[0\]: 0\.0 must be > 0"),
    ({"robots.failure": [None]}, r"robots\.failure: has 1 values but robots\.count is 2"),
    ({"robots.failure": 5.0}, r"robots\.failure: 5\.0 must be a list"),
]


@pytest.mark.parametrize("changes,message", BAD, ids=[str(b[0])[:40] for b in BAD])
def test_bad_variant_fields_name_the_field(changes, message):
    with pytest.raises(ValueError, match=message):
        Scenario.from_dict(_v2(**changes))


def test_format_1_refuses_variant_fields():
    data = _scenario().to_dict()
    data["robots"]["capacity"] = [6, 6]
    with pytest.raises(ValueError, match="must be one number in 'mrta-scenario/1'"):
        Scenario.from_dict(data)
    data = _scenario().to_dict()
    data["tasks"]["release"] = [0, 0, 0, 0]
    with pytest.raises(ValueError, match=r"tasks\.release: is a field of 'mrta-scenario/2'"):
        Scenario.from_dict(data)


@pytest.mark.parametrize(
    "kwargs,message",
    [
        ({"capacity": (5, 2)}, "low <= high"),
        ({"speed": (0.01, 0.02, 0.03)}, "one number or"),
        ({"release_fraction": 1.5}, r"release_fraction: 1\.5 must be in \[0, 1\]"),
        ({"failure_window": (-5, 10)}, "failure_window"),
    ],
)
def test_generator_refuses_bad_variant_options(kwargs, message):
    with pytest.raises(ValueError, match=message):
        generate_scenario(10, 2, seed=0, **kwargs)


# ---- the rules ---------------------------------------------------------------------------------
def test_each_robot_moves_at_its_own_speed_and_reloads_its_own_capacity():
    scenario = _scenario(n_r=2, speed=[0.01, 0.02], capacity=[6, 2])
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    assert np.isclose(state.arrival[0, 0], 10.0) and np.isclose(state.arrival[1, 0], 5.0)
    assert list(state.robot_payload) == [6, 2]
    robot = problem.next_robot(state)
    record, _ = problem.step(state, robot, 1)
    assert record["delivered"] == 2 and np.isclose(record["arrival"], 10.0)
    robot = problem.next_robot(state)  # robot 1 at t = 0
    record, _ = problem.step(state, robot, 2)
    assert record["delivered"] == 2 and np.isclose(record["arrival"], 10.0)  # 0.2 km at 0.02
    assert state.robot_payload[1] == 0


def test_an_unreleased_task_is_invisible_then_appears():
    scenario = _scenario(n_r=1, release=[0.0, 0.0, 0.0, 50.0])
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    assert not state.task_released[3] and not state.feasible[:, 3].any()
    assert np.isinf(state.arrival[:, 3]).all() and np.isinf(state.range_margin[:, 3]).all()
    robot = problem.next_robot(state)
    problem.step(state, robot, 1)  # arrives at t = 10
    assert problem.next_robot(state) == 0 and state.time == 10.0
    assert not state.feasible[0, 3]
    problem.step(state, 0, 2)  # 0.1 km further: arrives at t = 20
    problem.next_robot(state)
    problem.step(state, 0, 3)  # arrives at t = 30
    problem.next_robot(state)
    problem.step(state, 0, DEPOT)  # home at t = 60: the release at 50 has come
    assert problem.next_robot(state) == 0 and np.isclose(state.time, 60.0)
    assert state.task_released[3] and state.feasible[0, 3]


def test_a_robot_with_nothing_feasible_waits_for_the_next_release_instead_of_retiring():
    scenario = _scenario(n_t=2, n_r=1, release=[0.0, 200.0], demand=[6, 6])
    episode = run_episode(scenario, Allocator("bigmrta"))
    actions = [(d["time"], d["action"], d["arrival"]) for d in episode.decisions]
    assert actions[0][:2] == (0.0, 1)  # serves task 1
    forced = [a for a in actions if a[1] == DEPOT and a[0] > 0]
    assert any(np.isclose(a[2], 200.0) for a in forced)  # a forced wait until the release
    assert episode.completed == [1, 2] and episode.completion_rate == 1.0


def test_the_waking_example_of_the_rules():
    """Waits at the depot at t = 100; the next other decision is at 140; a release at 120:
    it decides again at 120 (docs/problem.md, section 3)."""
    # Robot 1 goes to a task 0.7 km away at t = 70 -> arrives at 140. Robot 0 waits at 100.
    scenario = Scenario(
        depot=[0.0, 0.0],
        task_xy=[[0.5, 0.0], [0.7, 0.0], [0.3, 0.0]],
        demand=[6, 12, 1],
        deadline=[500.0, 500.0, 500.0],
        n_robots=2,
        release=[0.0, 0.0, 120.0],
    )
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    problem.next_robot(state)
    problem.step(state, 0, 1)  # robot 0 at task 1 (0.5 km) at t = 50, then home at t = 100
    problem.next_robot(state)
    problem.step(state, 1, DEPOT)  # robot 1 waits: wakes at robot 0's arrival, t = 50
    assert problem.next_robot(state) == 0 and state.time == 50.0
    problem.step(state, 0, DEPOT)  # home at 100
    assert problem.next_robot(state) == 1 and state.time == 50.0
    problem.step(state, 1, DEPOT)  # waits for robot 0 at 100
    assert problem.next_robot(state) == 0 and state.time == 100.0
    problem.step(state, 0, 2)  # robot 0 to task 2 (0.7 km): arrives at 170
    assert problem.next_robot(state) == 1 and state.time == 100.0
    assert state.feasible[1, 1]  # robot 1 could go: it chooses to wait
    record, _ = problem.step(state, 1, DEPOT)  # the next other decision is at 170
    assert record["arrival"] == 120.0  # the release comes first
    assert state.robot_next_time[1] == 170.0  # what the state shows: only what is known
    assert problem.next_robot(state) == 1 and state.time == 120.0
    assert state.robot_next_time[1] == 120.0 and state.feasible[1, 2]


def test_a_failure_returns_an_unlanded_delivery_and_the_robot_stops():
    scenario = _scenario(n_t=1, n_r=2, demand=[6], failure=[5.0, None])
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    problem.next_robot(state)
    _, reward = problem.step(state, 0, 1)  # robot 0 takes all 6: arrives at 10 > 5
    assert reward == 1.0 and state.task_unreserved[0] == 0
    assert problem.next_robot(state) == 1  # robot 1 at t = 0: nothing left
    problem.step(state, 1, DEPOT)  # waits: the next event is the failure at 5
    assert problem.next_robot(state) == 1 and state.time == 5.0
    assert state.robot_failed[0] and state.task_unreserved[0] == 6 and state.feasible[1, 0]
    assert problem.collect_reward(state) == -1.0 and problem.collect_reward(state) == 0.0
    problem.step(state, 1, 1)
    assert state.robot_next_time[0] != np.inf
    episode = Allocator("bigmrta").run(scenario)
    assert all(d["robot"] == 1 for d in episode.decisions if d["time"] >= 5.0)
    assert episode.completion_rate == 1.0 and episode.total_reward == 1.0


def test_an_arrival_at_exactly_the_failure_time_lands():
    scenario = _scenario(n_t=1, n_r=1, demand=[6], failure=[10.0])
    episode = Allocator("bigmrta").run(scenario)
    assert episode.completed == [1]  # arrives at 0.1 km / 0.01 km/s = 10 s = phi
    assert [d["robot"] for d in episode.decisions] == [0]  # no decision at t >= phi


# ---- every allocator, every variant --------------------------------------------------------
ALLOCATORS = [
    "bigmrta",
    "feasrnd",
    "capam",
    "capam-matched",
    "bigcam",
    "bigcam-nearest",
    "rollout",
]


def _allocator(name):
    if name in ("capam", "capam-matched", "bigcam", "bigcam-nearest"):
        pytest.importorskip("torch")
    return Allocator(name)


@pytest.mark.parametrize("name", ALLOCATORS)
def test_every_allocator_plays_every_variant_and_its_return_is_its_completion(name):
    allocator = _allocator(name)
    for seed, variants in enumerate(
        [
            {"capacity": (2, 9), "speed": (0.005, 0.02), "range": (1.0, 5.0)},
            {"release_fraction": 0.6},
            {"failure_fraction": 0.7, "failure_window": (20.0, 200.0)},
            ALL,
        ]
    ):
        scenario = generate_scenario(30, 5, seed=seed, **variants)
        episode = allocator.run(scenario, seed=seed)
        assert np.isclose(episode.total_reward, episode.completion_rate)
        assert all(d["robot"] < 5 for d in episode.decisions)
        failure = scenario.robot_failure
        for d in episode.decisions:
            assert d["time"] < failure[d["robot"]]  # no decision at or after a failure
            if d["action"] != DEPOT:
                assert d["time"] >= scenario.task_release[d["action"] - 1]  # released


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    release=st.sampled_from([0.0, 0.5, 1.0]),
    failure=st.sampled_from([0.0, 0.5, 1.0]),
    mixed=st.booleans(),
)
def test_hypothesis_variant_episodes_keep_the_rules(seed, release, failure, mixed):
    fleet = {"capacity": (1, 8), "speed": (0.004, 0.03), "range": (0.5, 4.0)} if mixed else {}
    scenario = generate_scenario(
        12, 3, seed=seed, release_fraction=release, failure_fraction=failure, **fleet
    )
    for allocator in (Allocator("bigmrta"), Allocator("feasrnd")):
        episode = allocator.run(scenario, seed=seed)
        assert np.isclose(episode.total_reward, episode.completion_rate)
        delivered = np.zeros(12)
        for d in episode.decisions:
            assert d["time"] < scenario.robot_failure[d["robot"]]
            if d["action"]:
                assert d["delivered"] <= scenario.robot_capacity[d["robot"]]
                if d["arrival"] <= scenario.robot_failure[d["robot"]]:
                    delivered[d["action"] - 1] += d["delivered"]
        completed = delivered >= scenario.demand
        assert sorted(episode.completed) == sorted(np.flatnonzero(completed) + 1)


# ---- no peeking -------------------------------------------------------------------------------
def _prefix(episode, before):
    return [d for d in episode.decisions if d["time"] < before]


@pytest.mark.parametrize("name", ALLOCATORS)
def test_no_allocator_peeks_at_an_unreleased_task(name):
    allocator = _allocator(name)
    for seed in range(3):
        scenario = generate_scenario(25, 4, seed=seed, release_fraction=0.5)
        release = scenario.task_release
        task = int(np.argmax(release))  # the last task released
        rho = float(release[task])
        data = scenario.to_dict()
        changed = json.loads(json.dumps(data))
        changed["tasks"]["x"][task] = 1.0 - changed["tasks"]["x"][task]
        changed["tasks"]["y"][task] = 0.5 * changed["tasks"]["y"][task]
        changed["tasks"]["demand"][task] = 11 - changed["tasks"]["demand"][task]
        changed["tasks"]["deadline"][task] = rho + 0.5 * (changed["tasks"]["deadline"][task] - rho)
        other = Scenario.from_dict(changed)
        first = allocator.run(scenario, seed=seed)
        second = allocator.run(other, seed=seed)
        assert _prefix(first, rho) == _prefix(second, rho) and _prefix(first, rho)


@pytest.mark.parametrize("name", ALLOCATORS)
def test_no_allocator_peeks_at_a_future_failure(name):
    allocator = _allocator(name)
    for seed in range(3):
        scenario = generate_scenario(25, 4, seed=seed, failure_fraction=1.0)
        data = scenario.to_dict()
        changed = json.loads(json.dumps(data))
        failure = np.array(data["robots"]["failure"], dtype=float)
        moved = failure * 1.5  # every failure later: decisions before the first stay
        changed["robots"]["failure"] = moved.tolist()
        first = allocator.run(scenario, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            second = allocator.run(Scenario.from_dict(changed), seed=seed)
        before = float(failure.min())
        assert _prefix(first, before) == _prefix(second, before) and _prefix(first, before)


# ---- the command line ------------------------------------------------------------------------
def test_generate_and_run_every_allocator_on_all_variants_from_the_cli(tmp_path):
    import subprocess
    import sys

    cli = [sys.executable, "-m", "mrta.cli"]
    out = tmp_path / "v"
    args = [
        *("generate", "--tasks", "20", "--robots", "4", "--seed", "3", "--count", "2"),
        *("--capacity", "3", "8", "--range", "2", "5", "--speed", "0.005", "0.02"),
        *("--release-fraction", "0.5", "--release-window", "0", "200"),
        *("--failure-fraction", "0.5", "--failure-window", "30", "300"),
        *("--out", str(out)),
    ]
    done = subprocess.run([*cli, *args], capture_output=True, text=True, check=False)
    assert done.returncode == 0, done.stderr
    files = sorted(out.glob("*.json"))
    assert len(files) == 2
    scenario = Scenario.load(files[0])
    assert set(scenario.variant_fields) == {
        "robots.capacity",
        "robots.range",
        "robots.speed",
        "tasks.release",
        "robots.failure",
    }
    assert scenario == generate_scenario(
        20,
        4,
        seed=3,
        **{
            **ALL,
            "release_window": (0, 200),
            "failure_window": (30, 300),
            "capacity": (3, 8),
            "range": (2, 5),
        },
    )
    for name in ALLOCATORS:
        run = [*cli, "run", "--allocator", name, "--scenario", str(files[0]), "--json"]
        done = subprocess.run(run, capture_output=True, text=True, check=False)
        assert done.returncode == 0, (name, done.stderr)
        assert 0.0 <= json.loads(done.stdout)["completion_rate"] <= 1.0
    bad = subprocess.run(
        [*cli, "generate", "--capacity", "1", "2", "3", "--out", str(tmp_path / "b")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert (
        bad.returncode == 2 and "--capacity: give one value (the fleet) or LOW HIGH" in bad.stderr
    )
