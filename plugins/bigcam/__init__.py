"""BiG-CAM: the learned bigraph incentive (an IncentiveModel, docs/problem.md, section 2.4).

``Allocator("bigcam")`` loads the shipped model (``models/default.pt`` of this package) and
matches its weights with the hungarian matcher; ``Allocator("bigcam", checkpoint=...)`` takes a
trained one (a path, a run folder or a shipped model's name); ``bigraph="nearest"`` restricts
the bigraph to the deciding robot, its 5 nearest peers and 50 nearest tasks, as the paper does
for large scenarios. torch is imported only when the incentive is built.
"""

from __future__ import annotations

from typing import Any

from mrta.hookspecs import hookimpl


def create(**options: Any) -> Any:
    """Build the BiG-CAM incentive (options: see
    :class:`mrta_plugins.bigcam.incentive.BiGCAMIncentive`)."""
    try:
        from mrta_plugins.bigcam.incentive import BiGCAMIncentive
    except ImportError as exc:
        raise ValueError(f"bigcam needs torch (pip install 'mrta[rl]'): {exc}") from None
    # One torch thread unless asked: on small machines a second thread costs more than it buys,
    # and benchmark workers run in parallel processes (docs/learned.md, inference speed).
    options.setdefault("threads", 1)
    return BiGCAMIncentive(**options)


def create_nearest(**options: Any) -> Any:
    """BiG-CAM on the paper's reduced bigraph (the decider, 5 nearest robots, 50 nearest
    tasks): ``bigcam`` with ``bigraph="nearest"``, registered under its own name so that a
    benchmark compares both."""
    return create(**{"bigraph": "nearest", **options})


@hookimpl
def register_incentives(register: Any) -> None:
    register("bigcam", create)
    register("bigcam-nearest", create_nearest)
