"""mrta.nn: GCAPS layers, attention, model inputs (shapes, masks, equivariance, references)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from decision_states import decision_state, in_other_units

from mrta import Allocator, CollectiveTransport, generate_scenario
from mrta.env import observation
from mrta.features import PAPER_DISTANCE, task_features, units_v0
from mrta.features import similarity_adjacency as numpy_adjacency
from mrta.nn.attention import AttentionDecoder, MultiHeadAttention
from mrta.nn.gcaps import (
    GCAPSEncoder,
    GCAPSLayer,
    inverse_degree,
    masked_mean,
    similarity_adjacency,
)
from mrta.nn.inputs import from_observation, from_state, live_task_mask, select
from mrta.rl.envs import TrainingEnv

torch.set_num_threads(1)


def _features(batch: int, n: int, dim: int, seed: int = 0) -> torch.Tensor:
    return torch.rand(batch, n, dim, generator=torch.Generator().manual_seed(seed))


def test_similarity_adjacency_matches_the_core_formula() -> None:
    f = _features(1, 17, 4)
    mask = torch.ones(1, 17, dtype=torch.bool)
    ours = similarity_adjacency(f, mask)[0].numpy()
    np.testing.assert_allclose(ours, numpy_adjacency(f[0].numpy()), rtol=1e-6, atol=1e-6)


def test_similarity_adjacency_in_place_at_inference_is_the_same_bits() -> None:
    # Without autograd the edge weights are formed in place; with it, out of place (cdist's
    # backward reads its output). Both give the same bits, masked or not.
    f = _features(3, 23, 5, seed=4)
    some = torch.rand(3, 23, generator=torch.Generator().manual_seed(5)) > 0.3
    for mask in (torch.ones(3, 23, dtype=torch.bool), some):
        graded = similarity_adjacency(f.clone().requires_grad_(), mask)
        graded.sum().backward()  # the autograd path still differentiates
        with torch.no_grad():
            inferred = similarity_adjacency(f, mask)
        assert torch.equal(inferred, graded.detach())
        assert not inferred[~mask].any() and not inferred.transpose(1, 2)[~mask].any()


def test_gcaps_layer_equals_the_concatenate_then_project_definition() -> None:
    torch.manual_seed(0)
    powers, hops, d_in, d_out, n = 3, 2, 5, 7, 11
    layer = GCAPSLayer(d_in, d_out, powers, hops)
    h = torch.rand(2, n, d_in) * 2 - 1
    mask = torch.ones(2, n, dtype=torch.bool)
    a = similarity_adjacency(h, mask)
    out = layer(h, a, inverse_degree(a), mask)
    # Reference: L = I - D^-1 A, every capsule L^k (H^p), concatenated, projected by W_{p,k}.
    lap = torch.eye(n) - a / a.sum(-1, keepdim=True)
    w = layer.linear.weight.view(hops + 1, d_out, powers * d_in)
    b = layer.linear.bias.view(hops + 1, d_out)
    moments = torch.cat([h**p for p in range(1, powers + 1)], -1)
    total = torch.zeros(2, n, d_out)
    for k in range(hops + 1):
        propagated = torch.linalg.matrix_power(lap, k) @ moments
        total = (
            total + propagated @ w[k].T + torch.linalg.matrix_power(lap, k) @ b[k].expand(n, d_out)
        )
    torch.testing.assert_close(out, torch.tanh(total), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("n_real,n_pad", [(1, 0), (6, 3), (50, 0), (37, 13)])
def test_gcaps_encoder_shapes_and_padding_invariance(n_real: int, n_pad: int) -> None:
    torch.manual_seed(1)
    enc = GCAPSEncoder(4, hidden=16, layers=2)
    real = _features(1, n_real, 4, seed=n_real)
    padded = torch.cat([real, torch.rand(1, n_pad, 4) * 5], 1)
    mask = torch.zeros(1, n_real + n_pad, dtype=torch.bool)
    mask[:, :n_real] = True
    out = enc(padded, mask)
    assert out.shape == (1, n_real + n_pad, 16)
    assert torch.all(out[:, n_real:] == 0)
    compact = enc(real, torch.ones(1, n_real, dtype=torch.bool))
    torch.testing.assert_close(out[:, :n_real], compact, rtol=1e-5, atol=1e-6)


def test_gcaps_encoder_is_permutation_equivariant() -> None:
    torch.manual_seed(2)
    enc = GCAPSEncoder(5, hidden=16)
    f = _features(3, 20, 5)
    mask = torch.ones(3, 20, dtype=torch.bool)
    perm = torch.randperm(20)
    torch.testing.assert_close(enc(f, mask)[:, perm], enc(f[:, perm], mask), rtol=1e-5, atol=1e-6)


def test_masked_mean_ignores_masked_nodes() -> None:
    x = torch.tensor([[[1.0], [3.0], [100.0]]])
    assert masked_mean(x, torch.tensor([[True, True, False]])).item() == 2.0
    assert masked_mean(x, torch.zeros(1, 3, dtype=torch.bool)).item() == 0.0


def test_attention_matches_torch_multihead_attention() -> None:
    torch.manual_seed(3)
    ours = MultiHeadAttention(16, heads=4)
    ref = torch.nn.MultiheadAttention(16, 4, bias=False, batch_first=True)
    with torch.no_grad():
        ref.in_proj_weight.copy_(torch.cat([ours.w_q.weight, ours.w_k.weight, ours.w_v.weight]))
        ref.out_proj.weight.copy_(ours.w_o.weight)
    ref.out_proj.bias = torch.nn.Parameter(ours.w_o.bias.detach().clone())
    q, k = torch.rand(2, 3, 16), torch.rand(2, 9, 16)
    mask = torch.rand(2, 9) > 0.3
    mask[:, 0] = True
    expected, _ = ref(q, k, k, key_padding_mask=~mask)
    torch.testing.assert_close(ours(q, k, mask), expected, rtol=1e-5, atol=1e-5)


def test_attention_decoder_masks_and_sizes() -> None:
    torch.manual_seed(4)
    dec = AttentionDecoder(16, heads=8)
    for q_n, k_n in [(1, 5), (6, 50), (12, 100)]:
        keys = torch.rand(2, k_n, 16)
        mask = torch.ones(2, q_n, k_n, dtype=torch.bool)
        mask[:, :, -1] = False
        scores = dec(torch.rand(2, q_n, 16), dec.precompute(keys), mask)
        assert scores.shape == (2, q_n, k_n)
        # The masked key's content does not change the others' scores.
        keys2 = keys.clone()
        keys2[:, -1] = 50.0
        scores2 = dec(torch.rand(2, q_n, 16) * 0 + 0.5, dec.precompute(keys2), mask)
        scores1 = dec(torch.rand(2, q_n, 16) * 0 + 0.5, dec.precompute(keys), mask)
        torch.testing.assert_close(scores1[..., :-1], scores2[..., :-1])
    # All keys masked: finite (uniform glimpse), never NaN.
    out = dec(
        torch.rand(1, 2, 16),
        dec.precompute(torch.rand(1, 4, 16)),
        torch.zeros(1, 2, 4, dtype=torch.bool),
    )
    assert torch.isfinite(out).all()


def _played_state(n_tasks: int, n_robots: int, decisions: int, seed: int = 0):
    """The state at decision ``decisions`` of a seeded scenario (random decisions before)."""
    return decision_state(generate_scenario(n_tasks, n_robots, seed=seed), decisions, seed)


def test_inputs_from_state_equal_inputs_from_the_padded_observation() -> None:
    state = _played_state(30, 5, 25)
    obs = observation(state, 40, 8)
    obs["depot"] = np.asarray(state.depot, np.float32)
    x_obs = from_observation({k: torch.as_tensor(v).unsqueeze(0) for k, v in obs.items()})
    x = from_state(state)
    n_t, n_r = state.n_tasks, state.n_robots
    assert torch.equal(x_obs.task_features[:, :n_t], x.task_features)
    assert torch.equal(x_obs.task_mask[:, :n_t], x.task_mask)
    assert not x_obs.task_mask[:, n_t:].any() and not x_obs.robot_mask[:, n_r:].any()
    assert torch.equal(x_obs.robot_features[:, :n_r], x.robot_features)
    assert torch.equal(x_obs.bigraph_mask[:, :n_r, :n_t], x.bigraph_mask)
    assert torch.equal(x_obs.action_mask[:, : n_t + 1], x.action_mask)
    assert torch.equal(x_obs.time, x.time) and torch.equal(x_obs.depot, x.depot)
    assert int(x_obs.robot) == int(x.robot) == state.robot


def test_paper_distance_is_the_mean_distance_in_the_unit_square() -> None:
    rng = np.random.default_rng(0)
    a, b = rng.random((2, 200_000, 2))
    assert abs(np.hypot(*(a - b).T).mean() - PAPER_DISTANCE) < 2e-3


def test_v0_inputs_in_scenario_units_are_the_same_in_any_units() -> None:
    # km x 100, s x 7 (so speed x 100/7), demand and capacity x 3, with releases: every
    # decision of the episode reads the same v0 inputs once mapped into the paper's scales.
    base = generate_scenario(25, 4, seed=3, capacity=(3, 9), release_fraction=0.4)
    other = in_other_units(base, 100.0, 7.0, 3)
    problem, expert = CollectiveTransport(), Allocator("bigmrta")
    a, b = problem.reset(base), problem.reset(other)
    steps = 0
    for (robot, _), (robot_b, _) in zip(problem.decisions(a), problem.decisions(b), strict=True):
        assert robot == robot_b
        xa = from_state(a, robot, units="scenario")
        xb = from_state(b, robot, units="scenario")
        for field, ta, tb in zip(xa._fields, xa, xb, strict=True):
            if ta.dtype.is_floating_point:
                torch.testing.assert_close(ta, tb, rtol=1e-5, atol=1e-5, msg=field)
            else:
                assert torch.equal(ta, tb), field
        action = expert.decide(a, robot)
        problem.step(a, robot, action)
        problem.step(b, robot, action)
        steps += 1
    assert steps > 20
    # Read as the paper's units, the two differ; that reading is the default, unchanged.
    sa, sb = problem.reset(base), problem.reset(other)
    assert not torch.allclose(from_state(sa).task_features, from_state(sb).task_features)
    for got, want in zip(from_state(sa, units="paper"), from_state(sa), strict=True):
        assert torch.equal(got, want)


def test_v0_scales_map_the_scenario_onto_the_papers() -> None:
    scenario = generate_scenario(30, 3, seed=1, capacity=(3, 9), area=50.0)
    state = CollectiveTransport().reset(scenario)
    length, time, demand = units_v0(state)
    distance = np.hypot(*(scenario.task_xy - scenario.depot).T).mean()
    assert length * distance == pytest.approx(PAPER_DISTANCE)
    assert time * scenario.deadline.max() == pytest.approx(550.0)
    assert demand * scenario.robot_capacity.mean() == pytest.approx(6.0)
    x = from_state(state, units="scenario")
    assert float(x.task_features[0, :, 2].max()) == pytest.approx(1.0)  # deadline / H
    with pytest.raises(ValueError, match="units: 'km' must be 'auto' or one of paper, scenario"):
        from_state(state, units="km")
    for got, want in zip(from_state(state, units="auto"), from_state(state), strict=True):
        assert torch.equal(got, want)  # auto: the units trained in, "paper" by default
    with pytest.raises(ValueError, match="observation v1, which is scale-free already"):
        from_state(state, observation="v1", units="scenario")


def test_live_task_mask_drops_only_dead_tasks() -> None:
    state = _played_state(40, 4, 30, seed=3)
    x = from_state(state)
    live = x.task_mask[0].numpy()
    dead = (state.task_unreserved == 0) | (state.deadline < state.time)
    assert not (live & dead & ~state.feasible.any(0)).any()
    assert (live | dead).all()
    assert state.feasible.any(0)[~live].sum() == 0  # a feasible task is never dropped
    tf = torch.from_numpy(task_features(state)).unsqueeze(0)
    again = live_task_mask(tf, torch.ones_like(x.task_mask), x.time, x.bigraph_mask)
    assert torch.equal(again, x.task_mask)


def test_select_renumbers_the_deciding_robot() -> None:
    state = _played_state(20, 6, 10)
    x = from_state(state)
    robots = torch.tensor(sorted({state.robot, (state.robot + 2) % 6}))
    sub = select(x, tasks=torch.tensor([0, 3, 7]), robots=robots)
    assert sub.task_features.shape == (1, 3, 4) and sub.robot_features.shape == (1, 2, 5)
    assert int(robots[sub.robot[0]]) == state.robot
    assert sub.action_mask.shape == (1, 4)
    with pytest.raises(ValueError, match="deciding robot"):
        select(x, robots=torch.tensor([r for r in range(6) if r != state.robot]))


def test_training_env_observation_has_depot_and_no_adjacency() -> None:
    env = TrainingEnv(12, 3)
    obs, _ = env.reset(seed=0)
    assert "depot" in obs and "task_adjacency" not in obs and "robot_adjacency" not in obs
    assert env.observation_space.contains(obs)


def test_v1_inputs_from_state_equal_inputs_from_the_observation() -> None:
    from mrta.env import CollectiveTransportEnv

    variants = {"capacity": (3, 9), "release_fraction": 0.5, "failure_fraction": 0.5}
    env = CollectiveTransportEnv(20, 4, observation="v1", generator=variants)
    obs, _ = env.reset(seed=3)
    for _ in range(15):
        a = from_state(env.state, observation="v1")
        b = from_observation({k: torch.as_tensor(v[None]) for k, v in obs.items()})
        for name, x, y in zip(a._fields, a, b, strict=True):
            assert torch.equal(x, y.to(x.dtype)), name
        obs, _, done, _, _ = env.step(int(np.flatnonzero(obs["action_mask"])[-1]))
        if done:
            break
    with pytest.raises(ValueError, match="observation: 'v9' must be one of v0, v1"):
        from_state(env.state, observation="v9")


@pytest.mark.parametrize("kind", ["capam", "bigcam"])
def test_a_compacted_batch_gives_the_padded_batchs_outputs(kind: str) -> None:
    # The live tasks and active robots only, trimmed to the largest count: the same
    # log-probabilities / weights on every live entry (rounding apart), mapped back in place.
    from mrta.nn.inputs import compact
    from mrta.rl.vecenv import BatchedEnv
    from mrta_plugins.bigcam.network import BiGCAMNet
    from mrta_plugins.capam.network import CapAMNet

    env = BatchedEnv(6, 30, 5, generator={"failure_fraction": 0.5})
    env.seed(0)
    obs = env.reset()
    rng = np.random.default_rng(0)
    for _ in range(25):  # into the episodes: dead tasks, failed robots
        obs, *_ = env.step(
            np.array([int(rng.choice(np.flatnonzero(m))) for m in obs["action_mask"]])
        )
    x = from_observation({k: torch.as_tensor(v) for k, v in obs.items()})
    xc, where = compact(x)
    assert xc.task_mask.shape[1] == int(x.task_mask.sum(1).max()) < 30
    torch.manual_seed(0)
    with torch.no_grad():
        if kind == "capam":
            net = CapAMNet(hidden=16, heads=2, task_features=5, robot_features=8)
            full, value = net(x)
            small, value_c = net(xc)
            back = where.actions_to_full(small, -float("inf"))
            finite = torch.isfinite(full)
            assert torch.equal(finite, torch.isfinite(back))
            torch.testing.assert_close(back[finite], full[finite], rtol=1e-5, atol=1e-5)
        else:
            net = BiGCAMNet(hidden=16, heads=2, task_features=5, robot_features=8)
            mu, _, value = net(x)
            mu_c, _, value_c = net(xc)
            from mrta_plugins.bigcam.network import edge_mask

            edges = edge_mask(x)
            back = where.edges_to_full(mu_c).reshape(mu.shape)
            torch.testing.assert_close(back[edges], mu[edges], rtol=1e-5, atol=1e-5)
            assert torch.equal(where.edges_from_full(where.edges_to_full(mu_c)), mu_c)
        torch.testing.assert_close(value_c, value, rtol=1e-5, atol=1e-5)


def test_bf16_autocast_stays_close_to_float32() -> None:
    # The bf16 training path (CPU autocast, the fused Laplacian) computes the same function.
    from mrta_plugins.capam.network import CapAMNet

    env = TrainingEnv(25, 4, observation="v1")
    obs, _ = env.reset(seed=1)
    x = from_observation({k: torch.as_tensor(v[None]) for k, v in obs.items()})
    torch.manual_seed(0)
    net = CapAMNet(hidden=32, heads=4, task_features=5, robot_features=8)
    with torch.no_grad():
        exact, value = net(x)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low, v_low = net(x)
    assert low.dtype == torch.float32 and v_low.dtype == torch.float32
    finite = torch.isfinite(exact)
    assert torch.equal(finite, torch.isfinite(low))
    assert (low[finite] - exact[finite]).abs().max() < 0.05
    assert (v_low - value).abs().max() < 0.05
