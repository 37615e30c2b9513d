"""The shipped models: Allocator("bigcam") and Allocator("capam") decide with no training."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")

from mrta import Allocator, generate_scenario
from mrta.rl.checkpoint import load_checkpoint, shipped_models
from mrta.testing import check_trace


@pytest.mark.parametrize("name", ["bigcam", "capam"])
def test_shipped_default_decides_out_of_the_box(name):
    path = shipped_models(f"mrta_plugins.{name}")["default"]
    assert path.stat().st_size <= 10 * 2**20  # at most 10 MB
    assert load_checkpoint(path).model == name
    episode = Allocator(name).run(generate_scenario(30, 4, seed=11))
    check_trace(episode.to_trace())
    assert episode.completion_rate > 0 and episode.policy_calls > 0


def test_shipped_bigcam_beats_random_on_its_training_size():
    scenarios = [generate_scenario(50, 6, seed=1000 + k) for k in range(5)]
    learned = sum(Allocator("bigcam").run(s).completion_rate for s in scenarios)
    random = sum(Allocator("feasrnd").run(s).completion_rate for s in scenarios)
    assert learned > random


@pytest.mark.parametrize(
    ("name", "checkpoint"),
    [
        ("bigcam", "prior2400k"),
        ("bigcam", "prior1m"),
        ("bigcam", "prior434k"),
        ("capam", "dp106k"),
        ("capam", "ppo197k"),
        ("capam", "distil"),
        ("capam", "ft"),
    ],
)
def test_every_shipped_model_is_a_named_checkpoint(name, checkpoint):
    """The models a new default replaced stay loadable by name, and differ from the default."""
    models = shipped_models(f"mrta_plugins.{name}")
    assert checkpoint in models and models[checkpoint] != models["default"]
    old, new = load_checkpoint(models[checkpoint]), load_checkpoint(models["default"])
    assert old.model == new.model == name
    # the same network, or one with opt-in weights added (CapAM's distance prior since session
    # 26, its peer share since session 28: the same trained weights, another architecture)
    assert set(old.weights) <= set(new.weights)
    changed = any(not torch.equal(old.weights[k], new.weights[k]) for k in old.weights)
    assert changed or old.arch != new.arch
    episode = Allocator(name, checkpoint=checkpoint).run(generate_scenario(30, 4, seed=11))
    check_trace(episode.to_trace())
    assert episode.policy_calls > 0
