"""The shipped models: Allocator("bigcam") and Allocator("capam") decide with no training."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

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
