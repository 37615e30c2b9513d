"""The Sinkhorn divergence on hand-made matrices, and the states it is averaged over."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("ot")

import itertools

from mrta import Allocator, generate_scenario
from mrta.analysis.sinkhorn import (
    expert_states,
    matrix_divergence,
    sinkhorn_divergence,
)


def test_identical_matrices_are_about_zero(first_decision):
    state = first_decision(generate_scenario(50, 6, seed=0))
    w = Allocator("bigmrta").weights(state).copy()
    assert matrix_divergence(state, w, w) == pytest.approx(0.0, abs=1e-9)
    assert matrix_divergence(state, 7.0 * w, w) == pytest.approx(0.0, abs=1e-9)  # scale-free


def test_divergence_grows_with_the_perturbation(first_decision):
    state = first_decision(generate_scenario(50, 6, seed=0))
    w = Allocator("bigmrta").weights(state).copy()
    noise = np.random.default_rng(0).uniform(0, 1, w.shape) * state.feasible
    values = [
        matrix_divergence(state, (1 - s) * w / w.sum() + s * noise / noise.sum(), w)
        for s in (0.0, 0.1, 0.3, 0.6, 1.0)
    ]
    assert values[0] == pytest.approx(0.0, abs=1e-9)
    assert all(b > a for a, b in itertools.pairwise(values)), values


def test_hand_made_two_edge_case():
    cost = np.array([[0.0, 1.0], [1.0, 0.0]])
    near = sinkhorn_divergence(np.array([0.5, 0.5]), np.array([0.6, 0.4]), cost, reg=0.01)
    far = sinkhorn_divergence(np.array([0.5, 0.5]), np.array([1.0, 0.0]), cost, reg=0.01)
    # moving 0.1 (resp. 0.5) of the mass over a 1 km edge costs about 0.1 (0.5) km
    assert near == pytest.approx(0.1, abs=0.03) and far == pytest.approx(0.5, abs=0.05)
    with pytest.raises(ValueError, match="reg"):
        sinkhorn_divergence(np.ones(2), np.ones(2), cost, reg=0)
    with pytest.raises(ValueError, match="finite"):
        sinkhorn_divergence(np.array([np.nan, 1]), np.ones(2), cost)


def test_states_are_seeded_and_counted():
    def snapshot(n, seed):
        return [(s.time, s.robot, s.task_unreserved.sum()) for s in expert_states(n, seed=seed)]

    assert snapshot(40, 0) == snapshot(40, 0) != snapshot(40, 1)
    assert len(snapshot(150, 0)) == 150  # spans several episodes


def test_find_checkpoints_orders_a_run_folder_by_steps(tmp_path):
    from mrta.analysis.sinkhorn import find_checkpoints

    (tmp_path / "checkpoints").mkdir()
    for name in ("step-0000100000.pt", "step-0000016384.pt", "step-0000050000.pt"):
        (tmp_path / "checkpoints" / name).write_bytes(b"not a checkpoint")
    (tmp_path / "model.pt").write_bytes(b"the last step again")
    found = [p.name for p in find_checkpoints(tmp_path)]
    assert found == ["step-0000016384.pt", "step-0000050000.pt", "step-0000100000.pt"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="holds no"):
        find_checkpoints(tmp_path / "empty")
    with pytest.raises(ValueError, match="not a folder"):
        find_checkpoints(tmp_path / "missing")
