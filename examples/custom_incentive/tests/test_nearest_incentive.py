"""The example plugin checks itself with mrta's checkers (run after installing it:
``pip install ./examples/custom_incentive && pytest examples/custom_incentive/tests``)."""

from nearest_incentive import NearestIncentive

from mrta import Allocator, generate_scenario
from mrta.testing import check_incentive, check_trace


def test_the_incentive_keeps_the_contract():
    check_incentive(NearestIncentive())  # shape, real, finite, >= 0, seeded, reset honoured


def test_the_installed_plugin_is_found_by_name():
    check_incentive("nearest")  # through the entry point of pyproject.toml


def test_its_episodes_obey_the_rules():
    episode = Allocator(incentive=NearestIncentive()).run(generate_scenario(30, 4, seed=0))
    assert check_trace(episode) == [] and episode.completion_rate > 0
