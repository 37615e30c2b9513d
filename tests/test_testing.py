"""mrta.testing: the checkers pass every built-in plugin, fail broken ones, and the trace
referee accepts real episodes and rejects tampered traces."""

from __future__ import annotations

import copy
import json
import pydoc
import warnings
from collections.abc import Callable

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linear_sum_assignment

from mrta import (
    DEPOT,
    Allocator,
    IncentiveModel,
    Matcher,
    Policy,
    generate_scenario,
    load_trace,
    plugins,
    run_episode,
)
from mrta import testing as mt
from mrta.testing import CheckError, check_incentive, check_matcher, check_policy, check_trace

BUILTINS = {
    "incentive": {"bigmrta", "bigcam", "bigcam-nearest", "capam-matched"},
    "matcher": {"hungarian", "scipy", "dynamic", "networkx"},
    "policy": {"feasrnd", "greedy", "capam", "routes"},
}
#: Options a built-in needs to be built at all (a plan to replay): the checkers get them.
NEEDS = {"routes": {"routes": [[1, 2, 0, 3], [4]], "on_infeasible": "skip"}}
CHECKERS: dict[str, Callable[..., None]] = {
    "incentive": check_incentive,
    "matcher": check_matcher,
    "policy": check_policy,
}
#: The built-in components, as the registry has them (a third party's installed plugins are
#: theirs to check).
ENTRIES = [e for e in plugins.registry().all() if e.kind in CHECKERS and e.package == "mrta"]


def test_every_builtin_is_checked():
    for kind, names in BUILTINS.items():
        assert names <= {e.name for e in ENTRIES if e.kind == kind}, kind


@pytest.mark.parametrize("entry", ENTRIES, ids=lambda e: f"{e.kind}-{e.name}")
def test_builtin_plugins_pass_the_checkers(entry):
    try:
        part = plugins.create(entry.kind, entry.name, **NEEDS.get(entry.name, {}))
    except ValueError as exc:
        if "torch" in str(exc):
            pytest.skip(f"{entry.name} needs torch")
        raise
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a plan that does not fit: skipped
        CHECKERS[entry.kind](part)


def test_checkers_take_a_registered_name_and_its_options():
    check_incentive("bigmrta", alpha=100.0)
    check_policy("feasrnd", seed=3)
    check_matcher("hungarian", dynamic_min_pairs=0, dynamic_min_side=0, trials=3)
    with pytest.raises(ValueError, match="apply only to a plugin name"):
        check_matcher(plugins.create("matcher", "scipy"), trials=1, dynamic_min_pairs=0)
    with pytest.raises(ValueError, match="no weights"):
        check_incentive(object())  # type: ignore[arg-type]


def test_check_error_is_an_assertion_error():
    assert issubclass(CheckError, AssertionError)


# ---- broken incentives -------------------------------------------------------------------


class Weights(IncentiveModel):
    """Feasible edges weighted 1 + arrival time (s); ``how`` breaks it."""

    name = "broken"

    def __init__(self, how):
        self.how, self.episodes, self.calls = how, 0, 0

    def reset(self, scenario, rng):
        self.episodes += 1
        self.rng = rng

    def weights(self, state):
        self.calls += 1
        w = np.where(state.feasible, 1.0 + state.arrival, 0.0)
        late = self.calls > 3
        if self.how == "shape" and late:
            return w[:, :-1]
        if self.how == "list":
            return w.tolist()
        if self.how == "complex" and late:
            return w + 0j
        if self.how == "bool":
            return state.feasible.copy()
        if self.how == "nan" and late:
            w[state.robot, 0] = np.nan
        if self.how == "negative" and late:
            w[0, 0] = -1e-3
        if self.how == "raises" and late:
            raise KeyError("oops")
        if self.how == "unseeded":
            w *= np.random.default_rng().random()
        if self.how == "memory":  # forgets nothing between episodes
            w *= self.episodes
        if self.how == "seeded":  # draws from the episode's generator: fine
            w *= self.rng.random()
        return w


@pytest.mark.parametrize(
    "how,check",
    [
        ("shape", "shape"),
        ("list", "array"),
        ("complex", "real numbers"),
        ("bool", "real numbers"),
        ("nan", "finite"),
        ("negative", "non-negative"),
        ("raises", "weights"),
        ("unseeded", "deterministic"),
        ("memory", "deterministic"),
    ],
)
def test_broken_incentives_fail_naming_the_check_and_decision(how, check):
    with pytest.raises(CheckError) as info:
        check_incentive(Weights(how))
    error = info.value
    assert error.check == check and error.plugin == "incentive 'broken'"
    assert str(error).startswith(f"check_incentive: incentive 'broken' fails check {check!r}")
    assert error.robot is not None and error.time is not None
    assert f"decision of robot {error.robot} at t={error.time:.3f} s" in str(error)


def test_a_plugin_error_is_chained():
    with pytest.raises(CheckError, match="raised KeyError: 'oops'") as info:
        check_incentive(Weights("raises"))
    assert isinstance(info.value.__cause__, KeyError)


def test_infeasible_weights_are_allowed_and_seeded_randomness_is_fine():
    class Everywhere(IncentiveModel):
        def weights(self, state):
            return np.ones(state.feasible.shape)

    check_incentive(Everywhere())
    check_incentive(Weights("seeded"))


def test_reset_not_honoured_is_caught_apart_from_determinism():
    class Drifts(IncentiveModel):
        """Same answers twice in a row, but each new scenario shifts it for good."""

        name = "drifts"

        def __init__(self):
            self.seen, self.offset = None, 0.0

        def reset(self, scenario, rng):
            if self.seen is not None and scenario is not self.seen:
                self.offset += 1.0
            self.seen = scenario

        def weights(self, state):
            return np.where(state.feasible, 1.0 + self.offset, 0.0)

    with pytest.raises(CheckError, match="reset not honoured") as info:
        check_incentive(Drifts())
    assert info.value.check == "reset"


# ---- broken matchers ---------------------------------------------------------------------


def _optimal(weights):
    out = np.full(weights.shape[0], -1, dtype=np.int64)
    if weights.size:
        rows, cols = linear_sum_assignment(weights, maximize=True)
        keep = weights[rows, cols] > 0
        out[rows[keep]] = cols[keep]
    return out


class Broken(Matcher):
    name = "broken"

    def __init__(self, how):
        self.how, self.calls = how, 0

    def match(self, weights):
        self.calls += 1
        out = _optimal(weights)
        n_r, n_t = weights.shape
        if self.how == "greedy":  # each row its heaviest free column, in row order
            out[:] = -1
            free = np.ones(n_t, dtype=bool)
            for r in range(n_r):
                row = np.where(free & (weights[r] > 0), weights[r], 0.0)
                if row.size and row.max() > 0:
                    out[r] = int(row.argmax())
                    free[out[r]] = False
        elif self.how == "twice" and n_r >= 2 and (out >= 0).any():
            out[:] = out[out >= 0][0]
        elif self.how == "zero-edge" and (weights == 0).any():
            r, c = np.argwhere(weights == 0)[0]
            out[out == c] = -1
            out[r] = c
        elif self.how == "length":
            out = out[:-1]
        elif self.how == "floats":
            out = out.astype(float)
        elif self.how == "range" and n_r:
            out[0] = n_t
        elif self.how == "empty" and weights.size == 0:
            raise IndexError("empty bigraph")
        elif self.how == "writes":
            weights[...] = 0.0
        elif self.how == "flaky" and self.calls % 7 == 0 and (out >= 0).any():
            out[out >= 0] = -1  # an answer that changes from call to call
        return out


@pytest.mark.parametrize(
    "how,check",
    [
        ("greedy", "maximum weight"),
        ("twice", "column once"),
        ("zero-edge", "positive edges"),
        ("length", "shape"),
        ("floats", "ints"),
        ("range", "range"),
        ("empty", "match"),
        ("writes", "match"),
    ],
)
def test_broken_matchers_fail_naming_the_check_and_bigraph(how, check):
    with pytest.raises(CheckError) as info:
        check_matcher(Broken(how))
    assert info.value.check == check and info.value.plugin == "matcher 'broken'"
    assert str(info.value).startswith(f"check_matcher: matcher 'broken' fails check {check!r}")
    assert " on bigraph " in str(info.value)


def test_a_matcher_that_is_not_deterministic_fails():
    with pytest.raises(CheckError) as info:
        check_matcher(Broken("flaky"))
    assert info.value.check in {"maximum weight", "deterministic", "reset"}


def test_a_matcher_that_forgets_nothing_fails_the_reset_check():
    class Sticky(Matcher):
        """Optimal, but its tie-breaking depends on every bigraph shape it has seen."""

        name = "sticky"

        def __init__(self):
            self.shapes = set()

        def match(self, weights):
            self.shapes.add(weights.shape)
            flip = len(self.shapes) % 2 == 0
            w = weights[::-1] if flip else weights
            out = _optimal(w)
            return out[::-1].copy() if flip else out

    with pytest.raises(CheckError, match="reset not honoured") as info:
        check_matcher(Sticky())
    assert info.value.check == "reset"


# ---- broken policies ---------------------------------------------------------------------


class Acts(Policy):
    name = "acts"

    def __init__(self, how):
        self.how, self.episodes = how, 0

    def reset(self, scenario, rng):
        self.rng, self.episodes = rng, self.episodes + 1

    def decide(self, state, robot):
        tasks = np.flatnonzero(state.feasible[robot]) + 1
        if self.how == "infeasible" and (~state.feasible[robot]).any():
            return int(np.flatnonzero(~state.feasible[robot])[0]) + 1
        if self.how == "float":
            return float(tasks[0])
        if self.how == "bool":
            return False
        if self.how == "unknown":
            return state.n_tasks + 1
        if self.how == "unseeded":
            return int(np.random.default_rng().choice(tasks))
        if self.how == "memory":
            return int(tasks[self.episodes % tasks.size])
        if self.how == "numpy-int":  # a numpy integer is an int: fine
            return tasks[self.rng.integers(tasks.size)]
        return DEPOT


@pytest.mark.parametrize(
    "how,check",
    [
        ("infeasible", "valid action"),
        ("unknown", "valid action"),
        ("float", "int action"),
        ("bool", "int action"),
        ("unseeded", "deterministic"),
        ("memory", "deterministic"),
    ],
)
def test_broken_policies_fail_naming_the_check_and_decision(how, check):
    with pytest.raises(CheckError) as info:
        check_policy(Acts(how))
    assert info.value.check == check and info.value.plugin == "policy 'acts'"
    assert f"decision of robot {info.value.robot} at t=" in str(info.value)


def test_good_policies_pass():
    check_policy(Acts("numpy-int"))
    check_policy(Acts("depot"))  # always the depot: valid, if useless
    check_policy(Allocator("bigmrta", matcher="scipy"))


# ---- the trace referee -------------------------------------------------------------------


class RandomWithDepot(Policy):
    """Feasible tasks or the depot at random: waits at the depot, early returns."""

    name = "random-depot"

    def reset(self, scenario, rng):
        self.rng = rng

    def decide(self, state, robot):
        options = np.concatenate([[DEPOT], np.flatnonzero(state.feasible[robot]) + 1])
        return int(self.rng.choice(options))


@pytest.mark.parametrize("seed", range(6))
def test_the_referee_accepts_real_episodes(seed):
    n_tasks, n_robots = [(30, 3), (5, 8), (40, 6), (1, 1), (12, 12), (25, 2)][seed]
    scenario = generate_scenario(n_tasks, n_robots, seed, capacity=1 + seed, range=1.0 + seed)
    for policy in (RandomWithDepot(), Allocator("feasrnd"), Allocator("bigmrta")):
        episode = run_episode(scenario, policy, seed=seed)
        assert check_trace(episode) == []
        assert check_trace(episode.to_trace(), raise_on_error=False) == []


def test_the_referee_reads_files_and_load_trace_objects(tmp_path):
    episode = Allocator("bigmrta").run(generate_scenario(20, 4, seed=1))
    path = episode.save_trace(tmp_path / "trace.json")
    assert check_trace(path) == [] and check_trace(str(path)) == []
    assert check_trace(load_trace(path)) == []
    with pytest.raises(ValueError, match="cannot read"):
        check_trace(tmp_path / "missing.json")


TRACE = Allocator("bigmrta").run(generate_scenario(30, 3, seed=4)).to_trace()
MOVES = [k for k, d in enumerate(TRACE["decisions"]) if d["action"] > 0]


def _other_task(trace, k):
    decision = trace["decisions"][k]
    decision["action"] = 1 + decision["action"] % len(trace["scenario"]["tasks"]["x"])


TAMPERINGS = {
    "changed action": (lambda t: _other_task(t, MOVES[3]), "arrival"),
    "changed delivered": (
        lambda t: t["decisions"][MOVES[2]].update(
            delivered=t["decisions"][MOVES[2]]["delivered"] - 1
        ),
        "reserves",
    ),
    "wrong completion_rate": (
        lambda t: t.update(completion_rate=t["completion_rate"] - 1 / 30),
        "completion_rate",
    ),
    "missing decision": (lambda t: t["decisions"].pop(10), "out of turn"),
    "missing last decision": (lambda t: t["decisions"].pop(), "has not retired"),
    "out of turn": (
        lambda t: t["decisions"][5].update(robot=(t["decisions"][5]["robot"] + 1) % 3),
        "out of turn",
    ),
    "swapped decisions": (
        lambda t: t["decisions"].insert(6, t["decisions"].pop(5)),
        "out of turn",
    ),
    "wrong completed": (lambda t: t.update(completed=t["completed"][1:]), "completed"),
    "late arrival": (
        lambda t: t["decisions"][MOVES[0]].update(arrival=t["decisions"][MOVES[0]]["arrival"] + 1),
        "arrival",
    ),
    "earlier deadline": (
        lambda t: t["scenario"]["tasks"]["deadline"].__setitem__(
            TRACE["decisions"][MOVES[0]]["action"] - 1, TRACE["decisions"][MOVES[0]]["arrival"] - 1
        ),
        "after its deadline",
    ),
    "shorter range": (lambda t: t["scenario"]["robots"].update(range=0.5), "km of range left"),
    "unknown action": (lambda t: t["decisions"][0].update(action=99), "action=99"),
    "not a trace": (lambda t: t.update(format="mrta-trace/0"), "format"),
}


@pytest.mark.parametrize("name", TAMPERINGS)
def test_the_referee_rejects_tampered_traces(name):
    tamper, rule = TAMPERINGS[name]
    trace = copy.deepcopy(TRACE)
    tamper(trace)
    errors = check_trace(trace, raise_on_error=False)
    assert errors and any(rule in e for e in errors), errors
    with pytest.raises(CheckError) as info:
        check_trace(trace)
    assert info.value.errors == errors and rule in str(info.value)


def test_the_referee_names_the_broken_decision():
    trace = copy.deepcopy(TRACE)
    trace["decisions"][MOVES[2]]["delivered"] -= 1
    decision = trace["decisions"][MOVES[2]]
    (error,) = check_trace(trace, raise_on_error=False)
    assert error.startswith(f"decisions[{MOVES[2]}] (robot {decision['robot']}, t=")


def test_the_referee_is_independent_of_the_problem(monkeypatch):
    """It replays the rules itself: with the Problem's code broken it still judges right."""
    from mrta.problems import collective_transport

    def broken(*args, **kwargs):
        raise RuntimeError("the referee called the Problem")

    for method in ("reset", "next_robot", "step", "has_choice", "check_action", "decisions"):
        monkeypatch.setattr(collective_transport.CollectiveTransport, method, broken)
    monkeypatch.setattr(collective_transport, "State", broken)
    assert check_trace(copy.deepcopy(TRACE)) == []
    trace = copy.deepcopy(TRACE)
    trace["decisions"].pop(10)
    assert check_trace(trace, raise_on_error=False)


def test_check_trace_is_documented():
    text = pydoc.render_doc(mt.check_trace)
    assert "referee" in text and "mrta-trace/1" in text and "raise_on_error" in text
    assert mt.__doc__ and "check_incentive" in mt.__doc__


def test_a_json_round_trip_keeps_the_trace_valid():
    trace = json.loads(json.dumps(TRACE))
    assert check_trace(trace) == []


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _paths(value, (*prefix, key))
    elif isinstance(node, list):
        for i, value in enumerate(node[:3]):
            yield from _paths(value, (*prefix, i))


WEIRD = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**400), 10**400),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=4),
    st.lists(st.integers(-3, 40), max_size=4),
    st.just({}),
)


@settings(max_examples=300)
@given(path=st.sampled_from([p for p in _paths(TRACE) if p][:150]), value=WEIRD)
def test_the_referee_never_crashes_on_a_mutated_trace(path, value):
    trace = copy.deepcopy(TRACE)
    node = trace
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value
    errors = check_trace(trace, raise_on_error=False)  # a list, whatever the values
    assert isinstance(errors, list) and all(isinstance(e, str) for e in errors)


def test_the_referee_judges_mixed_fleets():
    """Per-robot capacity, range and speed (docs/problem.md, section 3.2, rule 1)."""
    scenario = generate_scenario(
        25, 5, seed=2, capacity=(1, 8), range=(1.0, 5.0), speed=(0.005, 0.05)
    )
    trace = Allocator("bigmrta").run(scenario).to_trace()
    assert check_trace(trace) == []
    robots = trace["scenario"]["robots"]
    assert len(set(robots["speed"])) > 1 and len(set(robots["capacity"])) > 1
    robots["speed"] = robots["speed"][1:] + robots["speed"][:1]  # each robot another's speed
    assert any("the rules give" in e for e in check_trace(trace, raise_on_error=False))


VARIANTS = {
    "mixed": {"capacity": (2, 9), "speed": (0.005, 0.02), "range": (1.0, 5.0)},
    "dynamic": {"release_fraction": 0.6},
    "faults": {"failure_fraction": 0.7, "failure_window": (20.0, 200.0)},
    "all": {
        "capacity": (2, 9),
        "speed": (0.005, 0.02),
        "release_fraction": 0.5,
        "failure_fraction": 0.5,
        "failure_window": (20.0, 300.0),
    },
}


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("name", ["bigmrta", "feasrnd"])
def test_the_referee_accepts_every_variant_episode(name, variant):
    for seed in range(4):
        scenario = generate_scenario(15, 4, seed=seed, **VARIANTS[variant])
        assert check_trace(Allocator(name).run(scenario, seed=seed)) == []


def _variant_trace(**variants):
    for seed in range(50):
        scenario = generate_scenario(12, 3, seed=seed, **variants)
        trace = Allocator("bigmrta").run(scenario).to_trace()
        yield scenario, trace


def test_the_referee_catches_a_robot_deciding_after_its_failure():
    for scenario, trace in _variant_trace(failure_fraction=1.0, failure_window=(20.0, 100.0)):
        failed = [r for r in range(3) if np.isfinite(scenario.robot_failure[r])]
        robot = failed[0]
        last = max(d["time"] for d in trace["decisions"])
        phi = float(scenario.robot_failure[robot])
        if last <= phi:
            continue
        bad = copy.deepcopy(trace)
        bad["decisions"].append(
            {"time": last, "robot": robot, "action": 0, "delivered": 0, "arrival": last}
        )
        errors = check_trace(bad, raise_on_error=False)
        assert any("failed at" in e for e in errors), errors
        return
    pytest.fail("no scenario with a failure before the last decision")


def test_the_referee_catches_a_task_served_before_its_release():
    for scenario, trace in _variant_trace(release_fraction=0.7, release_window=(50.0, 300.0)):
        found = [
            (k, late)
            for k, d in enumerate(trace["decisions"])
            if d["action"]
            for late in range(12)
            if scenario.task_release[late] > d["time"]
        ]
        if not found:
            continue
        k, late = found[0]
        bad = copy.deepcopy(trace)
        bad["decisions"][k]["action"] = late + 1
        errors = check_trace(bad, raise_on_error=False)
        assert any("not released yet" in e for e in errors), errors
        return
    pytest.fail("no scenario to tamper with")


def test_the_referee_catches_a_returned_delivery_counted_as_landed():
    for scenario, trace in _variant_trace(failure_fraction=1.0, failure_window=(5.0, 60.0)):
        fail = scenario.robot_failure
        lost = {
            d["action"]
            for d in trace["decisions"]
            if d["action"] and d["time"] < fail[d["robot"]] < d["arrival"]
        }
        lost -= set(trace["completed"])
        if not lost:
            continue
        bad = copy.deepcopy(trace)
        bad["completed"] = sorted(set(bad["completed"]) | {min(lost)})
        bad["completion_rate"] = len(bad["completed"]) / 12
        errors = check_trace(bad, raise_on_error=False)
        assert any("completed: differs from a recount" in e for e in errors), errors
        return
    pytest.fail("no scenario with a lost delivery")


def test_the_referee_catches_a_robot_retiring_while_a_release_is_to_come():
    for scenario, trace in _variant_trace(release_fraction=0.5, release_window=(150.0, 400.0)):
        waits = [
            k
            for k, d in enumerate(trace["decisions"])
            if d["action"] == 0 and d["arrival"] in set(scenario.task_release.tolist())
        ]
        if not waits:
            continue
        robot = trace["decisions"][waits[0]]["robot"]
        bad = copy.deepcopy(trace)
        bad["decisions"] = [  # the robot "retires" at its forced wait: no more records
            d for k, d in enumerate(bad["decisions"]) if k < waits[0] or d["robot"] != robot
        ]
        errors = check_trace(bad, raise_on_error=False)
        assert errors, "a robot retired although a release was still to come"
        return
    pytest.fail("no scenario with a forced wait for a release")
