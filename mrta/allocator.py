"""The Allocator: a Policy made of an IncentiveModel and a Matcher (or wrapping a Policy).

    >>> from mrta import Allocator, generate_scenario
    >>> episode = Allocator("bigmrta").run(generate_scenario(50, 6, seed=0))
    >>> round(episode.completion_rate, 2)  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mrta import plugins
from mrta.interfaces import DEPOT, IncentiveModel, Matcher, Policy
from mrta.scenario import Scenario
from mrta.simulate import Episode, run_episode


class PluginError(ValueError):
    """A plugin returned something the rules do not allow (names the plugin and decision)."""


class Allocator(Policy):
    """A Policy: bigraph weights from an incentive, matched; or a direct policy.

    Forms:
        ``Allocator("bigmrta")``: a registered incentive with the default matcher (hungarian);
        ``Allocator("feasrnd", seed=0)``: a registered policy;
        ``Allocator(incentive=MyIncentive(), matcher="hungarian")``: your own objects or names.

    Args:
        name: a registered incentive or policy name.
        incentive: an IncentiveModel, or the name of a registered one.
        matcher: a Matcher, or the name of a registered one (default "hungarian").
        policy: a Policy, or the name of a registered one.
        seed: the seed of every episode ``run`` plays (default 0).
        check: validate plugin outputs at each decision (shape, finite, >= 0, feasible).
        **options: passed to the named plugin's factory (e.g. ``checkpoint=...``).
    """

    def __init__(self, name: str | None = None, *, incentive: IncentiveModel | str | None = None,
                 matcher: Matcher | str = "hungarian", policy: Policy | str | None = None,
                 seed: int | None = 0, check: bool = True, **options: Any) -> None:
        self.seed = seed
        self.check = check
        self.incentive: IncentiveModel | None = None
        self.matcher: Matcher | None = None
        self.policy: Policy | None = None
        given = [x for x in (name, incentive, policy) if x is not None]
        if len(given) != 1:
            raise ValueError("Allocator: give exactly one of a name, incentive= or policy=")
        if name is not None:
            if not isinstance(name, str):
                raise ValueError(f"Allocator: name {name!r} must be a string")
            reg = plugins.registry()
            if name in reg.entries["incentive"]:
                incentive = name
            elif name in reg.entries["policy"]:
                policy = name
            else:
                known = sorted(reg.entries["incentive"]) + sorted(reg.entries["policy"])
                hint = (f" (plugin failed to load: {reg.failed[name]})"
                        if name in reg.failed else "")
                raise ValueError(f"allocator {name!r} is not installed{hint}; installed: "
                                 f"{', '.join(known) or 'none'}")
        if isinstance(incentive, str):
            incentive = plugins.create("incentive", incentive, **options)
            options = {}
        if isinstance(policy, str):
            policy = plugins.create("policy", policy, **options)
            options = {}
        if options:
            raise ValueError(f"Allocator: options {sorted(options)} apply only to a named plugin")
        if incentive is not None:
            if not isinstance(matcher, Matcher):
                matcher = plugins.create("matcher", matcher) if isinstance(matcher, str) \
                    else matcher
            self.incentive, self.matcher = incentive, matcher
            self.name = name or getattr(incentive, "name", "") or type(incentive).__name__
        else:
            self.policy = policy
            self.name = name or getattr(policy, "name", "") or type(policy).__name__

    def __repr__(self) -> str:
        if self.policy is not None:
            return f"Allocator({self.name!r}, policy={self.policy!r})"
        return f"Allocator({self.name!r}, incentive={self.incentive!r}, matcher={self.matcher!r})"

    def reset(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Reset the parts at the start of an episode."""
        part = self.policy if self.policy is not None else self.incentive
        part.reset(scenario, rng)  # type: ignore[union-attr]

    def weights(self, state: Any) -> np.ndarray:
        """The incentive's bigraph weights for ``state``, infeasible edges removed (0).

        With ``check`` on, weights of the wrong shape, not finite or negative raise PluginError.
        """
        if self.incentive is None:
            raise ValueError(f"allocator {self.name!r} is a direct policy: it has no weights")
        weights = np.asarray(self.incentive.weights(state))
        if self.check:
            self._check_weights(state, weights)
        # Infeasible edges are removed whatever the incentive said (SPEC section 2).
        return np.where(state.feasible, weights, 0.0)

    def decide(self, state: Any, robot: int) -> int:
        """The action of ``robot`` now: its matched task, or the depot (0) if unmatched."""
        if self.policy is not None:
            action = self.policy.decide(state, robot)
        else:
            assignment = self.matcher.match(self.weights(state))  # type: ignore[union-attr]
            task = int(assignment[robot])
            action = DEPOT if task < 0 else task + 1
        if self.check:
            self._check_action(state, robot, action)
        return int(action)

    def run(self, scenario: Scenario, seed: int | None = None) -> Episode:
        """Play one episode of ``scenario`` (seeded with ``seed``, default ``self.seed``)."""
        return run_episode(scenario, self, self.seed if seed is None else seed, name=self.name)

    # ---- validation of plugin outputs ------------------------------------------------------
    def _where(self, state: Any) -> str:
        return f"robot {state.robot} at t={state.time:.3f} s"

    def _check_weights(self, state: Any, weights: np.ndarray) -> None:
        plugin = f"incentive {self.name!r}"
        shape = state.feasible.shape
        if weights.shape != shape:
            raise PluginError(f"{plugin}, decision of {self._where(state)}: weights have shape "
                              f"{weights.shape}, expected (N_R, N_T) = {shape}")
        if not np.issubdtype(weights.dtype, np.number):
            raise PluginError(f"{plugin}, decision of {self._where(state)}: weights of dtype "
                              f"{weights.dtype} are not numbers")
        if not np.isfinite(weights).all():
            r, i = np.argwhere(~np.isfinite(weights))[0]
            raise PluginError(f"{plugin}, decision of {self._where(state)}: weight "
                              f"[{r}, {i}] = {weights[r, i]} is not finite")
        if (weights < 0).any():
            r, i = np.argwhere(weights < 0)[0]
            raise PluginError(f"{plugin}, decision of {self._where(state)}: weight "
                              f"[{r}, {i}] = {weights[r, i]} is negative")

    def _check_action(self, state: Any, robot: int, action: object) -> None:
        plugin = f"{'policy' if self.policy is not None else 'allocator'} {self.name!r}"
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise PluginError(f"{plugin}, decision of {self._where(state)}: action {action!r} "
                              "is not an int")
        if not 0 <= action <= state.n_tasks:
            raise PluginError(f"{plugin}, decision of {self._where(state)}: action {action} is "
                              f"unknown (0 = depot, 1..{state.n_tasks} = tasks)")
        if action != DEPOT and not state.feasible[robot, action - 1]:
            raise PluginError(f"{plugin}, decision of {self._where(state)}: task {action} is "
                              "not feasible")
