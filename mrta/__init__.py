"""mrta: multi-robot task allocation by maximum-weight bigraph matching with pluggable incentives.

The public API is flat and small::

    from mrta import Allocator, Scenario, generate_scenario, run_episode

Importing mrta also registers the Gymnasium environments ``mrta/CollectiveTransport-v0`` and
``mrta/CollectiveTransport-v1`` (the scale-free, variant-aware observation; docs/env.md).
"""

import importlib.metadata

from mrta.allocator import Allocator, PluginError
from mrta.interfaces import (
    DEPOT,
    DecisionState,
    IncentiveModel,
    Matcher,
    Policy,
    Problem,
    TransportState,
)
from mrta.problems.collective_transport import CollectiveTransport, State
from mrta.scenario import Scenario, generate_scenario
from mrta.simulate import Episode, load_trace, run_episode

try:  # the version lives in one place: pyproject.toml, read from the installed metadata
    __version__: str = importlib.metadata.version("mrta")
except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = [
    "DEPOT",
    "Allocator",
    "CollectiveTransport",
    "DecisionState",
    "Episode",
    "IncentiveModel",
    "Matcher",
    "PluginError",
    "Policy",
    "Problem",
    "Scenario",
    "State",
    "TransportState",
    "generate_scenario",
    "load_trace",
    "run_episode",
]


def _register_env() -> None:
    import gymnasium

    if "mrta/CollectiveTransport-v0" not in gymnasium.registry:
        gymnasium.register(
            id="mrta/CollectiveTransport-v0", entry_point="mrta.env:CollectiveTransportEnv"
        )
    if "mrta/CollectiveTransport-v1" not in gymnasium.registry:
        gymnasium.register(
            id="mrta/CollectiveTransport-v1",
            entry_point="mrta.env:CollectiveTransportEnv",
            kwargs={"observation": "v1"},
        )


_register_env()
