"""The Allocator: a Policy made of an IncentiveModel and a Matcher (or wrapping a Policy).

>>> from mrta import Allocator, generate_scenario
>>> episode = Allocator("bigmrta").run(generate_scenario(50, 6, seed=0))
>>> round(episode.completion_rate, 2)  # doctest: +SKIP
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mrta import plugins
from mrta.bigraph import edge_lines
from mrta.interfaces import (
    DEPOT,
    DecisionState,
    IncentiveModel,
    Matcher,
    Policy,
    Problem,
    check_unmatched,
)
from mrta.plugins import PluginError
from mrta.scenario import DEFAULT_PROBLEM
from mrta.simulate import Episode, run_episode

__all__ = ["Allocator", "PluginError"]

#: The feasible block (robots and tasks with a feasible edge) is gathered and matched on its
#: own when the bigraph has at least _BLOCK_MIN_PAIRS robot-task pairs and the block holds less
#: than 1/_BLOCK_FRACTION of them; otherwise gathering costs more than it saves and the whole
#: masked matrix goes to the matcher (measured: docs/performance.md).
_BLOCK_MIN_PAIRS = 5000
_BLOCK_FRACTION = 4


#: The bit pattern of +inf as a float64 (see Allocator._check_weights).
_INF_BITS = int(np.array(np.inf).view(np.uint64))


def _provenance(kind: str, part: Any, entry: plugins.Entry | None) -> dict[str, str]:
    """What a trace records of a component: its registry entry, or its class's module."""
    if entry is not None:
        return entry.provenance()
    cls = type(part)
    return {
        "kind": kind,
        "name": getattr(part, "name", "") or cls.__name__,
        "plugin": "",
        "package": cls.__module__.split(".")[0],
        "version": "",
    }


class Allocator(Policy[DecisionState]):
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
        problem: the rules played by ``run`` and used to check actions: a Problem or the name
            of a registered one (default: the Problem each scenario names,
            ``scenario.problem``). A part that declares ``problems`` (the names it supports)
            refuses a scenario of another problem with a ValueError.
        seed: the seed of every episode ``run`` plays (default 0).
        check: validate plugin outputs at each decision (weights: shape, real, finite, >= 0;
            matchings: length, range, no task twice, only positive edges; actions: the
            problem's ``check_action``). Errors are PluginError naming the plugin, its package
            and the decision.
        unmatched: what a decider the matching leaves unmatched does: ``"depot"`` (it goes to
            the depot, or waits there: the paper's rule) or ``"best"`` (it takes its
            highest-weight edge instead; the depot only when it has none). None: the
            incentive's own ``unmatched`` attribute when it declares one (``capam-matched``:
            ``"best"``), else ``"depot"``. Incentive allocators only.
        **options: passed to the named plugin's factory (e.g. ``checkpoint=...``), checked
            against its signature.
    """

    def __init__(
        self,
        name: str | None = None,
        *,
        incentive: IncentiveModel[Any] | str | None = None,
        matcher: Matcher | str = "hungarian",
        policy: Policy[Any] | str | None = None,
        problem: Problem[Any] | str | None = None,
        seed: int | None = 0,
        check: bool = True,
        unmatched: str | None = None,
        **options: Any,
    ) -> None:
        self.seed = seed
        self.check = check
        self.incentive: IncentiveModel[Any] | None = None
        self.matcher: Matcher | None = None
        self.policy: Policy[Any] | None = None
        self._mask_buf: np.ndarray | None = None  # reused by _mask_all
        given = [x for x in (name, incentive, policy) if x is not None]
        if len(given) != 1:
            raise ValueError("Allocator: give exactly one of a name, incentive= or policy=")
        reg = plugins.registry()
        if name is not None:
            if not isinstance(name, str):
                raise ValueError(f"Allocator: name {name!r} must be a string")
            if name in reg.entries["incentive"]:
                incentive = name
            elif name in reg.entries["policy"]:
                policy = name
            else:
                message = reg.missing("incentive", name).replace("incentive", "allocator", 1)
                known = sorted(reg.entries["incentive"]) + sorted(reg.entries["policy"])
                head = message.split("; installed:")[0]
                raise ValueError(f"{head}; installed: {', '.join(known) or 'none'}")
        entries: dict[str, plugins.Entry | None] = {}
        if isinstance(incentive, str):
            entries["incentive"] = reg.get("incentive", incentive)
            incentive = reg.create("incentive", incentive, **options)
            options = {}
        if isinstance(policy, str):
            entries["policy"] = reg.get("policy", policy)
            policy = reg.create("policy", policy, **options)
            options = {}
        if options:
            raise ValueError(f"Allocator: options {sorted(options)} apply only to a named plugin")
        if isinstance(problem, str):
            entries["problem"] = reg.get("problem", problem)
            problem = reg.create("problem", problem)
        assert not isinstance(problem, str)
        #: The Problem given to the constructor (None: each scenario's own).
        self.fixed_problem: Problem[Any] | None = problem
        self.problem: Problem[Any] = problem or reg.create("problem", DEFAULT_PROBLEM)
        parts: list[tuple[str, Any]] = [("problem", self.problem)]
        if incentive is not None:
            if isinstance(matcher, str):
                entries["matcher"] = reg.get("matcher", matcher)
                matcher = reg.create("matcher", matcher)
            assert not isinstance(incentive, str) and not isinstance(matcher, str)
            self.incentive, self.matcher = incentive, matcher
            self.name = name or getattr(incentive, "name", "") or type(incentive).__name__
            parts += [("incentive", incentive), ("matcher", matcher)]
        else:
            assert not isinstance(policy, str)
            self.policy = policy
            self.name = name or getattr(policy, "name", "") or type(policy).__name__
            parts.append(("policy", policy))
        #: What an unmatched decider does: "depot" or "best" (see ``unmatched`` above).
        self.unmatched = self._unmatched(unmatched)
        #: kind -> provenance of each part ({kind, name, plugin, package, version}).
        self.parts = {kind: _provenance(kind, part, entries.get(kind)) for kind, part in parts}
        self._labels = {kind: self._label(info) for kind, info in self.parts.items()}

    def _unmatched(self, given: str | None) -> str:
        """The rule for an unmatched decider: ``given``, else the incentive's, else "depot"."""
        if given is not None and self.incentive is None:
            raise ValueError("Allocator: unmatched applies only to an incentive, not a policy")
        source = "unmatched"
        if given is None:
            given = getattr(self.incentive, "unmatched", "depot")
            source = f"{self.name}'s unmatched attribute"
        return check_unmatched(given, f"Allocator: {source}")

    @staticmethod
    def _label(info: dict[str, str]) -> str:
        origin = f"{info['package']} {info['version']}".strip() if info["plugin"] else ""
        return f"{info['kind']} {info['name']!r}" + (f" ({origin})" if origin else "")

    def __repr__(self) -> str:
        if self.policy is not None:
            return f"Allocator({self.name!r}, policy={self.policy!r})"
        rule = f", unmatched={self.unmatched!r}" if self.unmatched != "depot" else ""
        return (
            f"Allocator({self.name!r}, incentive={self.incentive!r}, matcher={self.matcher!r}"
            f"{rule})"
        )

    def provenance(self) -> list[dict[str, str]]:
        """The package and version of every part that plays (what traces and rows record)."""
        return list(self.parts.values())

    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        """Reset the parts at the start of an episode (and bind the scenario's Problem)."""
        name = getattr(scenario, "problem", DEFAULT_PROBLEM)
        if self.fixed_problem is None and name != self.problem.name:
            reg = plugins.registry()
            self.problem = reg.create("problem", name)
            self.parts["problem"] = reg.get("problem", name).provenance()
            self._labels["problem"] = self._label(self.parts["problem"])
        self._check_supports(self.problem.name or name)
        if self.policy is not None:
            self._call("policy", self.policy.reset, scenario, rng)
        else:
            assert self.incentive is not None and self.matcher is not None
            self._call("incentive", self.incentive.reset, scenario, rng)
            prepare = getattr(self.matcher, "prepare", None)
            if prepare is not None:
                self._call("matcher", prepare, scenario.n_robots, scenario.n_tasks)
            reset = getattr(self.matcher, "reset", None)
            if reset is not None:
                self._call("matcher", reset)

    def _check_supports(self, problem: str) -> None:
        """ValueError when a part declares the problems it supports and ``problem`` is not one."""
        for kind in ("incentive", "matcher", "policy"):
            part = getattr(self, kind)
            supported = getattr(part, "problems", None)
            if part is not None and supported is not None and problem not in supported:
                raise ValueError(
                    f"{self._labels[kind]} supports the problems {', '.join(supported)}; the "
                    f"scenario is a {problem!r} scenario"
                )

    def _call(self, kind: str, method: Any, *args: Any, state: Any = None) -> Any:
        """``method(*args)``; any exception becomes a PluginError naming the part and decision."""
        try:
            return method(*args)
        except PluginError:
            raise
        except Exception as exc:
            where = f", decision of {self._where(state)}" if state is not None else ""
            raise PluginError(f"{self._labels[kind]}{where}: {type(exc).__name__}: {exc}") from exc

    def weights(self, state: Any) -> np.ndarray:
        """The incentive's bigraph weights for ``state``, infeasible edges removed (0).

        With ``check`` on, weights of the wrong shape, not real, not finite or negative raise
        PluginError.
        """
        if self.incentive is None:
            raise ValueError(f"allocator {self.name!r} is a direct policy: it has no weights")
        weights = np.asarray(self._call("incentive", self.incentive.weights, state, state=state))
        if self.check:
            self._check_weights(state, weights)
        # Infeasible edges are removed whatever the incentive said (docs/problem.md, section 2).
        return np.where(state.feasible, weights, 0.0)

    def decide(self, state: Any, robot: int) -> int:
        """The action of ``robot`` now: its matched task, or the depot (0) if unmatched."""
        if self.policy is not None:
            action = self._call("policy", self.policy.decide, state, robot, state=state)
        else:
            action = self._matched_action(state, robot)
        if self.check:
            self._check_action(state, robot, action)
        return int(action)

    def _matched_action(self, state: Any, robot: int) -> int:
        """Match the bigraph restricted to the robots and tasks that have a feasible edge.

        Rows and columns without a feasible edge carry no edge after masking, so leaving them
        out changes no maximum-weight matching (``mrta.bigraph``); for the hungarian matcher
        the matrix handed to scipy is exactly the same. This avoids masking and scanning the
        full (N_R, N_T) matrix when few tasks remain open.
        """
        assert self.incentive is not None and self.matcher is not None
        weights = np.asarray(self._call("incentive", self.incentive.weights, state, state=state))
        if self.check:
            self._check_weights(state, weights)
        feasible = state.feasible
        rows: np.ndarray | None = None
        cols: np.ndarray | None = None
        if feasible.size >= _BLOCK_MIN_PAIRS:
            if not feasible[robot].any():
                return DEPOT  # no edge: nothing to match it to
            rows, cols = edge_lines(feasible)
            if rows.size * cols.size * _BLOCK_FRACTION >= feasible.size:
                rows = cols = None  # a large block: gathering it costs more than it saves
        if rows is None or cols is None:  # small bigraph or large block: mask it all in place
            block = self._mask_all(weights, feasible)
        else:
            where = np.ix_(rows, cols)
            block = self._mask_all(weights[where], feasible[where], reuse=False)
        row = robot if rows is None else int(np.searchsorted(rows, robot))
        own = block[row].copy() if self.unmatched == "best" else None  # before the matcher runs
        assignment = self._call("matcher", self.matcher.match, block, state=state)
        if self.check:
            self._check_matching(state, block, assignment)
        task = int(assignment[row])
        if task < 0:
            if own is None or not (own > 0).any():
                return DEPOT
            task = int(np.argmax(own))  # "best": its own highest-weight edge (first of ties)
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

    def run(self, scenario: Any, seed: int | None = None) -> Episode:
        """Play one episode of ``scenario`` (seeded with ``seed``, default ``self.seed``)."""
        return run_episode(
            scenario,
            self,
            self.seed if seed is None else seed,
            problem=self.fixed_problem,
            name=self.name,
        )

    # ---- validation of plugin outputs ------------------------------------------------------
    def _where(self, state: Any) -> str:
        robot, time = getattr(state, "robot", "?"), getattr(state, "time", float("nan"))
        return f"robot {robot} at t={time:.3f} s"

    def _check_weights(self, state: Any, weights: np.ndarray) -> None:
        plugin = self._labels["incentive"]
        shape = state.feasible.shape
        if weights.shape != shape:
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: weights have shape "
                f"{weights.shape}, expected (N_R, N_T) = {shape}"
            )
        if weights.dtype.kind not in "fiu":
            raise PluginError(
                f"{plugin}, decision of {self._where(state)}: weights of dtype "
                f"{weights.dtype} are not real numbers"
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
        """The problem's one action rule; a broken one is the deciding part's PluginError."""
        try:
            self.problem.check_action(state, robot, action)
        except ValueError as exc:
            part = "policy" if self.policy is not None else "matcher"
            raise PluginError(f"{self._labels[part]}, decision of {exc}") from None

    def _check_matching(self, state: Any, block: np.ndarray, assignment: object) -> None:
        """A matcher's output: (rows,) ints in -1..cols-1, no column twice, positive edges."""
        plugin = self._labels["matcher"]
        where = f"{plugin}, decision of {self._where(state)}"
        n_rows, n_cols = block.shape
        if not isinstance(assignment, np.ndarray) or assignment.dtype.kind not in "iu":
            kind = getattr(assignment, "dtype", type(assignment).__name__)
            raise PluginError(f"{where}: the matching must be an int array, got {kind}")
        if assignment.shape != (n_rows,):
            raise PluginError(
                f"{where}: the matching has shape {assignment.shape}, expected ({n_rows},) "
                "(one column or -1 per row)"
            )
        matched = assignment >= 0
        cols = assignment[matched]
        if cols.size == 0:
            if (assignment < -1).any():
                raise PluginError(f"{where}: entries below -1 in the matching")
            return
        if (assignment < -1).any() or int(cols.max()) >= n_cols:
            bad = assignment[(assignment < -1) | (assignment >= n_cols)][0]
            raise PluginError(
                f"{where}: column {int(bad)} is outside the {block.shape} bigraph (-1 = none)"
            )
        if np.unique(cols).size != cols.size:
            raise PluginError(f"{where}: a task column is matched to two robots")
        if not (block[matched.nonzero()[0], cols] > 0).all():
            raise PluginError(f"{where}: a robot is matched to a non-edge (weight <= 0)")
