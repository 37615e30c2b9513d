"""BiG-CAM: the learned bigraph incentive (an IncentiveModel, docs/problem.md, section 2.4).

``Allocator("bigcam")`` loads the shipped model (``models/default.pt`` of this package) and
matches its weights with the hungarian matcher; ``Allocator("bigcam", checkpoint=...)`` takes a
trained one (a path, a run folder or a shipped model's name); ``bigraph="nearest"`` restricts
the bigraph to the deciding robot, its 5 nearest peers and 50 nearest tasks, as the paper does
for large scenarios. ``mrta train bigcam`` trains one: the plugin registers what training needs
as the learned model ``bigcam`` (:mod:`mrta_plugins.bigcam.learned`).

- :mod:`mrta_plugins.bigcam.network`: the network (``BiGCAMNet``) and its LogNormal helpers;
- :mod:`mrta_plugins.bigcam.incentive`: the IncentiveModel that plays a trained network;
- :mod:`mrta_plugins.bigcam.learned`: the stable-baselines3 policy and the warm-start loss.

torch is imported only when the incentive is built (stable-baselines3 only when training).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

from mrta.hookspecs import Register, hookimpl
from mrta.interfaces import IncentiveModel
from mrta.rl.learned import LearnedModel


def create(
    checkpoint: str | Path | None = None,
    *,
    network: Any = None,
    bigraph: Literal["full", "nearest"] = "full",
    peers: int = 5,
    tasks: int = 50,
    greedy: Literal["mean", "median"] | None = None,
    sample: bool = False,
    threads: int | None = 1,
    units: Literal["auto", "paper", "scenario"] = "auto",
) -> IncentiveModel:
    """Build the BiG-CAM incentive (see :class:`mrta_plugins.bigcam.incentive.BiGCAMIncentive`).

    One torch thread unless asked: on small machines a second thread costs more than it buys,
    and benchmark workers run in parallel processes (docs/learned.md, inference speed).
    """
    try:
        from mrta_plugins.bigcam.incentive import BiGCAMIncentive
    except ImportError as exc:
        raise ValueError(f"bigcam needs torch (pip install 'mrta[rl]'): {exc}") from None
    return BiGCAMIncentive(
        checkpoint,
        network=network,
        bigraph=bigraph,
        peers=peers,
        tasks=tasks,
        greedy=greedy,
        sample=sample,
        threads=threads,
        units=units,
    )


def create_nearest(
    checkpoint: str | Path | None = None,
    *,
    network: Any = None,
    bigraph: Literal["full", "nearest"] = "nearest",
    peers: int = 5,
    tasks: int = 50,
    greedy: Literal["mean", "median"] | None = None,
    sample: bool = False,
    threads: int | None = 1,
    units: Literal["auto", "paper", "scenario"] = "auto",
) -> IncentiveModel:
    """BiG-CAM on the paper's reduced bigraph (the decider, 5 nearest robots, 50 nearest
    tasks): ``bigcam`` with ``bigraph="nearest"``, registered under its own name so that a
    benchmark compares both."""
    return create(
        checkpoint,
        network=network,
        bigraph=bigraph,
        peers=peers,
        tasks=tasks,
        greedy=greedy,
        sample=sample,
        threads=threads,
        units=units,
    )


def create_learned() -> LearnedModel:
    """The learned model ``bigcam`` (:func:`mrta_plugins.bigcam.learned.learned_model`)."""
    try:
        from mrta_plugins.bigcam.learned import learned_model
    except ImportError as exc:
        raise ValueError(
            f"training bigcam needs torch and stable-baselines3 (pip install 'mrta[rl]'): {exc}"
        ) from None
    return learned_model()


@hookimpl
def register_incentives(register: Register) -> None:
    register("bigcam", create)
    register("bigcam-nearest", create_nearest)


@hookimpl
def register_learned(register: Register) -> None:
    register("bigcam", create_learned)
