"""The plugin hooks of mrta (pluggy). A plugin is a module with ``@hookimpl`` functions.

Each hook receives ``register(name, factory)``: ``factory(**options)`` builds the component
(a class or any callable). A plugin module is listed under the entry-point group ``mrta``::

    [project.entry-points.mrta]
    my_incentive = "my_package.my_module"
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pluggy

hookspec = pluggy.HookspecMarker("mrta")
hookimpl = pluggy.HookimplMarker("mrta")

Register = Callable[[str, Callable[..., Any]], None]


@hookspec
def register_problems(register: Register) -> None:
    """Register Problem factories."""


@hookspec
def register_incentives(register: Register) -> None:
    """Register IncentiveModel factories (state -> N_R x N_T bigraph weights)."""


@hookspec
def register_matchers(register: Register) -> None:
    """Register Matcher factories (weights -> robot-to-task assignment)."""


@hookspec
def register_policies(register: Register) -> None:
    """Register Policy factories (state, robot -> action)."""


@hookspec
def register_learned(register: Register) -> None:
    """Register learned models for training (``mrta train NAME``).

    ``factory()`` returns an :class:`mrta.rl.learned.LearnedModel`: what PPO needs to train it
    (network, SB3 policy class, action kind, warm-start loss). The same name is usually also
    registered as an incentive or a policy, which plays the trained model.
    """
