"""The capam plugin and CapAMNet: shapes, masks, feasibility, equivariance, train/run parity."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from decision_states import in_other_units, random_states

from mrta import Allocator, generate_scenario
from mrta.nn.inputs import ModelInputs, from_observation, from_state
from mrta.rl.checkpoint import model_checkpoint, save_checkpoint
from mrta.rl.envs import TrainingEnv
from mrta_plugins.capam.incentive import CapAMIncentive
from mrta_plugins.capam.network import CapAMNet
from mrta_plugins.capam.policy import CapAMPolicy

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def net() -> CapAMNet:
    torch.manual_seed(0)
    return CapAMNet(hidden=16, heads=4).eval()


@pytest.fixture()
def model_path(net: CapAMNet, tmp_path: Path) -> Path:
    return save_checkpoint(tmp_path / "capam.pt", model_checkpoint(net))


@pytest.mark.parametrize("n_tasks,n_robots", [(5, 2), (50, 6), (120, 24)])
def test_log_probabilities_shape_and_mask(net: CapAMNet, n_tasks: int, n_robots: int) -> None:
    for state, robot in random_states(n_tasks, n_robots, 3, seed=n_tasks):
        logp = CapAMPolicy(network=net).log_probs(state, robot)
        assert logp.shape == (1 + n_tasks,)
        feasible = np.concatenate([[True], state.feasible[robot]])
        assert np.isfinite(logp[feasible]).all() and np.isneginf(logp[~feasible]).all()
        assert np.exp(logp[feasible]).sum() == pytest.approx(1.0, abs=1e-5)


def test_never_an_infeasible_choice_over_1000_states(model_path: Path) -> None:
    greedy = Allocator("capam", checkpoint=str(model_path), check=True)
    sampling = Allocator("capam", checkpoint=str(model_path), sample=True)
    sampling.reset(None, np.random.default_rng(0))
    n = 0
    for size in [(50, 6), (20, 3), (80, 12)]:
        for state, robot in random_states(*size, count=334, seed=size[0]):
            for allocator in (greedy, sampling):
                action = allocator.decide(state, robot)  # check=True raises if infeasible
                assert action == 0 or state.feasible[robot, action - 1]
            n += 1
    assert n >= 1000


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


def test_equivariance_under_task_and_robot_permutations(net: CapAMNet) -> None:
    gen = torch.Generator().manual_seed(5)
    for state, robot in random_states(40, 7, 4, seed=3):
        x = from_state(state, robot)
        with torch.no_grad():
            logp, value = net(x)
            perm_t = torch.randperm(40, generator=gen)
            logp_t, value_t = net(_permute(x, tasks=perm_t))
            perm_r = torch.randperm(7, generator=gen)
            logp_r, value_r = net(_permute(x, robots=perm_r))
        torch.testing.assert_close(logp_t[:, 1:], logp[:, 1:][:, perm_t], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(logp_t[:, 0], logp[:, 0], rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(logp_r, logp, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(value_t, value, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(value_r, value, rtol=1e-5, atol=1e-5)


def padded_batch() -> tuple[ModelInputs, tuple[TrainingEnv, TrainingEnv]]:
    """Two reset training envs padded to one batch (30 / 5 and 18 / 3 in 30 / 5), and the envs."""
    env = TrainingEnv(30, 5)
    small = TrainingEnv(30, 5)
    small.env = type(small.env)(18, 3, max_tasks=30, max_robots=5)
    obs = [env.reset(seed=1)[0], small.reset(seed=2)[0]]
    batch = {k: torch.as_tensor(np.stack([o[k] for o in obs])) for k in obs[0]}
    return from_observation(batch), (env, small)


def test_padded_batch_equals_single_states(net: CapAMNet) -> None:
    x, (env, small) = padded_batch()
    with torch.no_grad():
        logp, _ = net(x)
        for i, e in enumerate((env, small)):
            alone = CapAMPolicy(network=net).log_probs(e.state, e.state.robot)
            n = e.state.n_tasks
            got = logp[i, : n + 1].double().numpy()
            finite = np.isfinite(alone)
            np.testing.assert_allclose(got[finite], alone[finite], rtol=1e-5, atol=1e-5)
            assert torch.isneginf(logp[i, n + 1 :]).all()


def test_plugin_decides_as_the_trained_sb3_policy(net: CapAMNet) -> None:
    from mrta_plugins.capam.learned import CapAMActorCritic

    env = TrainingEnv(25, 4)
    policy = CapAMActorCritic(
        env.observation_space, env.action_space, lambda _: 1e-4, arch=dict(net.arch)
    )
    policy.net.load_state_dict(net.state_dict())
    plugin = CapAMPolicy(network=net)
    obs, _ = env.reset(seed=4)
    for _ in range(30):
        action, _ = policy.predict(obs, deterministic=True)
        assert int(action) == plugin.decide(env.state, env.state.robot)
        obs, _, terminated, _, _ = env.step(int(action))
        if terminated:
            break


def test_task_cache_gives_the_same_decisions(net: CapAMNet) -> None:
    scenario = generate_scenario(60, 8, seed=9)
    cached = Allocator(policy=CapAMPolicy(network=net)).run(scenario)
    fresh_policy = CapAMPolicy(network=net)
    original = fresh_policy.log_probs

    def uncached(state, robot):
        fresh_policy._tasks.clear()
        return original(state, robot)

    fresh_policy.log_probs = uncached
    fresh = Allocator(policy=fresh_policy).run(scenario)
    assert [d["action"] for d in cached.decisions] == [d["action"] for d in fresh.decisions]


def test_bad_options_are_value_errors(net: CapAMNet) -> None:
    with pytest.raises(ValueError, match="not a CapAMNet"):
        CapAMPolicy(network=torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match="threads"):
        CapAMPolicy(network=net, threads=0)
    with pytest.raises(ValueError, match="unknown option 'colour'; options: checkpoint"):
        Allocator("capam", colour="red")
    with pytest.raises(ValueError, match="sample"):  # typed by the factory's signature
        Allocator("capam", network=net, sample="False")


def test_units_scenario_plays_a_scenario_in_any_units_alike(net: CapAMNet) -> None:
    # A v0 network reads km, s and demand units as the paper's: in other units its decisions
    # change, unless it maps the scenario into the paper's scales first (units="scenario").
    base = generate_scenario(40, 5, seed=2)
    other = in_other_units(base, 60.0, 5.0, 20)

    def actions(policy: CapAMPolicy, scenario) -> list[int]:
        return [d["action"] for d in Allocator(policy=policy).run(scenario).decisions]

    scaled = CapAMPolicy(network=net, units="scenario")
    assert actions(scaled, base) == actions(scaled, other)
    assert actions(CapAMPolicy(network=net), base) != actions(CapAMPolicy(network=net), other)
    assert "units='scenario'" in repr(scaled)
    with pytest.raises(ValueError, match="units"):  # typed by the factory's signature
        Allocator("capam", network=net, units="km")
    v1 = CapAMNet(hidden=16, heads=4, task_features=5, robot_features=8)
    with pytest.raises(ValueError, match="scale-free already"):
        CapAMPolicy(network=v1, units="scenario")


def test_a_v1_plugin_decides_as_the_trained_sb3_policy_on_variants() -> None:
    # Observation v1 (docs/env.md) on a mixed fleet with releases and failures: the plugin's
    # features from the state are the batched training env's, and its decisions the policy's
    # (compacted batch, live tasks only).
    from mrta.rl.vecenv import BatchedEnv
    from mrta_plugins.capam.learned import CapAMActorCritic

    torch.manual_seed(3)
    v1 = CapAMNet(hidden=16, heads=2, task_features=5, robot_features=8).eval()
    assert v1.observation == "v1"
    variants = {"capacity": (3, 9), "release_fraction": 0.5, "failure_fraction": 0.5}
    env = BatchedEnv(1, 25, 4, generator=variants)
    policy = CapAMActorCritic(
        env.observation_space, env.action_space, lambda _: 1e-4, arch=dict(v1.arch)
    )
    policy.net.load_state_dict(v1.state_dict())
    plugin = CapAMPolicy(network=v1)
    env.seed(4)
    obs = env.reset()
    for _ in range(40):
        action, _ = policy.predict(obs, deterministic=True)
        state = env.slots[0].state
        assert int(action[0]) == plugin.decide(state, state.robot)
        obs, *_ = env.step(action)
    episode = Allocator(policy=plugin).run(generate_scenario(30, 5, seed=2, **variants))
    assert 0.0 <= episode.completion_rate <= 1.0


def test_the_expert_prior_starts_as_bigmrta_and_learns_residuals() -> None:
    # prior="expert": an untrained network's most probable action is BiG-MRTA's (alpha = H),
    # with probability sigmoid(2) at any size; the SB3 policy (compacted batches, padded
    # envs) decides the same; the gain and the pointer get gradients.
    from mrta.nn.prior import expert_actions
    from mrta.rl.vecenv import BatchedEnv
    from mrta_plugins.capam.learned import CapAMActorCritic

    torch.manual_seed(5)
    prior = CapAMNet(hidden=16, heads=2, task_features=5, robot_features=8, prior="expert")
    assert prior.arch["prior"] == "expert" and "prior" not in CapAMNet(hidden=16, heads=2).arch
    prior.eval()
    for n_tasks, n_robots in ((30, 4), (60, 12)):
        for state, _ in random_states(n_tasks, n_robots, 3, seed=n_tasks):
            x = from_state(state, observation="v1")
            with torch.no_grad():
                logp, _ = prior(x)
            expert = int(expert_actions(x)[0])
            assert int(logp.argmax()) == expert
            if expert:
                assert float(logp[0, expert].exp()) == pytest.approx(1 / (1 + np.exp(-2.0)))
    env = BatchedEnv(1, 25, 4, generator={"release_fraction": 0.5, "failure_fraction": 0.5})
    policy = CapAMActorCritic(
        env.observation_space, env.action_space, lambda _: 1e-4, arch=dict(prior.arch)
    )
    policy.net.load_state_dict(prior.state_dict())
    plugin = CapAMPolicy(network=prior)
    env.seed(2)
    obs = env.reset()
    for _ in range(30):
        action, _ = policy.predict(obs, deterministic=True)
        state = env.slots[0].state
        assert int(action[0]) == plugin.decide(state, state.robot)
        obs, *_ = env.step(action)
    state = next(random_states(30, 4, 1, seed=9))[0]
    logp, _ = prior.train()(from_state(state, observation="v1"))
    logp[0, torch.isfinite(logp[0])].sum().backward()
    assert prior.prior_gain.grad is not None and prior.decoder.w_q.weight.grad.abs().sum() > 0
    assert CapAMNet(**prior.arch).prior == "expert"


def test_the_expert_prior_is_checked() -> None:
    with pytest.raises(ValueError, match="prior = 'x' must be one of none, expert"):
        CapAMNet(hidden=16, heads=2, task_features=5, robot_features=8, prior="x")
    with pytest.raises(ValueError, match="prior = 'expert' reads observation v1"):
        CapAMNet(hidden=16, heads=2, prior="expert")


def _v1_networks() -> list[CapAMNet]:
    torch.manual_seed(6)
    v1 = CapAMNet(hidden=16, heads=2, task_features=5, robot_features=8).eval()
    prior = CapAMNet(hidden=16, heads=2, task_features=5, robot_features=8, prior="expert")
    return [v1, prior.eval()]


@pytest.mark.parametrize("kind", ["v0", "v1", "v1-prior"])
def test_matched_rows_are_every_robots_own_capam_distribution(net: CapAMNet, kind: str) -> None:
    # capam-matched reads every robot as the decider in one batched pass: row r is what
    # CapAMPolicy gives robot r deciding in the same state (float32 rounding apart).
    network = {"v0": net, "v1": _v1_networks()[0], "v1-prior": _v1_networks()[1]}[kind]
    variants = {} if kind == "v0" else {"capacity": (3, 9), "release_fraction": 0.5}
    incentive, policy = CapAMIncentive(network=network), CapAMPolicy(network=network)
    states = [s for s, _ in random_states(40, 6, 4, seed=11)]
    if variants:
        states = list(_states_met(generate_scenario(40, 6, seed=3, **variants), every=7))
    assert states
    for state in states:
        every = incentive.log_probs(state)
        assert every.shape == (state.n_robots, 1 + state.n_tasks)
        for robot in range(state.n_robots):
            own = policy.log_probs(state, robot)
            assert np.array_equal(np.isfinite(every[robot]), np.isfinite(own))
            finite = np.isfinite(own)
            assert np.allclose(every[robot, finite], own[finite], atol=1e-5)
        some = np.array([0, state.n_robots - 1])
        assert np.allclose(incentive.log_probs(state, some), every[some])


def test_matched_weights_are_probabilities_on_feasible_edges(net: CapAMNet) -> None:
    incentive = CapAMIncentive(network=net)
    for state, robot in random_states(50, 6, 5, seed=12):
        assert state.robot == robot
        weights = incentive.weights(state)
        logp = incentive.log_probs(state)[:, 1:]
        assert weights.shape == state.feasible.shape
        assert (weights[~state.feasible] == 0).all()
        rows = state.feasible.any(1)
        assert np.allclose(weights[rows], np.where(state.feasible, np.exp(logp), 0)[rows])
        assert ((weights >= 0) & (weights <= 1)).all()
        assert (weights.sum(1) <= 1 + 1e-6).all()
    # A decider with no feasible task goes to the depot whatever the weights: none computed.
    stuck = [
        s
        for s in _states_met(generate_scenario(50, 6, seed=12), every=1)
        if not s.feasible[s.robot].any() and s.feasible.any()
    ]
    assert stuck
    assert not incentive.weights(stuck[0]).any()


def _states_met(scenario, every: int, limit: int = 200):
    """Copies of the decision states of a Feas-Rnd episode of ``scenario``, one in ``every``."""
    import copy

    from mrta import CollectiveTransport

    problem, rng = CollectiveTransport(), np.random.default_rng(0)
    state = problem.reset(scenario)
    for n, (robot, _) in enumerate(problem.decisions(state)):
        if n >= limit:
            return
        if n % every == 0:
            yield copy.deepcopy(state)
        feasible = np.flatnonzero(state.feasible[robot])
        problem.step(state, robot, int(rng.choice(feasible)) + 1 if feasible.size else 0)


def test_capam_matched_plays_episodes_and_is_deterministic(net: CapAMNet) -> None:
    # The decider takes its task in the hungarian matching of the weights (check=True
    # validates every weight, matching and action); plain and with every variant.
    for variants in ({}, {"capacity": (3, 9), "release_fraction": 0.5, "failure_fraction": 0.5}):
        scenario = generate_scenario(40, 6, seed=4, **variants)
        first = Allocator("capam-matched", network=net).run(scenario)
        again = Allocator("capam-matched", network=net).run(scenario)
        assert first.decisions == again.decisions
        assert 0.0 < first.completion_rate <= 1.0
    allocator = Allocator("capam-matched", network=net)
    assert allocator.incentive.label == "CapAM (matched)" and allocator.unmatched == "best"
    waits = Allocator("capam-matched", network=net, unmatched="depot")
    from scipy.optimize import linear_sum_assignment

    seen = {"matched": 0, "unmatched": 0}
    for state, robot in random_states(30, 8, 40, seed=8):
        weights = allocator.weights(state)
        rows, cols = linear_sum_assignment(weights, maximize=True)
        task = dict(zip(rows.tolist(), cols.tolist(), strict=True)).get(robot)
        action = allocator.decide(state, robot)
        if task is not None and weights[robot, task] > 0:  # matched: its matched task (or a tie)
            seen["matched"] += 1
            assert weights[robot, action - 1] == pytest.approx(weights[robot, task])
            assert waits.decide(state, robot) == action
        else:  # unmatched: its own most probable task ("best"), or the depot ("depot")
            seen["unmatched"] += 1
            assert action == 1 + int(np.argmax(weights[robot]))
            assert waits.decide(state, robot) == 0
    assert seen["matched"] and seen["unmatched"]


def test_capam_matched_bad_options_are_value_errors(net: CapAMNet) -> None:
    with pytest.raises(ValueError, match="not a CapAMNet"):
        CapAMIncentive(network=torch.nn.Linear(2, 2))
    with pytest.raises(ValueError, match="threads"):
        CapAMIncentive(network=net, threads=0)
    with pytest.raises(ValueError, match="units"):
        Allocator("capam-matched", network=net, units="km")
    with pytest.raises(ValueError, match="unknown option 'sample'"):
        Allocator("capam-matched", sample=True)
    with pytest.raises(ValueError, match="unmatched: 'wait' must be one of depot, best"):
        CapAMIncentive(network=net, unmatched="wait")
    with pytest.raises(ValueError, match="unmatched"):  # typed by the factory's signature
        Allocator("capam-matched", network=net, unmatched="wait")
    v1 = _v1_networks()[0]
    with pytest.raises(ValueError, match="scale-free already"):
        CapAMIncentive(network=v1, units="scenario")
    assert "units='scenario'" in repr(CapAMIncentive(network=net, units="scenario"))


def test_capam_matched_plays_the_model_it_was_validated_with() -> None:
    # capam-matched's default is the shipped CapAM (`default`, validated under the matching in
    # session 27); checkpoint= picks any other, such as `ft` (its default of sessions 10-26).
    from mrta.rl.checkpoint import load_checkpoint, shipped_models
    from mrta_plugins.capam.incentive import MATCHED_MODEL

    shipped = shipped_models("mrta_plugins.capam")
    assert {"default", MATCHED_MODEL} <= set(shipped)
    assert MATCHED_MODEL == "default"
    for checkpoint, name in [(None, MATCHED_MODEL), ("ft", "ft")]:
        played = CapAMIncentive(checkpoint).net.state_dict()
        saved = load_checkpoint(shipped[name]).weights
        assert all(torch.equal(played[k], saved[k]) for k in saved), (checkpoint, name)
    policy = CapAMPolicy().net.state_dict()
    default = load_checkpoint(shipped["default"]).weights
    assert all(torch.equal(policy[k], default[k]) for k in default)


def test_the_distance_prior_favours_near_tasks_in_any_units() -> None:
    # distance_prior=g: the task logits get -g log(d / mean d) over the decider's feasible
    # tasks (a learned gain starting at g). At g = 0 the network decides exactly as without;
    # a larger gain moves probability to nearer tasks; the bias is the same in any units;
    # every robot's row of the matched pass is its own decision.
    from mrta_plugins.capam.network import distance_bias

    torch.manual_seed(3)
    plain = CapAMNet(hidden=16, heads=4).eval()
    assert "distance_prior" not in plain.arch and "distance_gain" not in plain.state_dict()
    near = CapAMNet(hidden=16, heads=4, distance_prior=0.0).eval()
    assert near.arch["distance_prior"] == 0.0
    missing = near.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert missing == ["distance_gain"]
    for state, robot in random_states(40, 6, 6, seed=21):
        x = from_state(state, robot)
        with torch.no_grad():
            base, _ = plain(x)
            assert torch.equal(near(x)[0], base)  # g = 0: bit for bit
            near.distance_gain.fill_(3.0)
            tilted, _ = near(x)
            near.distance_gain.fill_(0.0)
        feasible = np.flatnonzero(state.feasible[robot])
        if feasible.size < 2:
            continue
        d = state.dist[state.robot_node[robot], feasible + 1]
        closest, farthest = feasible[np.argmin(d)] + 1, feasible[np.argmax(d)] + 1
        gap = (tilted[0, closest] - tilted[0, farthest]) - (base[0, closest] - base[0, farthest])
        assert gap > 0
        assert torch.isneginf(tilted[0, 1:][~torch.tensor(state.feasible[robot])]).all()
    xy, robot_xy = torch.rand(3, 9, 2), torch.rand(3, 2)
    feasible = torch.rand(3, 9) < 0.7
    gain = torch.tensor(2.0)
    bias = distance_bias(robot_xy, xy, feasible, gain)
    scaled = distance_bias(250.0 * robot_xy, 250.0 * xy, feasible, gain)
    assert torch.allclose(scaled, bias, atol=1e-5)  # float32 rounding apart
    everywhere = torch.ones(4, dtype=torch.bool)
    at_robot = distance_bias(torch.zeros(2), torch.zeros(4, 2), everywhere, gain)
    assert torch.equal(at_robot, torch.zeros(4))  # every task where the robot is: no bias
    with torch.no_grad():
        near.distance_gain.fill_(2.0)
    incentive, policy = CapAMIncentive(network=near), CapAMPolicy(network=near)
    for state, _ in random_states(40, 6, 3, seed=22):
        every = incentive.log_probs(state)
        for robot in range(state.n_robots):
            own = policy.log_probs(state, robot)
            finite = np.isfinite(own)
            assert np.allclose(every[robot, finite], own[finite], atol=1e-5)
    logp, _ = near.train()(from_state(*next(random_states(30, 4, 1, seed=23))))
    logp[torch.isfinite(logp)].sum().backward()
    assert near.distance_gain.grad is not None and near.distance_gain.grad != 0
    for bad in (-1.0, 101.0, True, "2"):
        with pytest.raises(ValueError, match="distance_prior"):
            CapAMNet(hidden=16, heads=4, distance_prior=bad)  # type: ignore[arg-type]


def grafted(source: CapAMNet, **arch: float) -> tuple[CapAMNet, list[str]]:
    """A small CapAMNet with the opt-in ``arch`` keys, filled with ``source``'s weights; and
    the weights it has that ``source`` lacks (what a graft adds)."""
    net = CapAMNet(hidden=16, heads=4, **arch).eval()  # type: ignore[arg-type]
    return net, sorted(net.load_state_dict(source.state_dict(), strict=False).missing_keys)


def test_the_distance_head_makes_the_gain_depend_on_the_state() -> None:
    # distance_head=K: the decider's gain is distance_gain * exp(K * w . context), the head w
    # starting at zero: a fresh head decides bit for bit as the network without it; a trained
    # head gives each state (and each robot of the matched pass) its own gain; gradients reach
    # the head; the head needs the prior and a scale in (0, 100].
    torch.manual_seed(5)
    prior = CapAMNet(hidden=16, heads=4, distance_prior=2.0).eval()
    head, missing = grafted(prior, distance_prior=2.0, distance_head=1.0)
    assert head.arch["distance_head"] == 1.0 and "distance_head" not in prior.arch
    assert missing == ["distance_head.bias", "distance_head.weight"]
    states = list(random_states(40, 6, 6, seed=31))
    for state, robot in states:
        x = from_state(state, robot)
        with torch.no_grad():
            assert torch.equal(head(x)[0], prior(x)[0])  # a fresh head: bit for bit
    with torch.no_grad():
        head.distance_head.weight.normal_(0.0, 1.0)
    gains = []
    for state, robot in states:
        x = from_state(state, robot)
        feasible = state.feasible[robot]
        if feasible.sum() < 2:
            continue
        with torch.no_grad():
            logp, _ = head(x)
            base, _ = prior(x)
        # the head only rescales the prior's bias: the log-probability gaps between two
        # feasible tasks move by (gain - 2) * the bias gap, whatever the gain
        d = state.dist[state.robot_node[robot], np.flatnonzero(feasible) + 1]
        i, j = np.flatnonzero(feasible)[[np.argmin(d), np.argmax(d)]] + 1
        if d.max() <= d.min() * 1.01:
            continue
        moved = float((logp[0, i] - logp[0, j]) - (base[0, i] - base[0, j]))
        gains.append(2.0 + moved / float(np.log(d.max() / d.min())))
    assert len(gains) >= 3 and np.ptp(gains) > 1e-3 and min(gains) > 0  # one gain per state
    incentive, policy = CapAMIncentive(network=head), CapAMPolicy(network=head)
    for state, _ in states[:3]:
        every = incentive.log_probs(state)
        for robot in range(state.n_robots):
            own = policy.log_probs(state, robot)
            finite = np.isfinite(own)
            assert np.allclose(every[robot, finite], own[finite], atol=1e-5)
    logp, _ = head.train()(from_state(*states[0]))
    logp[torch.isfinite(logp)].sum().backward()
    grad = head.distance_head.weight.grad
    assert grad is not None and grad.abs().sum() > 0
    with pytest.raises(ValueError, match="needs distance_prior"):
        CapAMNet(hidden=16, heads=4, distance_head=1.0)
    for bad in (0.0, -1.0, 101.0, True, "1"):
        with pytest.raises(ValueError, match="distance_head"):
            CapAMNet(hidden=16, heads=4, distance_prior=1.0, distance_head=bad)  # type: ignore[arg-type]


def test_the_peer_share_is_the_deciders_share_of_each_task() -> None:
    # peer_share=b: the decider's task log-probabilities get b * log(p_d(i) / sum_r p_r(i)),
    # every robot read as the decider (the matched pass): b = 0 decides as the network without
    # it; the result equals that formula computed from the plain network's rows; a padded batch
    # equals its states alone; the gain is learned (a finite gradient, even with padding);
    # bad gains are refused, naming the key.
    torch.manual_seed(7)
    plain = CapAMNet(hidden=16, heads=4, distance_prior=2.0).eval()
    shared, missing = grafted(plain, distance_prior=2.0, peer_share=0.0)
    assert shared.arch["peer_share"] == 0.0 and "peer_share" not in plain.arch
    assert missing == ["peer_gain"]
    states = list(random_states(40, 6, 6, seed=41))
    for state, robot in states:
        x = from_state(state, robot)
        with torch.no_grad():
            base, zero = plain(x)[0], shared(x)[0]
        assert torch.equal(torch.isfinite(base), torch.isfinite(zero))
        torch.testing.assert_close(zero, base, rtol=1e-5, atol=1e-5)  # b = 0
        assert int(zero.argmax()) == int(base.argmax())
    with torch.no_grad():
        shared.peer_gain.fill_(1.5)
    incentive, policy = CapAMIncentive(network=plain), CapAMPolicy(network=shared)
    contested = 0
    for state, robot in states:
        own = policy.log_probs(state, robot)
        every = incentive.log_probs(state)[:, 1:]  # (R, T): the plain rows
        with np.errstate(divide="ignore", invalid="ignore"):
            p = np.exp(every)
            share = np.log(p[robot] / p.sum(0))
        tasks = every[robot]
        logits = np.concatenate([[incentive.log_probs(state, [robot])[0, 0]], tasks])
        feasible = np.isfinite(tasks)
        logits[1:][feasible] += 1.5 * share[feasible]
        expected = logits - np.logaddexp.reduce(logits[np.isfinite(logits)])
        assert np.array_equal(np.isfinite(own), np.isfinite(expected))
        finite = np.isfinite(own)
        np.testing.assert_allclose(own[finite], expected[finite], rtol=1e-4, atol=1e-4)
        contested += int((share[feasible] < -0.1).any())
    assert contested >= 3  # the formula was checked where it moves the logits
    x, envs = padded_batch()
    with torch.no_grad():
        logp, _ = shared(x)
    for i, e in enumerate(envs):
        alone = policy.log_probs(e.state, e.state.robot)
        finite = np.isfinite(alone)
        got = logp[i, : e.state.n_tasks + 1].double().numpy()
        np.testing.assert_allclose(got[finite], alone[finite], rtol=1e-5, atol=1e-5)
    logp, _ = shared.train()(x)
    logp[torch.isfinite(logp)].sum().backward()
    grad = shared.peer_gain.grad
    assert grad is not None and torch.isfinite(grad) and grad != 0
    assert all(torch.isfinite(w.grad).all() for w in shared.parameters() if w.grad is not None)
    for bad in (-1.0, 11.0, True, "1"):
        with pytest.raises(ValueError, match="peer_share"):
            CapAMNet(hidden=16, heads=4, peer_share=bad)  # type: ignore[arg-type]


def test_capam_matched_reads_the_plain_rows_of_a_peer_share_network() -> None:
    # The shipped CapAM has the peer share (session 28); the matched incentive weights edges
    # with every robot's plain distribution (the matching does the share's work), so it
    # plays exactly as with the same network before its graft (dp106k), while CapAM alone
    # decides with the share.
    shared, plain = CapAMIncentive(), CapAMIncentive("dp106k")
    assert shared.net.peer_share and not plain.net.peer_share
    moved = 0
    for state, robot in random_states(40, 6, 4, seed=51):
        np.testing.assert_array_equal(shared.weights(state), plain.weights(state))
        alone = CapAMPolicy().log_probs(state, robot)
        before = CapAMPolicy("dp106k").log_probs(state, robot)
        moved += int(not np.allclose(alone, before, equal_nan=True))
    assert moved >= 1


def test_the_expert_bonus_moves_capam_toward_bigmrta(net: CapAMNet, tmp_path: Path) -> None:
    from mrta.rl.checkpoint import decision_settings, load_checkpoint
    from mrta_plugins.capam.policy import with_bonus

    scenario = generate_scenario(30, 4, seed=4)
    plain = Allocator(policy=CapAMPolicy(network=net)).run(scenario)
    expert = Allocator("bigmrta").run(scenario)
    assert plain.decisions != expert.decisions  # the untrained network is not the expert
    runs = {
        b: Allocator(policy=CapAMPolicy(network=net, expert_bonus=b)).run(scenario)
        for b in (0.0, 1000.0)
    }
    assert runs[0.0].decisions == plain.decisions  # 0: the network alone
    # a bonus beyond any log-probability gap: BiG-MRTA's action at every decision
    assert [d["action"] for d in runs[1000.0].decisions] == [d["action"] for d in expert.decisions]
    # the bonus is renormalised: log-probabilities still, the infeasible ones -inf
    logp = np.array([np.log(0.5), np.log(0.25), np.log(0.25), -np.inf])
    boosted = with_bonus(logp, 2, np.log(3.0))
    assert np.allclose(np.exp(boosted), [1 / 3, 1 / 6, 1 / 2, 0.0])
    assert with_bonus(logp, 3, 5.0) is logp  # an infeasible action changes nothing
    # a checkpoint records it (no weights); the plugin option overrides it
    path = save_checkpoint(tmp_path / "bonus.pt", model_checkpoint(net))
    checkpoint = load_checkpoint(path)
    checkpoint.training["decision"] = {"expert_bonus": 1000}
    recorded = save_checkpoint(tmp_path / "recorded.pt", checkpoint)
    assert decision_settings(load_checkpoint(recorded)) == {"expert_bonus": 1000.0}
    policy = CapAMPolicy(recorded)
    assert policy.expert_bonus == 1000.0 and "expert_bonus=1000" in repr(policy)
    assert Allocator("capam", checkpoint=str(recorded)).run(scenario).decisions == (
        runs[1000.0].decisions
    )
    overruled = Allocator("capam", checkpoint=str(recorded), expert_bonus=0).run(scenario)
    assert overruled.decisions == plain.decisions
    assert CapAMPolicy(path).expert_bonus == 0.0  # a file without it: the network alone


def test_the_trip_gate_applies_the_bonus_only_where_a_payload_holds_many_tasks(
    net: CapAMNet, tmp_path: Path
) -> None:
    from types import SimpleNamespace

    from mrta import CollectiveTransport
    from mrta.rl.checkpoint import decision_settings, load_checkpoint
    from mrta_plugins.capam.policy import trip_tasks

    # trip_tasks: the decider's C_max over the mean demand of the released tasks, online
    scenario = generate_scenario(40, 4, seed=6, capacity=(3, 9), release_fraction=0.5)
    state = CollectiveTransport().reset(scenario)
    released = scenario.demand[state.task_released]
    assert 0 < released.size < scenario.n_tasks  # some tasks are not known yet
    for robot in range(scenario.n_robots):
        want = scenario.robot_capacity[robot] / released.mean()
        assert trip_tasks(state, robot) == pytest.approx(want)
    none_known = SimpleNamespace(scenario=scenario, task_released=np.zeros(40, dtype=bool))
    assert trip_tasks(none_known, 0) == float("inf")  # type: ignore[arg-type]
    # a paper scenario (payload 6, demand 1-10: about one task a trip) and the same tasks with
    # a payload of 60 (about ten a trip): with the gate at 3, the bonus plays BiG-MRTA only
    # on the second; with the gate at 0 (the default) on both
    short = generate_scenario(30, 4, seed=4)
    long = generate_scenario(30, 4, seed=4, capacity=60, range=12.0)
    for s, gated in ((short, False), (long, True)):
        plain = Allocator(policy=CapAMPolicy(network=net)).run(s).decisions
        expert = [d["action"] for d in Allocator("bigmrta").run(s).decisions]
        assert [d["action"] for d in plain] != expert
        always = CapAMPolicy(network=net, expert_bonus=1000)
        assert [d["action"] for d in Allocator(policy=always).run(s).decisions] == expert
        gate = CapAMPolicy(network=net, expert_bonus=1000, expert_bonus_min_trip=3)
        played = Allocator(policy=gate).run(s).decisions
        assert [d["action"] for d in played] == (expert if gated else [d["action"] for d in plain])
    # a checkpoint records the gate beside the bonus; the options override either
    checkpoint = load_checkpoint(save_checkpoint(tmp_path / "g.pt", model_checkpoint(net)))
    checkpoint.training["decision"] = {"expert_bonus": 1000, "expert_bonus_min_trip": 3}
    path = save_checkpoint(tmp_path / "gated.pt", checkpoint)
    assert decision_settings(load_checkpoint(path))["expert_bonus_min_trip"] == 3.0
    policy = CapAMPolicy(path)
    assert policy.expert_bonus_min_trip == 3.0 and "expert_bonus_min_trip=3" in repr(policy)
    assert Allocator("capam", checkpoint=str(path)).run(short).decisions == (
        Allocator(policy=CapAMPolicy(network=net)).run(short).decisions
    )
    ungated = Allocator("capam", checkpoint=str(path), expert_bonus_min_trip=0).run(short)
    assert [d["action"] for d in ungated.decisions] == [
        d["action"] for d in Allocator("bigmrta").run(short).decisions
    ]
    for bad in (-1, "3", True, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="expert_bonus_min_trip"):
            CapAMPolicy(network=net, expert_bonus_min_trip=bad)  # type: ignore[arg-type]


def test_the_shipped_gate_leaves_the_paper_and_the_suites_alone() -> None:
    # the shipped file records expert_bonus=8 behind expert_bonus_min_trip=3: on the paper's
    # and the variant suites' scenarios (a trip of one or two tasks) it plays the network's
    # decisions, on the routes suite's (about eleven) BiG-MRTA's action gets the bonus
    from mrta.bench.suites import SUITES, VARIANT_SUITES

    shipped = CapAMPolicy()
    assert (shipped.expert_bonus, shipped.expert_bonus_min_trip) == (8.0, 3.0)
    for name in ("paper", *VARIANT_SUITES):
        s = generate_scenario(30, 4, seed=7, **SUITES[name].generator)
        gated = Allocator("capam").run(s).decisions
        assert gated == Allocator("capam", expert_bonus=0).run(s).decisions, name
    route = generate_scenario(30, 3, seed=7, **SUITES["routes"].generator)
    gated = Allocator("capam").run(route).decisions
    assert gated == Allocator("capam", expert_bonus_min_trip=0).run(route).decisions
    assert gated != Allocator("capam", expert_bonus=0).run(route).decisions


def test_a_bad_expert_bonus_is_a_value_error(net: CapAMNet, tmp_path: Path) -> None:
    from mrta.rl.checkpoint import load_checkpoint

    for bad in (-1, 1e4, "8", True, float("nan")):
        with pytest.raises(ValueError, match="expert_bonus"):
            CapAMPolicy(network=net, expert_bonus=bad)  # type: ignore[arg-type]
    checkpoint = load_checkpoint(save_checkpoint(tmp_path / "a.pt", model_checkpoint(net)))
    for bad_setting in ({"expert_bonus": "high"}, {"expert_bonus": None}, [8]):
        checkpoint.training["decision"] = bad_setting
        path = save_checkpoint(tmp_path / "bad.pt", checkpoint)
        with pytest.raises(ValueError, match=r"training\.decision"):
            CapAMPolicy(path)
