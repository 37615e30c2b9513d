"""CapAM: the capsule-attention policy (a learned direct Policy, docs/problem.md, section 2.3).

``Allocator("capam")`` loads the shipped model (``models/default.pt`` of this package);
``Allocator("capam", checkpoint="runs/capam/model.pt")`` a trained one (a path, a run folder
or a shipped model's name). torch is imported only when the policy is built, so installing
mrta without ``[rl]`` leaves every other plugin usable.
"""

from __future__ import annotations

from typing import Any

from mrta.hookspecs import hookimpl


def create(**options: Any) -> Any:
    """Build the CapAM policy (options: see :class:`mrta_plugins.capam.policy.CapAMPolicy`)."""
    try:
        from mrta_plugins.capam.policy import CapAMPolicy
    except ImportError as exc:
        raise ValueError(f"capam needs torch (pip install 'mrta[rl]'): {exc}") from None
    options.setdefault("threads", 1)  # one torch thread unless asked (see bigcam)
    return CapAMPolicy(**options)


@hookimpl
def register_policies(register: Any) -> None:
    register("capam", create)
