"""Matchers: hungarian equals brute force and networkx on random bigraphs with missing edges."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mrta.plugins import create


def brute_force(weights: np.ndarray) -> float:
    """Best total weight over every matching that uses positive edges only."""
    n_r, n_t = weights.shape
    best = 0.0
    options = list(range(n_t)) + [None] * n_r
    for choice in itertools.permutations(options, n_r):
        total = sum(weights[r, i] for r, i in enumerate(choice)
                    if i is not None and weights[r, i] > 0)
        best = max(best, total)
    return best


def total(weights: np.ndarray, assignment: np.ndarray) -> float:
    matched = assignment >= 0
    cols = assignment[matched]
    assert len(set(cols.tolist())) == len(cols), "a task matched twice"
    assert (weights[np.flatnonzero(matched), cols] > 0).all(), "a non-edge was matched"
    return float(weights[np.flatnonzero(matched), cols].sum())


matrices = st.tuples(st.integers(1, 4), st.integers(1, 5)).flatmap(
    lambda shape: hnp.arrays(np.float64, shape, elements=st.one_of(
        st.just(0.0), st.floats(0.01, 10.0))))


@settings(max_examples=300)
@given(weights=matrices)
def test_hungarian_equals_brute_force_and_networkx(weights):
    best = brute_force(weights)
    hungarian = total(weights, create("matcher", "hungarian").match(weights))
    networkx = total(weights, create("matcher", "networkx").match(weights))
    assert hungarian == pytest.approx(best, abs=1e-9)
    assert networkx == pytest.approx(best, abs=1e-9)


@pytest.mark.parametrize("shape", [(12, 60), (60, 12), (30, 30)])
def test_hungarian_equals_networkx_on_larger_sparse_bigraphs(shape):
    rng = np.random.default_rng(0)
    weights = rng.uniform(0, 1, shape) * (rng.uniform(size=shape) < 0.3)
    hungarian = total(weights, create("matcher", "hungarian").match(weights))
    networkx = total(weights, create("matcher", "networkx").match(weights))
    assert hungarian == pytest.approx(networkx, rel=1e-9)


def test_empty_bigraph_matches_nobody():
    for name in ("hungarian", "networkx"):
        assert (create("matcher", name).match(np.zeros((3, 4))) == -1).all()
