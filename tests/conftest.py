import os

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile("dev", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def small_scenario():
    from mrta import generate_scenario

    return generate_scenario(20, 4, seed=3)


@pytest.fixture
def first_decision():
    """A factory: ``first_decision(scenario)`` is the state at the scenario's first decision
    (``state.robot`` decides); ``first_decision(scenario, decisions=k, seed=s)`` the state at
    decision k, the earlier ones taken at random (seeded)."""
    from decision_states import decision_state

    return decision_state
