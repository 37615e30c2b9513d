"""The speed-ups change no result: incremental state and weights equal a from-scratch
recomputation at every decision, the block matching equals full-matrix matching, and the
matchers compared for speed agree with brute force (timings live in benchmarks/, not here).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import min_weight_full_bipartite_matching

import mrta.allocator
import mrta_plugins.bigmrta
from mrta import DEPOT, Allocator, CollectiveTransport, generate_scenario
from mrta.plugins import create
from mrta_plugins.bigmrta import ExpertIncentive

# Sizes and tight ranges / deadlines so that robots retire, refill and tasks expire.
EPISODES = [
    (generate_scenario(30, 5, seed=0), "bigmrta"),
    (generate_scenario(60, 12, seed=1, range=2.0), "bigmrta"),
    (generate_scenario(100, 24, seed=2, deadline=(60, 300)), "bigmrta"),
    (generate_scenario(60, 12, seed=3, range=1.5), "feasrnd"),
    (generate_scenario(80, 30, seed=4, capacity=3), "feasrnd"),
]


@pytest.fixture(autouse=True)
def fast_paths_at_every_size(monkeypatch):
    """The incremental expert and the block matching normally start at ~5000 robot-task
    pairs; the small episodes here exercise them at every size."""
    monkeypatch.setattr(mrta_plugins.bigmrta, "INCREMENTAL_MIN_PAIRS", 0)
    monkeypatch.setattr(mrta.allocator, "_BLOCK_MIN_PAIRS", 0)


def scratch(state):
    """arrival, range_margin and feasible of every robot from the rules (docs/problem.md, 1.3)."""
    sc = state.scenario
    node = state.robot_node
    travel = state.dist / sc.speed
    arrival = state.robot_next_time[:, None] + travel[node, 1:]
    margin = state.robot_range[:, None] - state.dist[node, 1:]
    margin = margin - state.dist[1:, DEPOT][None, :]
    feasible = (
        (arrival <= sc.deadline[None, :])
        & (margin >= 0.0)
        & (state.task_unreserved > 0)[None, :]
        & ((state.robot_payload > 0) & ~state.robot_retired)[:, None]
    )
    return arrival, margin, feasible


def expert_scratch(state, alpha=550.0):
    """The expert weights by the formula, computed over the whole matrix at once."""
    arrival, margin, feasible = scratch(state)
    return np.maximum(margin, 0.0) * np.exp(arrival * (-1.0 / alpha)) * feasible


def play(scenario, name, seed=0):
    """Yield (problem, state, robot, allocator) at every decision of an episode."""
    problem = CollectiveTransport()
    allocator = Allocator(name)
    state = problem.reset(scenario)
    allocator.reset(scenario, np.random.default_rng(seed))
    for robot, has_choice in problem.decisions(state):
        yield problem, state, robot, allocator
        action = allocator.decide(state, robot) if has_choice else DEPOT
        problem.step(state, robot, action)


@pytest.mark.parametrize("scenario,name", EPISODES)
def test_incremental_state_equals_recomputation_at_every_decision(scenario, name):
    decisions = 0
    for _, state, robot, _ in play(scenario, name):
        arrival, margin, feasible = scratch(state)
        # Rows of robots that did not move keep their old values: those must still be exact.
        assert np.array_equal(state.arrival, arrival)
        assert np.array_equal(state.range_margin, margin)
        assert np.array_equal(state.feasible, feasible)
        # next_robot: the earliest non-retired robot, ties to the lowest index.
        times = np.where(state.robot_retired, np.inf, state.robot_next_time)
        assert robot == int(np.argmin(times)) and state.time == times[robot]
        decisions += 1
    assert decisions > 2 * scenario.n_robots


@pytest.mark.parametrize("scenario,name", EPISODES[:3])
def test_changed_since_reports_every_changed_row_and_column(scenario, name):
    before = None
    for _, state, _, _ in play(scenario, name):
        now = (
            state.version,
            state.arrival.copy(),
            state.range_margin.copy(),
            state.feasible.copy(),
        )
        if before is not None:
            rows, cols = state.changed_since(before[0])
            unreported = np.ones(state.feasible.shape, dtype=bool)
            unreported[rows] = False
            unreported[:, cols] = False
            for old, new in zip(before[1:], now[1:], strict=False):
                assert np.array_equal(old[unreported], new[unreported])
            assert not state.changed_since(now[0])[0].size
        before = now


@pytest.mark.parametrize("scenario,name", EPISODES[:3])
def test_incremental_expert_weights_equal_full_recomputation(scenario, name):
    fresh_each_time = []
    for _, state, _, allocator in play(scenario, name):
        kept = allocator.incentive.weights(state)  # updated incrementally since last decision
        full = ExpertIncentive().weights(state)  # a new instance computes everything
        assert np.array_equal(kept, full)
        assert np.allclose(full, expert_scratch(state), rtol=1e-12, atol=0.0)
        fresh_each_time.append(full.sum())
    assert len(fresh_each_time) > 10


def test_expert_cache_follows_the_state_it_was_given():
    """One incentive used on two interleaved episodes never mixes their weights."""
    incentive = ExpertIncentive()
    runs = [play(generate_scenario(40, 8, seed=s), "bigmrta") for s in (5, 6)]
    for steps in itertools.zip_longest(*runs):
        for step in steps:
            if step is not None:
                state = step[1]
                assert np.array_equal(incentive.weights(state), ExpertIncentive().weights(state))
    incentive.alpha = 100.0  # a changed parameter is a full recomputation too
    assert np.array_equal(incentive.weights(state), ExpertIncentive(alpha=100.0).weights(state))
    with pytest.raises(ValueError):
        incentive.weights(state)[0, 0] = 1.0  # the kept buffer cannot be written by callers


@pytest.mark.parametrize(
    "scenario,name,natural",
    [(*e, False) for e in EPISODES[:3]] + [(generate_scenario(150, 40, seed=7), "bigmrta", True)],
)  # 6000 pairs, default thresholds
def test_block_matching_decides_as_full_matrix_matching(scenario, name, natural, monkeypatch):
    if natural:
        monkeypatch.undo()
    matcher = create("matcher", "hungarian")
    blocks = 0
    for _, state, robot, allocator in play(scenario, name):
        if not state.feasible[robot].any():
            continue
        full = matcher.match(allocator.weights(state))  # the whole masked (N_R, N_T) matrix
        expected = DEPOT if full[robot] < 0 else int(full[robot]) + 1
        assert allocator.decide(state, robot) == expected
        blocks += state.feasible.any(axis=0).sum() * 4 < state.n_tasks
    assert blocks > 0  # the block path was exercised


def test_masking_in_place_equals_where():
    rng = np.random.default_rng(0)
    allocator = Allocator("bigmrta")
    for _ in range(20):
        weights = rng.random((7, 11)) * (rng.random((7, 11)) < 0.7)
        feasible = rng.random((7, 11)) < 0.5
        assert np.array_equal(
            allocator._mask_all(weights, feasible), np.where(feasible, weights, 0.0)
        )
    unchecked = Allocator("bigmrta", check=False)
    weights = np.full((3, 4), np.nan)
    feasible = np.zeros((3, 4), dtype=bool)
    assert np.array_equal(unchecked._mask_all(weights, feasible), np.zeros((3, 4)))


def brute_force(weights):
    """Best total weight over every matching of positive edges."""
    n_r, n_t = weights.shape
    best = 0.0
    for choice in itertools.permutations(list(range(n_t)) + [None] * n_r, n_r):
        best = max(
            best,
            sum(weights[r, i] for r, i in enumerate(choice) if i is not None and weights[r, i] > 0),
        )
    return best


def sparse_total(weights):
    """The sparse matcher benchmarked against scipy's dense one (benchmarks/decision_time.py):
    min_weight_full_bipartite_matching on the edges plus one private dummy column per robot."""
    n_r, n_t = weights.shape
    if not (weights > 0).any():
        return 0.0
    big = 2.0 * weights.max() + 1.0
    graph = np.zeros((n_r, n_t + n_r))
    graph[:, :n_t] = np.where(weights > 0, big - weights, 0.0)
    graph[np.arange(n_r), n_t + np.arange(n_r)] = big
    rows, cols = min_weight_full_bipartite_matching(csr_matrix(graph))
    real = cols < n_t
    return float(weights[rows[real], cols[real]].sum())


def test_dense_sparse_and_brute_force_matchers_agree_on_small_bigraphs():
    rng = np.random.default_rng(1)
    hungarian = create("matcher", "hungarian")
    for _ in range(150):
        n_r, n_t = rng.integers(1, 5), rng.integers(1, 6)
        weights = rng.random((n_r, n_t)) * (rng.random((n_r, n_t)) < 0.6)
        if rng.random() < 0.3:  # ties: identical rows, as robots waiting at the depot have
            weights[:] = weights[0]
        best = brute_force(weights)
        got = hungarian.match(weights)
        total = float(sum(weights[r, i] for r, i in enumerate(got) if i >= 0))
        assert total == pytest.approx(best, rel=1e-12, abs=1e-12)
        assert sparse_total(weights) == pytest.approx(best, rel=1e-12, abs=1e-12)
        r, c = linear_sum_assignment(weights, maximize=True)
        assert weights[r, c].sum() == pytest.approx(best, rel=1e-12, abs=1e-12)


def exact_check(weights):
    """The weight validation without fast paths: None, or the kind of error it must raise."""
    if not np.isfinite(weights).all():
        return "not finite"
    if (weights < 0).any():
        return "negative"
    return None


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64])
def test_fast_weight_check_accepts_exactly_what_the_exact_check_accepts(dtype, first_decision):
    from mrta import PluginError

    state = first_decision(generate_scenario(6, 3, seed=0))
    allocator = Allocator("bigmrta")
    rng = np.random.default_rng(2)
    specials = [
        0.0,
        -0.0,
        5e-324,
        1e-300,
        1e300,
        np.finfo(np.float64).max,
        -1e-300,
        -1.0,
        np.nan,
        np.inf,
        -np.inf,
    ]
    for k in range(200):
        weights = rng.random((3, 6)) * 10.0
        for _ in range(k % 3):
            weights[rng.integers(3), rng.integers(6)] = specials[rng.integers(len(specials))]
        if dtype is np.int64:
            weights = np.where(np.isfinite(weights), weights, 0.0).clip(-1e9, 1e9)
        with np.errstate(over="ignore", invalid="ignore"):
            weights = weights.astype(dtype)
        expected = exact_check(weights)
        if expected is None:
            allocator._check_weights(state, weights)
        else:
            with pytest.raises(PluginError, match=expected):
                allocator._check_weights(state, weights)
