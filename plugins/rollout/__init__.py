"""Rollout: a planner that wraps any registered allocator as its base policy.

``Allocator("rollout", base="bigmrta", k=5)`` and ``mrta run --allocator rollout``. At each
decision with a choice, for the base's own choice, the depot and the base's ``k`` most preferred
feasible tasks, it plays the rest of the episode with the base policy from a known-only copy of
the state and takes the action whose continuation completes most tasks; on plain MRTA-CT
scenarios it is never worse than its base (the argument is in
:mod:`mrta_plugins.rollout.planner` and docs/optimality.md, "The rollout planner").
"""

from __future__ import annotations

from mrta.hookspecs import Register, hookimpl
from mrta_plugins.rollout.planner import RolloutPolicy, SupportsPreferences

__all__ = ["RolloutPolicy", "SupportsPreferences"]


@hookimpl
def register_policies(register: Register) -> None:
    register("rollout", RolloutPolicy)
