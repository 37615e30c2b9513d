"""The rollout planner (mrta_plugins.rollout): never worse than its base on plain scenarios,
online on variant ones, and its options, candidates and worker processes."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mrta import DEPOT, Allocator, CollectiveTransport, Policy, Scenario, generate_scenario, plugins
from mrta.testing import check_policy, check_trace
from mrta_plugins.rollout import RolloutPolicy
from mrta_plugins.rollout import planner as planner_module


def _tasks(episode):
    return len(episode.completed)


def _states_along(scenario, allocator, seed=0):
    """Yield (state, robot) at every decision with a choice of ``allocator``'s own episode."""
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    allocator.reset(scenario, np.random.default_rng(seed))
    for robot, has_choice in problem.decisions(state):
        if has_choice:
            yield state, robot
            action = allocator.decide(state, robot)
        else:
            action = DEPOT
        problem.step(state, robot, action)


# ---- the guarantee ---------------------------------------------------------------------------
@settings(max_examples=25, deadline=None)
@given(n_tasks=st.integers(8, 20), n_robots=st.integers(2, 4), seed=st.integers(0, 100_000))
def test_rollout_is_never_worse_than_bigmrta(n_tasks, n_robots, seed):
    scenario = generate_scenario(n_tasks, n_robots, seed=seed)
    base = Allocator("bigmrta").run(scenario)
    episode = Allocator("rollout", base="bigmrta", k=3).run(scenario)
    assert _tasks(episode) >= _tasks(base)


@settings(max_examples=15, deadline=None)
@given(n_tasks=st.integers(8, 16), n_robots=st.integers(2, 4), seed=st.integers(0, 100_000))
def test_fortified_rollout_is_never_worse_than_a_random_base_with_the_same_seed(
    n_tasks, n_robots, seed
):
    """Feas-Rnd is not memoryless (its generator advances): the incumbent carries the proof."""
    scenario = generate_scenario(n_tasks, n_robots, seed=seed)
    base = Allocator("feasrnd", seed=seed).run(scenario)
    episode = Allocator("rollout", base="feasrnd", k=2, seed=seed).run(scenario)
    assert _tasks(episode) >= _tasks(base)


def test_a_larger_case_gains_and_its_trace_obeys_the_rules():
    scenario = generate_scenario(50, 6, seed=0)
    base = Allocator("bigmrta").run(scenario)
    episode = Allocator("rollout", base="bigmrta", k=5).run(scenario)
    assert _tasks(episode) > _tasks(base)  # 34 -> 37 tasks when this was written
    assert check_trace(episode) == []
    assert {p["name"] for p in episode.plugins} >= {"rollout", "collective-transport"}


def test_the_base_own_continuation_reproduces_the_base_episode_at_every_decision():
    """The premise of the proof: from any state of BiG-MRTA's own episode, the freshly reset
    base played from a copy completes exactly what the episode completes, whether it decides
    itself or is handed its own choice; and playing never changes the real state."""
    scenario = generate_scenario(20, 3, seed=4)
    done = _tasks(Allocator("bigmrta").run(scenario))
    policy = RolloutPolicy(base="bigmrta")
    policy.reset(scenario, np.random.default_rng(0))
    seen = 0
    for state, robot in _states_along(scenario, Allocator("bigmrta")):
        before = (state.version, state.time, state.task_unreserved.copy(), state.feasible.copy())
        own, candidates = policy.candidates(state, robot)
        assert candidates[0] == own and DEPOT in candidates
        assert policy.continuation(state, robot) == done
        assert policy.continuation(state, robot, own) == done
        after = (state.version, state.time, state.task_unreserved, state.feasible)
        assert before[:2] == after[:2]
        assert np.array_equal(before[2], after[2]) and np.array_equal(before[3], after[3])
        seen += 1
    assert seen > 10


def test_a_random_base_replays_its_own_episode_from_the_first_decision():
    scenario = generate_scenario(15, 3, seed=8)
    for seed in range(4):
        done = _tasks(Allocator("feasrnd", seed=seed).run(scenario))
        policy = RolloutPolicy(base="feasrnd")
        policy.reset(scenario, np.random.default_rng(seed))
        state, robot = next(_states_along(scenario, Allocator("feasrnd"), seed))
        assert policy.continuation(state, robot) == done


def test_pruning_changes_no_decision(monkeypatch):
    scenario = generate_scenario(30, 4, seed=2)
    pruned = Allocator("rollout").run(scenario)
    monkeypatch.setattr(planner_module, "_bound", lambda view, deadline: 10**9)
    full = Allocator("rollout").run(scenario)
    assert pruned.decisions == full.decisions


def test_worker_processes_take_the_same_decisions():
    scenario = generate_scenario(15, 3, seed=5)
    alone = Allocator("rollout", k=3).run(scenario)
    allocator = Allocator("rollout", k=3, processes=2)
    try:
        spread = allocator.run(scenario)
    finally:
        assert isinstance(allocator.policy, RolloutPolicy)
        allocator.policy.close()
    assert spread.decisions == alone.decisions


# ---- candidates ----------------------------------------------------------------------------
def test_candidates_of_an_incentive_base_follow_its_weights():
    scenario = generate_scenario(30, 4, seed=1)
    policy = RolloutPolicy(base="bigmrta", k=4)
    policy.reset(scenario, np.random.default_rng(0))
    checked = 0
    for state, robot in _states_along(scenario, Allocator("bigmrta")):
        own, candidates = policy.candidates(state, robot)
        assert own == Allocator("bigmrta").decide(state, robot)
        tasks = [a for a in candidates if a != DEPOT]
        assert candidates[0] == own and len(candidates) == len(set(candidates))
        assert candidates[-1] == DEPOT or own == DEPOT
        assert all(state.feasible[robot, a - 1] for a in tasks)
        n_feasible = int(state.feasible[robot].sum())
        assert len(tasks) == min(4, n_feasible)
        weights = policy.base.weights(state)[robot]
        rest = tasks[1:] if own != DEPOT else tasks
        assert all(weights[a - 1] >= weights[b - 1] for a, b in itertools.pairwise(rest))
        others = set(np.flatnonzero(state.feasible[robot]) + 1) - set(tasks)
        assert all(weights[a - 1] >= weights[o - 1] for a in rest for o in others)
        checked += 1
    assert checked


class _Listed(Policy):
    """A direct policy that exposes its preference order: the highest task number first."""

    def decide(self, state, robot):
        return int(np.flatnonzero(state.feasible[robot])[-1]) + 1

    def preferences(self, state, robot):
        return [DEPOT, *(np.flatnonzero(state.feasible[robot])[::-1] + 1).tolist()]


def test_candidates_of_a_direct_policy_use_its_preferences_or_the_arrival_order():
    scenario = generate_scenario(20, 3, seed=6)
    policy = RolloutPolicy(base="feasrnd", k=3)
    policy.reset(scenario, np.random.default_rng(0))
    state, robot = next(_states_along(scenario, Allocator("bigmrta")))
    feasible = np.flatnonzero(state.feasible[robot])
    own, candidates = policy.candidates(state, robot)  # no preferences(): by arrival time
    soonest = feasible[np.argsort(state.arrival[robot, feasible], kind="stable")] + 1
    expected = list(dict.fromkeys([own, *soonest.tolist()]))[:3]
    assert candidates == [*expected, DEPOT]
    policy.base = Allocator(policy=_Listed(), check=False)
    own, candidates = policy.candidates(state, robot)
    highest = (feasible[::-1] + 1).tolist()
    assert own == highest[0] and candidates == [*highest[:3], DEPOT]


def test_k_zero_keeps_the_base_choice_and_the_depot():
    scenario = generate_scenario(20, 3, seed=6)
    policy = RolloutPolicy(k=0)
    policy.reset(scenario, np.random.default_rng(0))
    state, robot = next(_states_along(scenario, Allocator("bigmrta")))
    own, candidates = policy.candidates(state, robot)
    assert own != DEPOT and candidates == [own, DEPOT]


def test_a_horizon_of_one_scores_the_first_action_alone():
    scenario = generate_scenario(20, 3, seed=9)
    policy = RolloutPolicy(horizon=1)
    policy.reset(scenario, np.random.default_rng(0))
    for state, robot in _states_along(scenario, Allocator("bigmrta")):
        reserved = int((state.task_unreserved == 0).sum())
        payload = int(state.robot_payload[robot])
        for task in np.flatnonzero(state.feasible[robot])[:4] + 1:
            fills = payload >= state.task_unreserved[task - 1]
            assert policy.continuation(state, robot, int(task)) == reserved + int(fills)
        assert policy.continuation(state, robot, DEPOT) == reserved
    episode = Allocator("rollout", horizon=5).run(scenario)
    assert check_trace(episode) == []


def test_the_policy_contract_holds():
    check_policy("rollout", k=2)
    check_policy("rollout", base="feasrnd", k=2, horizon=4)


# ---- options ---------------------------------------------------------------------------------
def test_command_line_options_parse_to_their_types():
    reg = plugins.registry()
    raw = {"k": "3", "horizon": "none", "processes": "2", "base": "feasrnd"}
    assert reg.parse_options("policy", "rollout", raw) == {
        "k": 3,
        "horizon": None,
        "processes": 2,
        "base": "feasrnd",
    }
    assert reg.parse_options("policy", "rollout", {"horizon": "12"}) == {"horizon": 12}
    parsed = reg.parse_options("policy", "rollout", {"base_options": "alpha=600,matcher=scipy"})
    policy = RolloutPolicy(**parsed)
    assert policy.base.incentive is not None and policy.base.incentive.alpha == 600.0
    assert policy.base.parts["matcher"]["name"] == "scipy"
    assert RolloutPolicy(base_options={"alpha": 300.0}).base.incentive.alpha == 300.0
    assert RolloutPolicy(base="feasrnd", base_options="seed=4").base_options == {"seed": 4}
    with pytest.raises(ValueError, match="option k='five': must be an integer"):
        reg.parse_options("policy", "rollout", {"k": "five"})


@pytest.mark.parametrize(
    "options,message",
    [
        ({"k": -1}, r"k: -1 must be an integer >= 0"),
        ({"horizon": 0}, r"horizon: 0 must be an integer >= 1"),
        ({"processes": 0}, r"processes: 0 must be an integer >= 1"),
        ({"base": "no-such"}, r"base: allocator 'no-such' is not installed"),
        ({"base_options": "alpha"}, r"base_options: 'alpha' must be KEY=VALUE"),
        ({"base_options": "alpha=fast"}, r"base_options: incentive 'bigmrta': option alpha="),
        ({"base_options": "beta=1"}, r"unknown option 'beta'"),
        ({"base_options": 5}, r"base_options: 5 must be a dict or"),
    ],
)
def test_bad_options_are_one_clear_error(options, message):
    with pytest.raises(ValueError, match=message):
        Allocator("rollout", **options)


class _OtherRules(CollectiveTransport):
    name = "other-rules"


def test_the_plugin_declares_its_problem():
    assert RolloutPolicy.problems == ("collective-transport",)
    allocator = Allocator("rollout", problem=_OtherRules())
    with pytest.raises(ValueError, match="supports the problems collective-transport"):
        allocator.run(generate_scenario(5, 2, seed=0))


# ---- online ----------------------------------------------------------------------------------
def _waiting_state(seed):
    """A decision of a variant episode at which another robot waits at the depot for the next
    release (the time it wakes at is that release's), and the same state in a scenario where
    that release comes 30 s later; None if the episode has no such decision."""
    scenario = generate_scenario(25, 8, seed=seed, release_fraction=0.8)
    actions = [d["action"] for d in Allocator("bigmrta").run(scenario).decisions]
    problem = CollectiveTransport()
    state = problem.reset(scenario)
    for j, (robot, has_choice) in enumerate(problem.decisions(state)):
        later = state.task_released.size - int(state.task_released.sum())
        if has_choice and later:
            release = scenario.task_release
            pending = np.flatnonzero(~state.task_released)
            task = int(pending[np.argmin(release[pending])])
            rho = float(release[task])
            others = np.delete(np.arange(scenario.n_robots), robot)
            shown = state.robot_next_time[others]
            waiting = (state.robot_node[others] == DEPOT) & (shown > state.time) & (shown > rho)
            if waiting.any():
                data = json.loads(json.dumps(scenario.to_dict()))
                deadline = data["tasks"]["deadline"][task]
                data["tasks"]["release"][task] = min(rho + 30.0, 0.5 * (rho + deadline))
                other = Scenario.from_dict(data)
                twin = problem.reset(other)
                for k, (r, _) in enumerate(problem.decisions(twin)):
                    if k == j:
                        break
                    problem.step(twin, r, actions[k])
                return scenario, state, other, twin, robot
        problem.step(state, robot, actions[j])
    return None


def test_a_continuation_does_not_depend_on_when_the_next_release_comes():
    differ = 0
    for seed in range(12):
        found = _waiting_state(seed)
        if found is None:
            continue
        scenario, state, other, twin, robot = found
        assert twin.robot == robot and twin.time == state.time
        policy = RolloutPolicy()
        policy.reset(scenario, np.random.default_rng(0))
        first = policy._play(state, robot, None, None)
        policy.reset(other, np.random.default_rng(0))
        second = policy._play(twin, robot, None, None)
        assert first is not None and second is not None
        differ += first.plan != second.plan
    assert differ == 0


def test_rollout_plays_variant_scenarios_online():
    for seed, variants in enumerate(
        [{"release_fraction": 0.6}, {"failure_fraction": 0.7, "failure_window": (20.0, 200.0)}]
    ):
        scenario = generate_scenario(20, 4, seed=seed, **variants)
        episode = Allocator("rollout", k=3).run(scenario, seed=seed)
        assert check_trace(episode) == []
        assert np.isclose(episode.total_reward, episode.completion_rate)


# ---- the command line ----------------------------------------------------------------------
def test_mrta_run_plays_rollout_with_its_defaults():
    cli = [sys.executable, "-m", "mrta.cli"]
    runs = {}
    for name in ("rollout", "bigmrta"):
        args = ["run", "--allocator", name, "--tasks", "15", "--robots", "3", "--seed", "1"]
        done = subprocess.run([*cli, *args, "--json"], capture_output=True, text=True, check=False)
        assert done.returncode == 0, done.stderr
        runs[name] = json.loads(done.stdout)
    assert runs["rollout"]["allocator"] == "rollout"
    assert runs["rollout"]["completion_rate"] >= runs["bigmrta"]["completion_rate"]


# ---- the benchmark script --------------------------------------------------------------------
def test_the_benchmark_script_prints_its_table(tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "rollout.py"
    spec = importlib.util.spec_from_file_location("rollout_benchmark", path)
    assert spec is not None and spec.loader is not None
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    out = tmp_path / "rows.csv"
    assert bench.main(["--sizes", "10/2", "--scenarios", "3", "--k", "2", "--csv", str(out)]) == 0
    printed = capsys.readouterr().out
    row = next(line for line in printed.splitlines() if line.startswith("| 10/2 | 3 |"))
    assert row.count("|") == 14
    with open(out, newline="") as f:
        (written,) = list(__import__("csv").DictReader(f))
    assert int(written["losses"]) == 0 and float(written["decision_mean_ms"]) > 0
    assert float(written["rollout_pct"]) >= float(written["base_pct"])
    with pytest.raises(SystemExit):
        bench.main(["--sizes", "10/0"])


class _Broken(Policy):
    """A base that sends every robot to task 1, feasible or not."""

    def decide(self, state, robot):
        return 1


def test_a_broken_base_is_named_in_the_error():
    scenario = generate_scenario(10, 2, seed=0)
    allocator = Allocator("rollout", base="feasrnd")
    assert isinstance(allocator.policy, RolloutPolicy)
    allocator.policy.base = Allocator(policy=_Broken(), check=False)
    with pytest.raises(plugins.PluginError, match=r"base 'feasrnd' in a continuation: ValueError"):
        allocator.run(scenario)
