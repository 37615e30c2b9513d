"""A learned incentive that lives outside the core: registered through the registry, trained by
``mrta train`` (the library and the command), saved, loaded back and played by the Allocator,
with no edit to mrta. The whole plugin is this file (docs/learned.md, "Adding a learned
model")."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("stable_baselines3")

from decision_states import decision_state
from torch import nn

from mrta import Allocator, generate_scenario, plugins
from mrta.cli import main
from mrta.hookspecs import hookimpl
from mrta.interfaces import IncentiveModel, TransportState
from mrta.nn.inputs import ModelInputs, from_observation, from_state, task_node_features
from mrta.rl import train as training
from mrta.rl.checkpoint import load_checkpoint, load_network, resolve_checkpoint
from mrta.rl.expert import ExpertBatch, expert_log_weights
from mrta.rl.learned import LearnedModel, check_architecture
from mrta.rl.policies import NetworkPolicy

torch.set_num_threads(1)


# ---- the plugin: a network, its SB3 policy, its incentive -------------------------------------
class TinyNet(nn.Module):
    """log W_ri = a task score (an MLP of the task's features) + a robot score; one learned
    sigma; the value from the mean task embedding."""

    def __init__(self, width: int = 8) -> None:
        super().__init__()
        self.arch = {"width": width}
        check_architecture("tiny", self.arch, {"width": (1, 256)})
        self.task = nn.Sequential(nn.Linear(4, width), nn.Tanh())
        self.task_score = nn.Linear(width, 1)
        self.robot_score = nn.Linear(5, 1)
        self.log_sigma = nn.Parameter(torch.tensor(-1.0))
        self.value = nn.Linear(width + 1, 1)

    def forward(self, x: ModelInputs) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(B, R, T) mu and sigma of log W, and (B,) values."""
        h = self.task(task_node_features(x))  # (B, T, width)
        mu = self.task_score(h).squeeze(-1).unsqueeze(1) + self.robot_score(x.robot_features)
        sigma = self.log_sigma.exp().expand_as(mu)
        pooled = (h * x.task_mask.unsqueeze(-1)).sum(1) / x.task_mask.sum(1, keepdim=True).clamp(1)
        return mu, sigma, self.value(torch.cat([pooled, x.time], -1)).squeeze(-1)


def edges(x: ModelInputs) -> torch.Tensor:
    return x.bigraph_mask & x.task_mask.unsqueeze(1) & x.robot_mask.unsqueeze(-1)


def log_density(z: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, e: torch.Tensor):
    z = torch.where(e, z, mu)
    normal = -0.5 * ((z - mu) / sigma) ** 2 - torch.log(sigma) - 0.5 * math.log(2 * math.pi)
    return (normal * e).sum((-2, -1))


class TinyActorCritic(NetworkPolicy):
    """A Normal policy over the feasible edges' log-weights (the "bigraph" action)."""

    network_class = TinyNet

    def _evaluate(self, obs: Any) -> tuple[torch.Tensor, ...]:
        x = from_observation(obs)
        mu, sigma, value = self.net(x)
        return mu, sigma, edges(x), value

    def forward(self, obs: Any, deterministic: bool = False):
        mu, sigma, e, value = self._evaluate(obs)
        z = mu if deterministic else mu + sigma * torch.randn_like(mu)
        z = z.masked_fill(~e, 0.0)
        return z.flatten(1), value.unsqueeze(-1), log_density(z, mu, sigma, e)

    def evaluate_actions(self, obs: Any, actions: torch.Tensor):
        mu, sigma, e, value = self._evaluate(obs)
        entropy = ((0.5 + 0.5 * math.log(2 * math.pi) + torch.log(sigma)) * e).sum((-2, -1))
        return value.unsqueeze(-1), log_density(actions.reshape(mu.shape), mu, sigma, e), entropy


def imitation(net: nn.Module, batch: ExpertBatch) -> tuple[torch.Tensor, torch.Tensor]:
    mu, _, value = net(batch.inputs)
    m = edges(batch.inputs).float()
    loss = (((mu - expert_log_weights(batch)) ** 2) * m).sum() / m.sum().clamp_min(1.0)
    return loss, value


def greedy(net: nn.Module, x: ModelInputs) -> torch.Tensor:
    mu, _, _ = net(x)
    return torch.exp(mu) * edges(x)


class TinyIncentive(IncentiveModel[TransportState]):
    """Plays a trained TinyNet: W = exp(mu) on the feasible edges."""

    def __init__(self, checkpoint: str | None = None) -> None:
        if checkpoint is None:
            raise ValueError("checkpoint: tiny ships no model; train one with `mrta train tiny`")
        # network=None: the checkpoint's model name picks the network, through the registry.
        self.net, _ = load_network(resolve_checkpoint("tiny", checkpoint), "tiny")

    def weights(self, state: TransportState) -> np.ndarray:
        with torch.inference_mode():
            mu, _, _ = self.net(from_state(state))
        return np.where(state.feasible, np.exp(mu[0].double().numpy()), 0.0)


class TinyPlugin:
    """The plugin object, as a third party's module would be."""

    @staticmethod
    @hookimpl
    def register_learned(register):
        register(
            "tiny",
            lambda: LearnedModel(
                network=TinyNet,
                policy=TinyActorCritic,
                action="bigraph",
                imitation=imitation,
                greedy=greedy,
                arch={"width": 8},
                description="a tiny learned incentive for the tests",
            ),
        )

    @staticmethod
    @hookimpl
    def register_incentives(register):
        register("tiny", TinyIncentive)


@pytest.fixture
def with_tiny(monkeypatch: pytest.MonkeyPatch) -> plugins.Registry:
    registry = plugins.load_registry()
    registry.add_plugin(TinyPlugin, "tiny-plugin", "tiny-package", "0.1")
    monkeypatch.setattr(plugins, "_registry", registry)
    return registry


# ---- the proof ----------------------------------------------------------------------------
def _config(out: Path, **changes: Any) -> training.TrainConfig:
    options: dict[str, Any] = {
        "model": "tiny",
        "out": str(out),
        "tasks": 12,
        "robots": 3,
        "steps": 256,
        "n_steps": 128,
        "batch_size": 64,
        "micro_batch": 64,
        "epochs": 2,
        "lr": 1e-3,
        "milestones": (),
        "threads": 1,
    }
    options.update(changes)
    return training.TrainConfig(**options)


def test_a_third_party_learned_incentive_trains_saves_loads_and_plays(
    with_tiny: plugins.Registry, tmp_path: Path
) -> None:
    result = training.train(
        _config(tmp_path / "run", init_from_expert=True, expert_episodes=4, expert_epochs=2),
        progress=False,
        log=lambda s: None,
    )
    assert result.steps == 256 and result.warm_start is not None
    assert 0.0 <= result.warm_start["agreement"] <= 1.0
    saved = load_checkpoint(result.model_path, "tiny")
    assert saved.model == "tiny" and saved.arch == {"width": 8} and saved.resume is None
    rows = training.read_curve(result.curve_path)
    assert [r["timesteps"] for r in rows] == [128, 256]
    assert all(0.0 <= r["completion_mean"] <= 1.0 for r in rows)

    allocator = Allocator("tiny", checkpoint=str(tmp_path / "run"))  # the run folder: model.pt
    scenario = generate_scenario(12, 3, seed=5)
    episode = allocator.run(scenario)
    assert 0.0 < episode.completion_rate <= 1.0 and episode.policy_calls > 0
    assert episode.decisions == allocator.run(scenario).decisions  # deterministic
    state = decision_state(scenario)
    w = allocator.incentive.weights(state)
    assert (w[state.feasible] > 0).all() and (w[~state.feasible] == 0).all()

    # Resumable like the built-ins.
    resumed = training.resume(tmp_path / "run", steps=384, progress=False, log=lambda s: None)
    assert resumed.steps == 384


def test_mrta_train_takes_any_registered_learned_model(
    with_tiny: plugins.Registry, tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "cli"
    argv = ["train", "tiny", "--tasks", "10", "--robots", "2", "--steps", "128"]
    argv += ["--n-steps", "128", "--batch-size", "64", "--epochs", "1", "--threads", "1"]
    code = main([*argv, "--arch", "width=4", "--out", str(out), "--no-progress"])
    assert code == 0 and "model.pt" in capsys.readouterr().out
    config = json.loads((out / "config.json").read_text())["config"]
    assert config["model"] == "tiny" and config["arch"] == {"width": 4}
    assert load_checkpoint(out / "model.pt").arch == {"width": 4}
    # A hyperparameter the model's network does not take: one clear error.
    code = main([*argv, "--hidden", "16", "--out", str(tmp_path / "bad"), "--no-progress"])
    assert code == 2 and "does not fit TinyNet" in capsys.readouterr().err
    # Names come from the registry: an unknown one is an argparse error listing them.
    with pytest.raises(SystemExit):
        main(["train", "nobody", "--out", str(tmp_path / "x")])
    assert "tiny" in capsys.readouterr().err


def test_a_learned_model_without_a_warm_start_says_so(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    class Plain:
        @staticmethod
        @hookimpl
        def register_learned(register):
            register("plain", lambda: LearnedModel(TinyNet, TinyActorCritic, "bigraph"))

    registry = plugins.load_registry()
    registry.add_plugin(Plain, "plain-plugin")
    monkeypatch.setattr(plugins, "_registry", registry)
    with pytest.raises(ValueError, match="init_from_expert: model 'plain' has no warm start"):
        _config(tmp_path, model="plain", init_from_expert=True).validate()
    with pytest.raises(ValueError, match="action: 'weights' must be one of task, bigraph"):
        LearnedModel(TinyNet, TinyActorCritic, "weights")


def test_the_builtin_models_register_as_learned_models_too() -> None:
    # Importing the plugins' submodules first must not shadow what their hooks register.
    import mrta_plugins.bigcam.learned
    import mrta_plugins.capam.learned

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        registry = plugins.load_registry()
    assert not [w for w in caught if "failed to load" in str(w.message)]
    capam, bigcam = (registry.create("learned", name) for name in ("capam", "bigcam"))
    assert (capam.action, bigcam.action) == ("task", "bigraph")
    assert capam.policy is mrta_plugins.capam.learned.CapAMActorCritic
    assert bigcam.policy_options == ("exploration", "epsilon", "greedy", "log_prob")
