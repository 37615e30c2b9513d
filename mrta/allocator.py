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

#: The feasible block (robots and tasks with a feasible edge) is gathered and matched on its
#: own when the bigraph has at least _BLOCK_MIN_PAIRS robot-task pairs and the block holds less
#: than 1/_BLOCK_FRACTION of them; otherwise gathering costs more than it saves and the whole
#: masked matrix goes to the matcher (measured: docs/performance.md).
_BLOCK_MIN_PAIRS = 5000
_BLOCK_FRACTION = 4


#: The bit pattern of +inf as a float64 (see Allocator._check_weights).
_INF_BITS = int(np.array(np.inf).view(np.uint64))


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

    def __init__(
        self,
        name: str | None = None,
        *,
        incentive: IncentiveModel | str | None = None,
        matcher: Matcher | str = "hungarian",
        policy: Policy | str | None = None,
        seed: int | None = 0,
        check: bool = True,
        **options: Any,
    ) -> None:
        self.seed = seed
        self.check = check
        self.incentive: IncentiveModel | None = None
        self.matcher: Matcher | None = None
        self.policy: Policy | None = None
        self._mask_buf: np.ndarray | None = None  # reused by _mask_all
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
                hint = f" (plugin failed to load: {reg.failed[name]})" if name in reg.failed else ""
                raise ValueError(
                    f"allocator {name!r} is not installed{hint}; installed: "
                    f"{', '.join(known) or 'none'}"
                )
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
                matcher = (
                    plugins.create("matcher", matcher) if isinstance(matcher, str) else matcher
                )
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
        if self.matcher is not None:
            prepare = getattr(self.matcher, "prepare", None)
            if prepare is not None:
                prepare(scenario.n_robots, scenario.n_tasks)
            if hasattr(self.matcher, "reset"):
                self.matcher.reset()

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
            action = self._matched_action(state, robot)
        if self.check:
            self._check_action(state, robot, action)
        return int(action)

    def _matched_action(self, state: Any, robot: int) -> int:
        """Match the bigraph restricted to the robots and tasks that have a feasible edge.

        Rows and columns without a feasible edge carry no edge after masking, so leaving them
        out changes no maximum-weight matching; for the hungarian matcher the matrix handed to
        scipy is exactly the same (it drops edge-less rows and columns itself). This avoids
        masking and scanning the full (N_R, N_T) matrix when few tasks remain open.
        """
        weights = np.asarray(self.incentive.weights(state))  # type: ignore[union-attr]
        if self.check:
            self._check_weights(state, weights)
        feasible = state.feasible
        rows = cols = None
        if feasible.size >= _BLOCK_MIN_PAIRS:
            row_any = feasible.any(axis=1)
            if not row_any[robot]:
                return DEPOT  # no edge: nothing to match it to
            rows, cols = row_any.nonzero()[0], feasible.any(axis=0).nonzero()[0]
            if rows.size * cols.size * _BLOCK_FRACTION >= feasible.size:
                rows = cols = None  # a large block: gathering it costs more than it saves
        if rows is None:  # a small bigraph or a large block: mask the whole matrix in place
            block = self._mask_all(weights, feasible)
        else:
            where = np.ix_(rows, cols)
            block = self._mask_all(weights[where], feasible[where], reuse=False)
        row = robot if rows is None else int(np.searchsorted(rows, robot))
        task = int(self.matcher.match(block)[row])  # type: ignore[union-attr]
        if task < 0:
            return DEPOT
        if task >= block.shape[1]:
            raise PluginError(
                f"matcher {getattr(self.matcher, 'name', '')!r}, decision of "
                f"{self._where(state)}: column {task} is outside the "
                f"{block.shape} bigraph"
            )
        return (task if cols is None else int(cols[task])) + 1

    def _mask_all(
        self, weights: np.ndarray, feasible: np.ndarray, *, reuse: bool = True
    ) -> np.ndarray:
        """``np.where(feasible, weights, 0.0)``, into a reused buffer (or, with ``reuse``
        False, into ``weights`` itself, a copy the caller owns).

        Checked float64 weights are finite and >= 0, so multiplying by the mask gives the same
        numbers without allocating a new (N_R, N_T) array at every decision.
        """
        if not (self.check and weights.dtype == np.float64):
            return np.where(feasible, weights, 0.0)
        if not reuse:
            return np.multiply(weights, feasible, out=weights)
        if self._mask_buf is None or self._mask_buf.shape != weights.shape:
            self._mask_buf = np.empty(weights.shape)
        return np.multiply(weights, feasible, out=self._mask_buf)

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
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: weights have shape "
                f"{weights.shape}, expected (N_R, N_T) = {shape}"
            )
        if not np.issubdtype(weights.dtype, np.number):
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: weights of dtype "
                f"{weights.dtype} are not numbers"
            )
        # Fast paths proving "finite and >= 0" in one or two passes; anything else falls
        # through to the exact checks below, which name the first bad entry.
        if weights.size == 0:
            return
        if weights.dtype == np.float64:
            # Read as unsigned integers, the doubles that are finite and >= +0.0 are exactly
            # those below the bit pattern of +inf: negatives (and -0.0, which the exact checks
            # accept) have the sign bit set, NaN and infinities an all-ones exponent.
            if weights.view(np.uint64).max() < _INF_BITS:
                return
        elif weights.dtype.kind in "fiu" and weights.min() >= 0 and weights.max() < np.inf:
            return  # a NaN fails min >= 0
        if not np.isfinite(weights).all():
            r, i = np.argwhere(~np.isfinite(weights))[0]
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: weight "
                f"[{r}, {i}] = {weights[r, i]} is not finite"
            )
        if (weights < 0).any():
            r, i = np.argwhere(weights < 0)[0]
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: weight "
                f"[{r}, {i}] = {weights[r, i]} is negative"
            )

    def _check_action(self, state: Any, robot: int, action: object) -> None:
        plugin = f"{'policy' if self.policy is not None else 'allocator'} {self.name!r}"
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: action {action!r} is not an int"
            )
        if not 0 <= action <= state.n_tasks:
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: action {action} is "
                f"unknown (0 = depot, 1..{state.n_tasks} = tasks)"
            )
        if action != DEPOT and not state.feasible[robot, action - 1]:
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: task {action} is not feasible"
            )
