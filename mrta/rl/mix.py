"""Training on a mixture of sizes and variants (``mrta train --mix NAME``).

A :class:`ScenarioMix` is a list of entries, each a scenario size and ``generate_scenario``
options (the variants: per-robot capacity / range / speed ranges, ``release_fraction``,
``failure_fraction``), with a weight. Every episode of every training env draws its entry from
the env's own seeded generator, then its scenario, so a run is as reproducible (and resumable)
as a single-size one. The observation pads every scenario to the mix's largest size; the
networks never compute on the padding (:func:`mrta.nn.inputs.compact`).

An optional curriculum (``curriculum_steps``) ramps the sizes in: at step ``s`` only entries of
at most ``N_min + (N_max - N_min) * s / curriculum_steps`` tasks are drawn (the smallest
always), so a run starts on small scenarios and sees the whole mix from ``curriculum_steps``
on. The step counter is the run's (set by the trainer at every rollout), so a resumed run draws
exactly what the uninterrupted one would have.

The variant settings are those of the benchmark suites (``mrta.bench.suites``, docs/benchmarks.md),
repeated here because the learning layer does not import the benchmark (a test keeps them equal).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mrta.scenario import Scenario, generate_scenario

#: Per-robot capacity 3..9 units, range 2..6 km, speed 0.005..0.015 km/s (the mixed-fleet suite).
MIXED_FLEET: dict[str, Any] = {"capacity": (3, 9), "range": (2.0, 6.0), "speed": (0.005, 0.015)}
#: Half of the tasks released in [0, 275) s (the dynamic suite).
DYNAMIC: dict[str, Any] = {"release_fraction": 0.5, "release_window": (0.0, 275.0)}
#: A quarter of the robots fail in (50, 400] s (the faults suite).
FAULTS: dict[str, Any] = {"failure_fraction": 0.25, "failure_window": (50.0, 400.0)}
#: The variant settings, by suite name ("paper": none).
VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {},
    "mixed-fleet": MIXED_FLEET,
    "dynamic": DYNAMIC,
    "faults": FAULTS,
    "all-variants": {**MIXED_FLEET, **DYNAMIC, **FAULTS},
}
#: The sizes of the mixes: the paper's grid up to 250 tasks / 60 robots.
MIX_SIZES: tuple[tuple[int, int], ...] = ((50, 6), (100, 12), (100, 24), (250, 30), (250, 60))


@dataclass(frozen=True)
class MixEntry:
    """One component of a mix: a size, generator options and a weight (relative)."""

    n_tasks: int
    n_robots: int
    generator: Mapping[str, Any] = field(default_factory=dict)
    weight: float = 1.0
    name: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_tasks": self.n_tasks,
            "n_robots": self.n_robots,
            "generator": {
                k: list(v) if isinstance(v, tuple) else v for k, v in self.generator.items()
            },
            "weight": self.weight,
            "name": self.name,
        }


def _entry(data: Any, k: int) -> MixEntry:
    if not isinstance(data, Mapping):
        raise ValueError(f"mix entry {k}: {data!r} must be an object")
    unknown = sorted(set(data) - {"n_tasks", "n_robots", "generator", "weight", "name"})
    if unknown:
        raise ValueError(f"mix entry {k}: unknown keys {unknown}")
    sizes = []
    for key in ("n_tasks", "n_robots"):
        value = data.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 1_000_000:
            raise ValueError(f"mix entry {k}: {key} = {value!r} must be an integer >= 1")
        sizes.append(value)
    weight = data.get("weight", 1.0)
    if (
        isinstance(weight, bool)
        or not isinstance(weight, (int, float))
        or not (math.isfinite(weight) and weight >= 0)
    ):
        raise ValueError(f"mix entry {k}: weight = {weight!r} must be a number >= 0")
    generator = data.get("generator", {})
    if not isinstance(generator, Mapping):
        raise ValueError(f"mix entry {k}: generator = {generator!r} must be an object")
    options: dict[str, Any] = {
        str(key): tuple(v) if isinstance(v, list) else v for key, v in generator.items()
    }
    try:  # every generator option checked now, not in the middle of a run
        generate_scenario(2, 2, seed=0, **options)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"mix entry {k}: generator options {options}: {exc}") from None
    return MixEntry(sizes[0], sizes[1], options, float(weight), str(data.get("name", "")))


class ScenarioMix:
    """A mixture of scenario distributions; calling it draws one scenario.

    Args:
        entries: the components (at least one with a weight > 0).
        curriculum_steps: ramp the sizes in over this many training steps (0: off).
    """

    def __init__(self, entries: Sequence[MixEntry], curriculum_steps: int = 0) -> None:
        if not entries:
            raise ValueError("mix: it has no entry")
        if isinstance(curriculum_steps, bool) or not isinstance(curriculum_steps, int):
            raise ValueError(f"curriculum_steps: {curriculum_steps!r} must be an integer >= 0")
        if curriculum_steps < 0:
            raise ValueError(f"curriculum_steps: {curriculum_steps} must be >= 0")
        self.entries = tuple(entries)
        weights = np.array([e.weight for e in self.entries], dtype=np.float64)
        if not weights.sum() > 0:
            raise ValueError("mix: every weight is 0")
        self.weights = weights
        self.curriculum_steps = curriculum_steps
        self.max_tasks = max(e.n_tasks for e in self.entries)
        self.max_robots = max(e.n_robots for e in self.entries)
        self._sizes = np.array([e.n_tasks for e in self.entries])
        #: The run's step count (the trainer sets it at every rollout): the curriculum's clock.
        self.steps = 0

    def probabilities(self, steps: int | None = None) -> np.ndarray:
        """The probability of each entry at training step ``steps`` (default ``self.steps``)."""
        steps = self.steps if steps is None else steps
        weights = self.weights.copy()
        if self.curriculum_steps and steps < self.curriculum_steps:
            low, high = self._sizes.min(), self._sizes.max()
            limit = low + (high - low) * steps / self.curriculum_steps
            weights[self._sizes > limit] = 0.0
            if not weights.sum() > 0:  # only zero-weight entries are small enough
                weights = np.where(self._sizes == low, 1.0, 0.0)
        return weights / weights.sum()

    def __call__(self, rng: np.random.Generator) -> Scenario:
        p = self.probabilities()
        k = int(rng.choice(len(self.entries), p=p)) if len(self.entries) > 1 else 0
        entry = self.entries[k]
        return generate_scenario(entry.n_tasks, entry.n_robots, seed=rng, **entry.generator)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``config.json``)."""
        return {
            "entries": [e.to_dict() for e in self.entries],
            "curriculum_steps": self.curriculum_steps,
        }

    @classmethod
    def from_dict(cls, data: Any) -> ScenarioMix:
        """The mix of :meth:`to_dict`; ValueError naming the first bad field."""
        if not isinstance(data, Mapping) or not isinstance(data.get("entries"), list):
            raise ValueError(f"mix: {data!r} must be an object with a list of entries")
        entries = [_entry(e, k) for k, e in enumerate(data["entries"])]
        return cls(entries, data.get("curriculum_steps", 0))

    def describe(self) -> str:
        """One line per entry: size, variant, share of the episodes."""
        p = self.probabilities(10**18)
        return "\n".join(
            f"{e.n_tasks:>5}/{e.n_robots:<4} {e.name or '-':<14} {100 * q:5.1f} % of episodes"
            for e, q in zip(self.entries, p, strict=True)
        )


def preset(name: str, curriculum_steps: int = 0) -> ScenarioMix:
    """A named mix: ``sizes`` (the paper's generator at 50/6 ... 250/60), ``variants`` (50/6
    in every variant suite), ``all`` (every size in every variant: 25 entries). Weights are
    equal per entry (the larger scenarios then give more steps: their episodes are longer)."""
    variants = {
        "sizes": ("paper",),
        "variants": tuple(VARIANTS),
        "all": tuple(VARIANTS),
    }
    if name not in variants:
        raise ValueError(f"mix: {name!r} is not one of {', '.join(variants)} (or a JSON file)")
    sizes = MIX_SIZES if name != "variants" else ((50, 6),)
    entries = [
        MixEntry(t, r, dict(VARIANTS[v]), 1.0, v) for (t, r) in sizes for v in variants[name]
    ]
    return ScenarioMix(entries, curriculum_steps)


#: The preset mixes' names.
PRESETS = ("sizes", "variants", "all")
