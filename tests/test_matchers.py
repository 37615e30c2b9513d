"""Matchers: every registered exact matcher equals brute force and networkx on random bigraphs
with missing edges; the warm-started ``dynamic`` one stays optimal over sequences of edits."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mrta import Allocator, generate_scenario
from mrta.plugins import create
from mrta_plugins.matchers import DynamicMatcher, HungarianMatcher, ScipyMatcher

EXACT = ("hungarian", "scipy", "dynamic", "networkx")


def brute_force(weights: np.ndarray) -> float:
    """Best total weight over every matching that uses positive edges only."""
    n_r, n_t = weights.shape
    best = 0.0
    options = list(range(n_t)) + [None] * n_r
    for choice in itertools.permutations(options, n_r):
        total = sum(
            weights[r, i] for r, i in enumerate(choice) if i is not None and weights[r, i] > 0
        )
        best = max(best, total)
    return best


def total(weights: np.ndarray, assignment: np.ndarray) -> float:
    matched = assignment >= 0
    cols = assignment[matched]
    assert len(set(cols.tolist())) == len(cols), "a task matched twice"
    assert (weights[np.flatnonzero(matched), cols] > 0).all(), "a non-edge was matched"
    return float(weights[np.flatnonzero(matched), cols].sum())


matrices = st.tuples(st.integers(1, 4), st.integers(1, 5)).flatmap(
    lambda shape: hnp.arrays(
        np.float64, shape, elements=st.one_of(st.just(0.0), st.floats(0.01, 10.0))
    )
)


@settings(max_examples=300)
@given(weights=matrices)
def test_every_matcher_equals_brute_force(weights):
    best = brute_force(weights)
    for name in EXACT:
        assert total(weights, create("matcher", name).match(weights)) == pytest.approx(
            best, abs=1e-9
        ), name


@pytest.mark.parametrize("shape", [(12, 60), (60, 12), (30, 30)])
def test_hungarian_equals_networkx_on_larger_sparse_bigraphs(shape):
    rng = np.random.default_rng(0)
    weights = rng.uniform(0, 1, shape) * (rng.uniform(size=shape) < 0.3)
    hungarian = total(weights, create("matcher", "hungarian").match(weights))
    networkx = total(weights, create("matcher", "networkx").match(weights))
    assert hungarian == pytest.approx(networkx, rel=1e-9)


def test_empty_bigraph_matches_nobody():
    for name in EXACT:
        assert (create("matcher", name).match(np.zeros((3, 4))) == -1).all()
        assert create("matcher", name).match(np.zeros((0, 4))).shape == (0,)


def random_bigraph(rng: np.random.Generator, shape, density: float = 0.6) -> np.ndarray:
    weights = rng.random(shape) * (rng.random(shape) < density)
    if rng.random() < 0.3:  # coarse values: many exact ties
        weights = np.round(weights * 3) / 3
    return weights


def edit(rng: np.random.Generator, weights: np.ndarray) -> np.ndarray:
    """What happens to a bigraph between two decisions, and worse: rows and columns change."""
    weights = weights.copy()
    n_r, n_t = weights.shape
    for _ in range(int(rng.integers(0, 4))):
        kind = rng.integers(4)
        if kind == 0:  # a robot moved: its row is new
            weights[rng.integers(n_r)] = random_bigraph(rng, (n_t,))
        elif kind == 1:  # a task was fully reserved: its column goes
            weights[:, rng.integers(n_t)] = 0.0
        elif kind == 2:  # a robot waits with its neighbours: a copy of another row
            weights[rng.integers(n_r)] = weights[rng.integers(n_r)]
        else:  # one entry
            weights[rng.integers(n_r), rng.integers(n_t)] = rng.random()
    return weights


@pytest.mark.parametrize("seed", range(6))
def test_dynamic_stays_optimal_over_sequences_of_edits(seed):
    """Warm re-solves after each edit equal a from-scratch scipy solve in total weight."""
    rng = np.random.default_rng(seed)
    dynamic, scipy = DynamicMatcher(max_changed_fraction=1.0), ScipyMatcher()
    for _ in range(40):
        shape = tuple(int(x) for x in rng.integers(1, 14, size=2))
        weights = random_bigraph(rng, shape)
        for _ in range(15):
            got = total(weights, dynamic.match(weights))
            assert got == pytest.approx(total(weights, scipy.match(weights)), rel=1e-12, abs=1e-12)
            weights = edit(rng, weights)
    solver = dynamic._solver
    assert solver.warm_calls > 5 * solver.cold_calls  # the warm path was exercised


def test_dynamic_gives_identical_rows_ascending_columns_whatever_the_history():
    rng = np.random.default_rng(3)
    weights = rng.random((8, 20))
    weights[[1, 4, 6]] = weights[2]  # rows 1, 2, 4, 6 identical (robots at the depot)
    history = DynamicMatcher()
    for _ in range(30):  # some unrelated history first
        history.match(edit(rng, weights))
    for matcher in (history, DynamicMatcher()):
        got = matcher.match(weights)
        group = got[[1, 2, 4, 6]]
        assert (np.diff(group) > 0).all(), group
    assert (history.match(weights) == DynamicMatcher().match(weights)).all()


def test_dynamic_matches_large_bigraphs_like_scipy_in_weight():
    rng = np.random.default_rng(4)
    dynamic = DynamicMatcher()
    weights = rng.random((120, 500)) * (rng.random((120, 500)) < 0.8)
    weights[:40] = weights[0]  # 40 identical robots
    for _ in range(20):
        got = dynamic.match(weights)
        assert total(weights, got) == pytest.approx(
            total(weights, ScipyMatcher().match(weights)), rel=1e-12
        )
        weights[rng.integers(120)] = rng.random(500)
        weights[:, rng.integers(500)] = 0.0
    assert dynamic._solver.warm_calls >= 19


def test_hungarian_uses_scipy_on_small_bigraphs_and_dynamic_on_large_ones():
    rng = np.random.default_rng(5)
    small = random_bigraph(rng, (12, 60))
    assert (HungarianMatcher().match(small) == ScipyMatcher().match(small)).all()
    large = rng.random((50, 300))
    large[:20] = large[0]
    matcher = HungarianMatcher()
    first = matcher.match(large)  # nothing to warm-start from: scipy, identical rows in order
    assert total(large, first) == pytest.approx(total(large, ScipyMatcher().match(large)))
    assert (np.diff(first[:20][first[:20] >= 0]) > 0).all()
    solver = matcher._dynamic._solver
    assert (solver.skipped_calls, solver.cold_calls, solver.warm_calls) == (1, 0, 0)
    for step in range(1, 4):  # one row changes per call: warm re-solves from the second on
        large[rng.integers(50)] = rng.random(300)
        got = matcher.match(large)
        assert total(large, got) == pytest.approx(total(large, ScipyMatcher().match(large)))
        assert (solver.cold_calls, solver.warm_calls) == (1, step - 1)
    large = rng.random((50, 300))  # everything changed (a learned incentive): scipy again
    matcher.match(large)
    assert solver.skipped_calls == 2
    assert HungarianMatcher(dynamic_min_pairs=10**9)._dynamic._solver is None
    with pytest.raises(ValueError, match="dynamic_min_side"):
        HungarianMatcher(dynamic_min_side=-1)
    with pytest.raises(ValueError, match="max_changed_fraction"):
        DynamicMatcher(max_changed_fraction=0)


def test_allocator_resets_the_warm_state_at_each_episode():
    """Same seed, same episode, whatever ran before in the same allocator."""
    scenario = generate_scenario(100, 48, seed=2)
    matcher = HungarianMatcher(dynamic_min_pairs=0, dynamic_min_side=0)  # always warm-started
    first = Allocator("bigmrta", matcher=matcher).run(scenario).to_trace()
    allocator = Allocator("bigmrta", matcher=matcher)
    allocator.run(generate_scenario(100, 48, seed=3))
    assert allocator.run(scenario).to_trace() == first


def test_hungarian_is_optimal_at_every_decision_of_an_episode():
    """Every bigraph of a BiG-MRTA episode, warm re-solves included, matched at scipy's weight."""
    matcher = HungarianMatcher(dynamic_min_pairs=0, dynamic_min_side=0)
    inner, checked = matcher.match, []

    def match(weights):
        got = inner(weights)
        checked.append(total(weights, got) - total(weights, ScipyMatcher().match(weights)))
        return got

    matcher.match = match
    Allocator("bigmrta", matcher=matcher).run(generate_scenario(120, 48, seed=1))
    solver = matcher._dynamic._solver
    assert solver.warm_calls > 100
    assert max(abs(x) for x in checked) < 1e-9


@pytest.mark.parametrize("size", [(50, 6), (100, 24), (250, 30)])
def test_default_matcher_is_scipy_below_the_rule(size):
    """At the sizes where the rule picks scipy, the default gives scipy's traces exactly."""
    scenario = generate_scenario(*size, seed=0)
    default = Allocator("bigmrta").run(scenario)
    scipy = Allocator("bigmrta", matcher="scipy").run(scenario)
    assert (default.decisions, default.completed) == (scipy.decisions, scipy.completed)


def test_allocator_prepares_the_matcher_with_the_episode_size():
    calls = []

    class Recording(ScipyMatcher):
        def prepare(self, n_robots, n_tasks):
            calls.append(("prepare", n_robots, n_tasks))

        def reset(self):
            calls.append(("reset",))

    Allocator("bigmrta", matcher=Recording()).run(generate_scenario(20, 3, seed=0))
    assert calls == [("prepare", 3, 20), ("reset",)]
    small, large = HungarianMatcher(), HungarianMatcher()
    small.prepare(6, 50)
    large.prepare(60, 250)
    assert small._dynamic._solver is None  # below the rule: nothing loaded
    assert large._dynamic._solver is not None  # compiled code loaded before any decision


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_every_matcher_refuses_non_finite_weights(bad):
    for fill in ("one", "all"):
        weights = np.random.default_rng(0).random((5, 8))
        if fill == "one":
            weights[2, 3] = bad
        else:
            weights[:] = bad
        for name in ("hungarian", "scipy", "dynamic"):
            with pytest.raises(ValueError):
                create("matcher", name).match(weights)
    with pytest.raises(ValueError, match="2-D"):
        create("matcher", "dynamic").match(np.ones(4))
    with pytest.raises(ValueError, match="2-D"):
        create("matcher", "scipy").match(np.ones(4))
