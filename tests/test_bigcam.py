"""The bigcam plugin, BiGCAMNet and its LogNormal policy: shapes, feasibility, log-probability,
equivariance, the nearest bigraph, and the env's matching of sampled weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from decision_states import in_other_units, random_states

from mrta import (
    Allocator,
    CollectiveTransport,
    generate_scenario,
    plugins,
)
from mrta.nn.inputs import (
    ModelInputs,
    from_observation,
    from_state,
)
from mrta.rl.checkpoint import model_checkpoint, save_checkpoint
from mrta.rl.envs import TrainingEnv
from mrta_plugins.bigcam import network as bigcam_net
from mrta_plugins.bigcam.incentive import BiGCAMIncentive
from mrta_plugins.bigcam.network import BiGCAMNet

torch.set_num_threads(1)


def _permute(
    x: ModelInputs, tasks: torch.Tensor | None = None, robots: torch.Tensor | None = None
) -> ModelInputs:
    if tasks is not None:
        x = x._replace(
            task_features=x.task_features[:, tasks],
            task_mask=x.task_mask[:, tasks],
            bigraph_mask=x.bigraph_mask[:, :, tasks],
            action_mask=torch.cat([x.action_mask[:, :1], x.action_mask[:, 1:][:, tasks]], 1),
        )
    if robots is not None:
        inverse = torch.argsort(robots)
        x = x._replace(
            robot_features=x.robot_features[:, robots],
            robot_mask=x.robot_mask[:, robots],
            bigraph_mask=x.bigraph_mask[:, robots],
            robot=inverse[x.robot],
        )
    return x


@pytest.fixture(scope="module")
def net() -> BiGCAMNet:
    torch.manual_seed(0)
    return BiGCAMNet(hidden=16, heads=4).eval()


@pytest.fixture()
def model_path(net: BiGCAMNet, tmp_path: Path) -> Path:
    return save_checkpoint(tmp_path / "bigcam.pt", model_checkpoint(net))


@pytest.mark.parametrize("n_tasks,n_robots", [(4, 2), (50, 6), (150, 30)])
def test_shapes_and_weights(net: BiGCAMNet, n_tasks: int, n_robots: int) -> None:
    inc = BiGCAMIncentive(network=net)
    for state, _ in random_states(n_tasks, n_robots, 2, seed=n_tasks):
        mu, sigma, edges = inc.distribution(state)
        assert mu.shape == sigma.shape == edges.shape == (n_robots, n_tasks)
        assert (np.abs(mu) <= net.mean_clip).all() and (sigma >= net.std_min).all()
        assert (sigma <= net.std_max).all() and np.array_equal(edges, state.feasible)
        w = inc.weights(state)
        assert w.shape == (n_robots, n_tasks) and np.isfinite(w).all()
        assert (w[state.feasible] > 0).all() and (w[~state.feasible] == 0).all()
        np.testing.assert_allclose(w[edges], np.exp(mu + sigma**2 / 2)[edges], rtol=1e-6)


def test_log_prob_and_entropy_equal_torch_distributions() -> None:
    gen = torch.Generator().manual_seed(1)
    mu = torch.randn(3, 4, 7, generator=gen)
    sigma = torch.rand(3, 4, 7, generator=gen) + 0.05
    edges = torch.rand(3, 4, 7, generator=gen) > 0.4
    w = torch.distributions.LogNormal(mu, sigma).sample()
    z = torch.where(edges, torch.log(w), torch.zeros_like(w))
    expected = (torch.distributions.LogNormal(mu, sigma).log_prob(w) * edges).sum((-2, -1))
    torch.testing.assert_close(bigcam_net.log_prob(z, mu, sigma, edges), expected)
    entropy = (torch.distributions.Normal(mu, sigma).entropy() * edges).sum((-2, -1))
    torch.testing.assert_close(bigcam_net.entropy(sigma, edges), entropy)
    # Off-edge values do not matter (infeasible edges are ignored).
    z2 = torch.where(edges, z, torch.full_like(z, 1e6))
    torch.testing.assert_close(bigcam_net.log_prob(z2, mu, sigma, edges), expected)


def test_sb3_policy_log_prob_matches_its_samples(net: BiGCAMNet) -> None:
    from mrta_plugins.bigcam.learned import BiGCAMActorCritic

    env = TrainingEnv(20, 4, action="bigraph")
    policy = BiGCAMActorCritic(
        env.observation_space, env.action_space, lambda _: 1e-4, arch=dict(net.arch)
    )
    policy.net.load_state_dict(net.state_dict())
    obs, _ = env.reset(seed=0)
    batch = {k: torch.as_tensor(v).unsqueeze(0) for k, v in obs.items()}
    torch.manual_seed(3)
    with torch.no_grad():
        actions, values, logp = policy(batch)
        values2, logp2, _ = policy.evaluate_actions(batch, actions)
        mu, sigma, _ = net(from_observation(batch))
    torch.testing.assert_close(logp, logp2)
    torch.testing.assert_close(values, values2)
    edges = torch.as_tensor(obs["bigraph_mask"]).bool().unsqueeze(0)
    w = torch.exp(actions.view(mu.shape))
    expected = (torch.distributions.LogNormal(mu, sigma).log_prob(w) * edges).sum((-2, -1))
    torch.testing.assert_close(logp, expected, rtol=1e-5, atol=1e-4)
    assert torch.all(actions.view(mu.shape)[~edges] == 0)
    with torch.no_grad():
        greedy, _, _ = policy(batch, deterministic=True)
    torch.testing.assert_close(greedy.view(mu.shape)[edges], (mu + sigma**2 / 2)[edges])


def test_a_per_edge_log_prob_is_the_summed_one_over_the_feasible_edges(net: BiGCAMNet) -> None:
    # log_prob="mean": PPO's ratio becomes the geometric mean of the per-edge ratios (the
    # summed log-density of thousands of edges moves by units per minibatch, docs/training.md).
    from mrta_plugins.bigcam.learned import BiGCAMActorCritic

    env = TrainingEnv(30, 6, action="bigraph")
    space = (env.observation_space, env.action_space, lambda _: 1e-4)
    summed = BiGCAMActorCritic(*space, arch=dict(net.arch))
    mean = BiGCAMActorCritic(*space, arch=dict(net.arch), log_prob="mean")
    summed.net.load_state_dict(net.state_dict())
    mean.net.load_state_dict(net.state_dict())
    obs, _ = env.reset(seed=0)
    batch = {k: torch.as_tensor(v).unsqueeze(0) for k, v in obs.items()}
    torch.manual_seed(3)
    with torch.no_grad():
        actions, _, logp_sum = summed(batch)
        _, logp_sum2, ent_sum = summed.evaluate_actions(batch, actions)
        _, logp_mean, ent_mean = mean.evaluate_actions(batch, actions)
    n_edges = int(obs["bigraph_mask"].sum())
    assert n_edges > 1
    torch.testing.assert_close(logp_sum, logp_sum2)
    torch.testing.assert_close(logp_mean, logp_sum / n_edges)
    torch.testing.assert_close(ent_mean, ent_sum / n_edges)
    assert mean._get_constructor_parameters()["log_prob"] == "mean"
    with pytest.raises(ValueError, match="log_prob: 'max' must be"):
        BiGCAMActorCritic(*space, log_prob="max")


def test_epsilon_greedy_mixes_samples_and_means(net: BiGCAMNet) -> None:
    from mrta_plugins.bigcam.learned import BiGCAMActorCritic

    env = TrainingEnv(30, 6, action="bigraph")
    policy = BiGCAMActorCritic(
        env.observation_space,
        env.action_space,
        lambda _: 1e-4,
        arch=dict(net.arch),
        exploration="epsilon",
        epsilon=0.2,
    )
    policy.net.load_state_dict(net.state_dict())
    obs, _ = env.reset(seed=0)
    batch = {k: torch.as_tensor(v).unsqueeze(0) for k, v in obs.items()}
    torch.manual_seed(4)
    with torch.no_grad():
        actions, _, _ = policy(batch)
        greedy, _, _ = policy(batch, deterministic=True)
    edges = torch.as_tensor(obs["bigraph_mask"]).bool().flatten()
    sampled = (actions[0] != greedy[0])[edges].float().mean().item()
    assert 0.05 < sampled < 0.4  # about epsilon = 0.2 of the edges are sampled
    with pytest.raises(ValueError, match="exploration"):
        BiGCAMActorCritic(
            env.observation_space, env.action_space, lambda _: 1e-4, exploration="boltzmann"
        )


def test_decider_exploration_samples_the_deciding_robots_row_alone(net: BiGCAMNet) -> None:
    # exploration="decider": the other robots' rows are their deterministic weights; the
    # log-probability is the LogNormal density over the decider's feasible edges, the same
    # when the action is scored again (PPO's ratio), and the entropy counts that row alone.
    from mrta_plugins.bigcam.learned import BiGCAMActorCritic

    env = TrainingEnv(30, 6, action="bigraph")
    space = (env.observation_space, env.action_space, lambda _: 1e-4)
    policy = BiGCAMActorCritic(*space, arch=dict(net.arch), exploration="decider")
    every = BiGCAMActorCritic(*space, arch=dict(net.arch))
    policy.net.load_state_dict(net.state_dict())
    every.net.load_state_dict(net.state_dict())
    obs, _ = env.reset(seed=1)
    for _ in range(5):  # a decision of another robot than the first
        obs, *_ = env.step(env.action_space.sample() * 0)
    batch = {k: torch.as_tensor(v).unsqueeze(0) for k, v in obs.items()}
    robot = int(obs["robot"])
    torch.manual_seed(5)
    with torch.no_grad():
        actions, _, logp = policy(batch)
        greedy, _, _ = policy(batch, deterministic=True)
        _, logp2, entropy = policy.evaluate_actions(batch, actions)
        _, _, entropy_all = every.evaluate_actions(batch, actions)
        mu, sigma, _ = net(from_observation(batch))
    edges = torch.as_tensor(obs["bigraph_mask"]).bool().unsqueeze(0)
    moved = (actions != greedy).view(mu.shape)
    assert moved[0, robot].any() and not moved[0, torch.arange(6) != robot].any()
    row = torch.zeros_like(edges)
    row[0, robot] = True
    w = torch.exp(actions.view(mu.shape))
    density = torch.distributions.LogNormal(mu, sigma).log_prob(w)
    torch.testing.assert_close(logp, (density * (edges & row)).sum((-2, -1)), rtol=1e-5, atol=1e-4)
    torch.testing.assert_close(logp, logp2)
    assert float(entropy.abs().sum()) < float(entropy_all.abs().sum())


@pytest.mark.parametrize("prior", ["none", "expert"])
def test_the_decider_row_alone_is_that_row_of_the_full_output(prior: str) -> None:
    # decider_row decodes one query instead of R: the same mu, sigma and value as the full
    # forward's row x.robot, in a batch of states with different deciders.
    torch.manual_seed(3)
    net = BiGCAMNet(hidden=16, heads=4, task_features=5, robot_features=8, prior=prior)
    for p in net.parameters():  # the prior's zero projections would hide a wrong row
        torch.nn.init.normal_(p, std=0.3)
    states = [from_state(s, r, observation="v1") for s, r in random_states(30, 5, 6, seed=8)]
    x = ModelInputs(*(torch.cat(parts) for parts in zip(*states, strict=True)))
    assert len(set(x.robot.tolist())) > 1
    with torch.no_grad():
        mu, sigma, value = net(x)
        mu_row, sigma_row, value_row = net.decider_row(x)
    rows = torch.arange(mu.shape[0])
    assert mu_row.shape == (mu.shape[0], 1, mu.shape[-1])
    torch.testing.assert_close(mu_row[:, 0], mu[rows, x.robot], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(sigma_row[:, 0], sigma[rows, x.robot], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(value_row, value)


def test_never_an_infeasible_choice_over_1000_states(model_path: Path) -> None:
    allocators = [
        Allocator("bigcam", checkpoint=str(model_path), check=True),
        Allocator(
            "bigcam", checkpoint=str(model_path), bigraph="nearest", peers=2, tasks=10, check=True
        ),
    ]
    n = 0
    for size in [(50, 6), (20, 3), (80, 12)]:
        for k, (state, robot) in enumerate(random_states(*size, count=334, seed=size[0])):
            allocator = allocators[k % 2]
            action = allocator.decide(state, robot)  # check=True raises on an infeasible one
            assert action == 0 or state.feasible[robot, action - 1]
            n += 1
    assert n >= 1000


def test_equivariance_under_task_and_robot_permutations(net: BiGCAMNet) -> None:
    gen = torch.Generator().manual_seed(6)
    for state, robot in random_states(40, 7, 4, seed=3):
        x = from_state(state, robot)
        with torch.no_grad():
            mu, sigma, value = net(x)
            perm_t = torch.randperm(40, generator=gen)
            mu_t, sigma_t, value_t = net(_permute(x, tasks=perm_t))
            perm_r = torch.randperm(7, generator=gen)
            mu_r, sigma_r, value_r = net(_permute(x, robots=perm_r))
        torch.testing.assert_close(mu_t, mu[:, :, perm_t], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(sigma_t, sigma[:, :, perm_t], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(mu_r, mu[:, perm_r], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(sigma_r, sigma[:, perm_r], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(value_t, value, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(value_r, value, rtol=1e-5, atol=1e-5)


def test_nearest_bigraph_keeps_the_decider_its_peers_and_near_tasks(net: BiGCAMNet) -> None:
    inc = BiGCAMIncentive(network=net, bigraph="nearest", peers=5, tasks=50)
    for state, robot in random_states(300, 40, 5, seed=11):
        robots, tasks = inc.nodes(state)
        assert robot in robots and robots.size <= 6 and tasks.size <= 50
        assert state.feasible[robots][:, tasks].any(0).all()
        here = state.robot_xy[robot]
        others = np.setdiff1d(np.flatnonzero(~state.robot_retired), robots)
        if others.size and robots.size == 6:
            far = np.linalg.norm(state.robot_xy[others] - here, axis=1).min()
            near = np.linalg.norm(state.robot_xy[robots] - here, axis=1).max()
            assert near <= far + 1e-12
        w = inc.weights(state)
        mask = np.zeros_like(state.feasible)
        mask[np.ix_(robots, tasks)] = True
        assert (w[~mask] == 0).all() and (w[mask & state.feasible] > 0).all()
    # On a bigraph no larger than 6 x 50, nearest is the full bigraph.
    full = BiGCAMIncentive(network=net)
    for state, _ in random_states(50, 6, 3, seed=12):
        np.testing.assert_allclose(inc.weights(state), full.weights(state), rtol=1e-5)


def test_env_applies_the_hungarian_match_of_the_weights() -> None:
    env = TrainingEnv(30, 5, action="bigraph")
    matcher = plugins.create("matcher", "hungarian")
    rng = np.random.default_rng(0)
    env.reset(seed=3)
    for _ in range(25):
        state = env.state
        z = rng.normal(size=(5, 30))
        weights = np.exp(z) * state.feasible
        task = matcher.match(weights)[state.robot]
        expected = 0 if task < 0 else task + 1
        assert env.task_action(z.ravel()) == expected
        _, _, terminated, _, info = env.step(z.ravel().astype(np.float32))
        assert info["task_action"] == expected and not info["invalid_action"]
        if terminated:
            break


def test_plugin_weights_equal_the_sb3_policys_deterministic_action(net: BiGCAMNet) -> None:
    from mrta_plugins.bigcam.learned import BiGCAMActorCritic

    env = TrainingEnv(25, 4, action="bigraph")
    policy = BiGCAMActorCritic(
        env.observation_space, env.action_space, lambda _: 1e-4, arch=dict(net.arch)
    )
    policy.net.load_state_dict(net.state_dict())
    inc = BiGCAMIncentive(network=net)
    obs, _ = env.reset(seed=5)
    for _ in range(20):
        action, _ = policy.predict(obs, deterministic=True)
        w_env = np.exp(action.reshape(4, 25)) * env.state.feasible
        np.testing.assert_allclose(inc.weights(env.state), w_env, rtol=1e-5)
        obs, _, terminated, _, _ = env.step(action)
        if terminated:
            break


def test_options_are_checked(net: BiGCAMNet) -> None:
    with pytest.raises(ValueError, match="bigraph"):
        BiGCAMIncentive(network=net, bigraph="half")
    with pytest.raises(ValueError, match="tasks"):
        BiGCAMIncentive(network=net, tasks=0)
    with pytest.raises(ValueError, match="greedy"):
        BiGCAMIncentive(network=net, greedy="mode")
    sampled = Allocator(incentive=BiGCAMIncentive(network=net, sample=True))
    episode = sampled.run(generate_scenario(20, 3, seed=1), seed=3)
    again = sampled.run(generate_scenario(20, 3, seed=1), seed=3)
    assert episode.decisions == again.decisions  # sampled with the episode's generator
    with pytest.raises(ValueError, match="units: 'km' must be 'auto' or one of paper, scenario"):
        BiGCAMIncentive(network=net, units="km")
    with pytest.raises(ValueError, match="scale-free already"):  # the shipped model reads v1
        Allocator("bigcam", units="scenario")


def test_units_scenario_weights_a_scenario_in_any_units_alike(net: BiGCAMNet) -> None:
    # The same weights decision after decision (robots side by side at the depot tie, so the
    # matching of float-close weights may break ties apart: the weights are what is compared).
    base = generate_scenario(30, 4, seed=6)
    other = in_other_units(base, 40.0, 3.0, 5)
    scaled, plain = BiGCAMIncentive(network=net, units="scenario"), BiGCAMIncentive(network=net)
    problem, expert = CollectiveTransport(), Allocator("bigmrta")
    a, b = problem.reset(base), problem.reset(other)
    assert not np.allclose(plain.weights(a), plain.weights(b), rtol=1e-3)
    steps = 0
    for (robot, _), _ in zip(problem.decisions(a), problem.decisions(b), strict=True):
        np.testing.assert_allclose(scaled.weights(a), scaled.weights(b), rtol=1e-5, atol=1e-6)
        action = expert.decide(a, robot)
        problem.step(a, robot, action)
        problem.step(b, robot, action)
        steps += 1
    assert steps > 20


def test_a_v1_plugin_weights_equal_the_sb3_policys_on_variants() -> None:
    from mrta.rl.vecenv import BatchedEnv
    from mrta_plugins.bigcam.learned import BiGCAMActorCritic

    torch.manual_seed(4)
    v1 = BiGCAMNet(hidden=16, heads=2, task_features=5, robot_features=8).eval()
    variants = {"speed": (0.005, 0.015), "release_fraction": 0.5, "failure_fraction": 0.5}
    env = BatchedEnv(1, 25, 4, action="bigraph", generator=variants)
    policy = BiGCAMActorCritic(
        env.observation_space, env.action_space, lambda _: 1e-4, arch=dict(v1.arch)
    )
    policy.net.load_state_dict(v1.state_dict())
    inc = BiGCAMIncentive(network=v1)
    assert inc.observation == "v1"
    env.seed(5)
    obs = env.reset()
    for _ in range(30):
        action, _ = policy.predict(obs, deterministic=True)
        state = env.slots[0].state
        w_env = np.exp(action.reshape(4, 25)) * state.feasible
        np.testing.assert_allclose(inc.weights(state), w_env, rtol=1e-5)
        obs, _, _, _ = env.step(action)
    nearest = Allocator(incentive=BiGCAMIncentive(network=v1, bigraph="nearest", peers=2))
    assert 0.0 <= nearest.run(generate_scenario(30, 6, seed=3, **variants)).completion_rate <= 1


def test_the_expert_prior_starts_as_bigmrta_and_learns_residuals() -> None:
    from mrta_plugins.bigmrta import ExpertIncentive

    torch.manual_seed(6)
    prior = BiGCAMNet(hidden=16, heads=2, task_features=5, robot_features=8, prior="expert")
    assert prior.arch["prior"] == "expert"
    assert "prior" not in BiGCAMNet(hidden=16, heads=2).arch  # the paper's dict, unchanged
    inc = BiGCAMIncentive(network=prior.eval())
    for state, _ in random_states(40, 5, 3, seed=7):
        mu, sigma, edges = inc.distribution(state)
        assert np.ptp(sigma[edges]) == 0  # one sigma on every edge
        expert = ExpertIncentive(alpha="deadline").weights(state)
        on = edges & (expert > 0)
        ratio = inc.weights(state)[on] / expert[on]
        np.testing.assert_allclose(ratio, ratio[0], rtol=1e-5)  # the expert's, up to scale
    # Its gradients reach the score projections: PPO can move it off the expert.
    state = next(random_states(40, 5, 1, seed=8))[0]
    mu, sigma, _ = prior.train()(from_state(state, observation="v1"))
    (mu.sum() + sigma.sum()).backward()
    assert prior.mean_decoder.w_q.weight.grad.abs().sum() > 0
    assert prior.std_decoder.w_q.weight.grad.abs().sum() > 0
    # The option survives a checkpoint.
    back = BiGCAMNet(**prior.arch)
    assert back.prior == "expert" and back.arch == prior.arch


def test_the_expert_prior_is_checked() -> None:
    with pytest.raises(ValueError, match="prior = 'learned' must be one of none, expert"):
        BiGCAMNet(hidden=16, heads=2, task_features=5, robot_features=8, prior="learned")
    with pytest.raises(ValueError, match="prior = 'expert' reads observation v1"):
        BiGCAMNet(hidden=16, heads=2, prior="expert")
