"""CapAM: the capsule-attention policy (a learned direct Policy, docs/problem.md, section 2.3).

``Allocator("capam")`` loads the shipped model (``models/default.pt`` of this package);
``Allocator("capam", checkpoint="runs/capam/model.pt")`` a trained one (a path, a run folder
or a shipped model's name). ``mrta train capam`` trains one: the plugin registers what training
needs as the learned model ``capam`` (:mod:`mrta_plugins.capam.learned`).

- :mod:`mrta_plugins.capam.network`: the network (``CapAMNet``);
- :mod:`mrta_plugins.capam.policy`: the Policy that plays a trained network;
- :mod:`mrta_plugins.capam.incentive`: ``capam-matched``, every robot's probabilities of the
  same network as bigraph weights, matched (``Allocator("capam-matched")``);
- :mod:`mrta_plugins.capam.learned`: the stable-baselines3 policy and the warm-start loss.

torch is imported only when the policy is built (stable-baselines3 only when training), so
installing mrta without ``[rl]`` leaves every other plugin usable.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from mrta.hookspecs import Register, hookimpl
from mrta.interfaces import IncentiveModel, Policy
from mrta.rl.learned import LearnedModel


def create(
    checkpoint: str | Path | None = None,
    *,
    network: Any = None,
    sample: bool = False,
    threads: int | None = 1,
    units: Literal["auto", "paper", "scenario"] = "auto",
    expert_bonus: float | None = None,
    expert_bonus_min_trip: float | None = None,
) -> Policy:
    """Build the CapAM policy (see :class:`mrta_plugins.capam.policy.CapAMPolicy`; one torch
    thread unless asked, as bigcam)."""
    try:
        from mrta_plugins.capam.policy import CapAMPolicy
    except ImportError as exc:
        raise ValueError(f"capam needs torch (pip install 'mrta[rl]'): {exc}") from None
    return CapAMPolicy(
        checkpoint,
        network=network,
        sample=sample,
        threads=threads,
        units=units,
        expert_bonus=expert_bonus,
        expert_bonus_min_trip=expert_bonus_min_trip,
    )


def create_matched(
    checkpoint: str | Path | None = None,
    *,
    network: Any = None,
    threads: int | None = 1,
    units: Literal["auto", "paper", "scenario"] = "auto",
    unmatched: Literal["best", "depot"] = "best",
) -> IncentiveModel:
    """Build CapAM matched (see :class:`mrta_plugins.capam.incentive.CapAMIncentive`): every
    robot's CapAM probabilities as bigraph weights, matched like BiG-MRTA's."""
    try:
        from mrta_plugins.capam.incentive import CapAMIncentive
    except ImportError as exc:
        raise ValueError(f"capam-matched needs torch (pip install 'mrta[rl]'): {exc}") from None
    return CapAMIncentive(
        checkpoint, network=network, threads=threads, units=units, unmatched=unmatched
    )


def create_learned() -> LearnedModel:
    """The learned model ``capam`` (:func:`mrta_plugins.capam.learned.learned_model`)."""
    try:
        from mrta_plugins.capam.learned import learned_model
    except ImportError as exc:
        raise ValueError(
            f"training capam needs torch and stable-baselines3 (pip install 'mrta[rl]'): {exc}"
        ) from None
    return learned_model()


@hookimpl
def register_policies(register: Register) -> None:
    register("capam", create)


@hookimpl
def register_incentives(register: Register) -> None:
    register("capam-matched", create_matched)


@hookimpl
def register_learned(register: Register) -> None:
    register("capam", create_learned)
