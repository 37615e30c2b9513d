"""The rollout planner: one-step lookahead over a base policy's continuations.

At each decision with a choice, robot ``r`` in state ``s`` considers the *candidates*: the base
policy's own choice ``B(s)``, the base's ``k`` most preferred feasible tasks and the depot. For
each it plays the rest of the episode with the base policy from a copy of ``s``
(``state.copy(known_only=True)``: an online planner uses nothing not yet known) and takes the
action whose continuation completes most tasks. Ties go to the plan being followed, which for a
memoryless base (BiG-MRTA) is the base's own choice, then to the base's preference order.

Preference order ("most preferred"):

* an incentive base (an :class:`mrta.Allocator` with an incentive): the deciding robot's row of
  its masked weights, highest first (ties: lower task number), its matched task first;
* a direct policy with a ``preferences(state, robot)`` method (:class:`SupportsPreferences`):
  its chosen action first, then the order that method gives;
* any other direct policy: its chosen action first, then the feasible tasks by the time the
  robot would reach them (``state.arrival``), soonest first (ties: lower task number).

Why rollout(B) is never worse than B on a plain scenario
--------------------------------------------------------
MRTA-CT without variants is deterministic: a state and an action fix the next state. Call
``V(s)`` the number of tasks completed when B, *freshly reset* (``reset(scenario, g0)`` with a
copy ``g0`` of the episode's generator as it was at the episode's start), plays the rest of
the episode from a copy of ``s``; and ``Q(s, a)`` the same after ``s`` first takes ``a``.

1. ``V(s_0)`` at the first decision is exactly B's own episode (same reset, same generator
   state, same state; nothing of B's history differs), for any B that is deterministic once
   reset, random ones included (Feas-Rnd draws from ``g0``).
2. If B is *memoryless* (its action depends on the current state only), then
   ``Q(s, B(s)) = V(s)`` and ``V(s') = Q(s, a)`` for ``s'`` the state after ``a`` (a forced move
   to the depot changes nothing: both plays make it). The chosen ``a_t`` maximises ``Q`` over a
   set that holds ``B(s_t)``, so ``V(s_{t+1}) = Q(s_t, a_t) >= Q(s_t, B(s_t)) = V(s_t)``: ``V``
   never decreases along the planner's own episode, and at the end ``V`` is the planner's
   completion, at the start B's. BiG-MRTA is memoryless: its incremental weight caches are
   keyed on the state object (a copy is a new object, recomputed in full, and the incremental
   path is bit-identical to a full one) and on small bigraphs the hungarian matcher is scipy's,
   solved from scratch at every call.
3. For a base that is *not* memoryless (the warm-started ``dynamic`` matcher breaks ties
   between equally heavy matchings by its history; a random policy's generator advances) the
   planner is *fortified*: it keeps the best complete continuation found so far (the
   incumbent: its actions and its score) and leaves it only for a continuation that completes
   strictly more. The incumbent's score never decreases, the first incumbent is B's own
   episode (point 1), and the planner's episode is the last incumbent played out, so rollout(B)
   >= B for every B that is deterministic once reset. For a memoryless B the incumbent's next
   action is B's own choice and fortification changes nothing.

What the argument needs, and how the planner provides it: every continuation resets the base
with a fresh copy of ``g0`` (a continuation from B's own choice reproduces what B would do); it
plays a copy of the state (playing never touches the real state, and caches keyed on the state
object recompute); the problem is deterministic. It does not hold, and is not claimed, with a
truncated ``horizon`` (continuations are then scored by the tasks completed or fully reserved
by then, and the incumbent is not used) or on variant scenarios: the copy knows no future
release or failure, so a continuation is a prediction; the incumbent is dropped as soon as the
real state departs from it (robot, time and ``state.version`` are checked at every decision).
(One leak remains in the copy: docs/optimality.md, "The rollout planner".)

Speed: a continuation calls the Problem's ``decisions()`` generator, ``step`` and the base's
``decide`` directly (no ``run_episode``, no per-decision checks of the base's output: the
planner's own action is checked by the Allocator), reuses one base object for all candidates,
and skips the incumbent's continuation (its score is known). A continuation is abandoned as
soon as an upper bound on what it can still complete (the tasks fully reserved plus those some
active robot could still reach by their deadline, since any later route reaches a task no
earlier than the direct trip; 1e-6 s of slack for rounding) cannot beat the best so far: it
could not be chosen, so pruning changes no decision. ``processes`` > 1 spreads the candidates
over worker processes (started once, with "spawn"); the decisions are the same as in-process.
"""

from __future__ import annotations

import copy
import multiprocessing
import re
import weakref
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from mrta import plugins
from mrta.allocator import Allocator
from mrta.interfaces import DEPOT, Policy, Problem, TransportState
from mrta.scenario import DEFAULT_PROBLEM

#: Slack on a deadline in the pruning bound, s: a route through other nodes reaches a task no
#: earlier than the direct trip in exact arithmetic; floating-point sums may differ by an ulp.
_SLACK = 1e-6
#: One plan entry: (robot, time s, state.version, action) at a decision with a choice.
PlanStep = tuple[int, float, int, int]


@runtime_checkable
class SupportsPreferences(Protocol):
    """An optional method of a direct policy: its actions for ``robot``, most preferred first.

    The rollout planner takes the policy's chosen action first, then these (tasks 1..N_T and
    the depot 0; infeasible or repeated ones are skipped), as its candidates.
    """

    def preferences(self, state: Any, robot: int) -> Sequence[int]: ...


@dataclass
class _Line:
    """A continuation: its first action, the tasks it completes, its later decisions."""

    action: int
    score: int
    plan: list[PlanStep]
    start: int = 0  # where in ``plan`` the next decision is


def _check_int(field: str, value: object, low: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{field}: {value!r} must be an integer >= {low}")
    if value < low:
        raise ValueError(f"{field}: {value!r} must be an integer >= {low}")
    return int(value)


def parse_base_options(base: str, options: Mapping[str, Any] | str | None) -> dict[str, Any]:
    """``base_options`` as keyword arguments of ``Allocator(base, ...)``.

    A mapping is used as it is; a string ``"KEY=VALUE,KEY=VALUE"`` (``;`` separates too) is
    typed by the base plugin's signature (``Registry.parse_options``); ``matcher=NAME`` chooses
    an incentive base's matcher. ValueError names the bad item.
    """
    if options is None:
        return {}
    if isinstance(options, Mapping):
        return dict(options)
    if not isinstance(options, str):
        raise ValueError(f"base_options: {options!r} must be a dict or a 'KEY=VALUE,...' string")
    raw: dict[str, str] = {}
    for item in filter(None, (part.strip() for part in re.split(r"[,;]", options))):
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise ValueError(f"base_options: {item!r} must be KEY=VALUE (in {options!r})")
        raw[key.strip()] = value.strip()
    out: dict[str, Any] = {}
    if "matcher" in raw:
        out["matcher"] = raw.pop("matcher")
    reg = plugins.registry()
    kind = "incentive" if base in reg.entries["incentive"] else "policy"
    try:
        out.update(reg.parse_options(kind, base, raw))
    except ValueError as exc:
        raise ValueError(f"base_options: {exc}") from None
    return out


class RolloutPolicy(Policy[TransportState]):
    """Rollout of a base allocator (see the module docstring for the rule and its guarantee).

    Args:
        base: the registered allocator (incentive or policy) played in the continuations.
        k: candidate tasks besides the depot (the base's own choice is always one), >= 0.
        horizon: None plays each continuation to the end of the episode; an int truncates it
            after that many decisions and scores it by the tasks completed or fully reserved
            by then (faster, no guarantee).
        processes: worker processes the candidates are spread over (1: in this process).
        base_options: options of the base: a dict, or ``"KEY=VALUE,..."`` text typed by the
            base plugin's signature (``matcher=NAME`` picks an incentive base's matcher).
    """

    name = "rollout"
    label = "Rollout"
    problems = ("collective-transport",)
    benchmark = False  # a yardstick, slow on large sizes: not in the default `mrta benchmark` set

    def __init__(
        self,
        base: str = "bigmrta",
        k: int = 5,
        horizon: int | None = None,
        processes: int = 1,
        base_options: Mapping[str, Any] | str | None = None,
    ) -> None:
        if not isinstance(base, str) or not base:
            raise ValueError(f"base: {base!r} must be the name of a registered allocator")
        self.k = _check_int("k", k, 0)
        self.horizon = None if horizon is None else _check_int("horizon", horizon, 1)
        self.processes = _check_int("processes", processes, 1)
        self.base_name = base
        self.base_options = parse_base_options(base, base_options)
        try:
            self.base = Allocator(base, check=False, **self.base_options)
        except ValueError as exc:
            raise ValueError(f"base: {exc}") from None
        part = self.base.policy if self.base.policy is not None else self.base.incentive
        base_label = getattr(part, "label", None) or base
        self.label = f"Rollout ({base_label})"
        self._problem: Problem[Any] | None = None
        self._rng0: np.random.Generator = np.random.default_rng(0)
        # The incumbent: the plan being followed (decisions after the last one taken), where it
        # is, the tasks it completes and the real state it belongs to.
        self._plan: list[PlanStep] | None = None
        self._pos = 0
        self._plan_score = 0
        self._plan_state: weakref.ref[Any] | None = None
        self._pool: ProcessPoolExecutor | None = None
        self._finalizer: weakref.finalize | None = None

    def __repr__(self) -> str:
        return (
            f"RolloutPolicy(base={self.base_name!r}, k={self.k}, horizon={self.horizon}, "
            f"processes={self.processes})"
        )

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_pool"] = state["_finalizer"] = state["_plan_state"] = None
        state["_plan"] = None
        return state

    # ---- the Policy ------------------------------------------------------------------------
    def reset(self, scenario: Any, rng: np.random.Generator) -> None:
        """Start an episode: keep a copy of the generator as it is now (every continuation
        resets the base with a fresh copy of it) and forget the plan."""
        self._rng0 = copy.deepcopy(rng)
        self._plan = None
        self._plan_state = None
        name = getattr(scenario, "problem", DEFAULT_PROBLEM)
        if self._problem is None or self._problem.name != name:
            self._problem = plugins.create("problem", name)

    def decide(self, state: TransportState, robot: int) -> int:
        """The candidate whose continuation completes most tasks (see the module docstring).

        An exception in the base (or an action of the base that the rules refuse) is raised
        again as a RuntimeError naming the base, chained to the original.
        """
        if not state.feasible[robot].any():
            return DEPOT
        try:
            return self._decide(state, robot)
        except Exception as exc:
            raise RuntimeError(
                f"base {self.base_name!r} in a continuation: {type(exc).__name__}: {exc}"
            ) from exc

    def _decide(self, state: TransportState, robot: int) -> int:
        incumbent = None if self.horizon is not None else self._follow(state, robot)
        own, candidates = self.candidates(state, robot)
        best = incumbent
        jobs: list[int | None] = []  # None: the base's own play (it decides itself first)
        if best is None or own != best.action:
            jobs.append(None)
        jobs += [a for a in candidates if a != own and (best is None or a != best.action)]
        if self.processes > 1 and len(jobs) > 1:
            lines = self._evaluate_in_workers(state, robot, jobs, best)
        else:
            lines = self._evaluate(state, robot, jobs, best)
        for line in lines:
            if line is not None and (best is None or line.score > best.score):
                best = line
        assert best is not None  # the first job is never pruned without an incumbent
        if self.horizon is None:
            self._plan, self._pos, self._plan_score = best.plan, best.start, best.score
            try:
                self._plan_state = weakref.ref(state)
            except TypeError:  # a state that cannot be weakly referenced: no incumbent
                self._plan = self._plan_state = None
        return best.action

    # ---- candidates and continuations ---------------------------------------------------------
    def candidates(self, state: TransportState, robot: int) -> tuple[int, list[int]]:
        """(the base's own choice, the candidates in preference order: that choice, the base's
        ``k`` most preferred feasible tasks, the depot).

        The base is freshly reset and decides on a copy of ``state``, as in every continuation.
        """
        base = self.base
        self._reset_base(state)
        view = _copy(state)
        own = int(base.decide(view, robot))
        feasible = np.flatnonzero(view.feasible[robot])
        order: list[int]
        if base.incentive is not None:
            row = base.weights(view)[robot, feasible]
            order = (feasible[np.argsort(-row, kind="stable")] + 1).tolist()
        elif isinstance(base.policy, SupportsPreferences):
            allowed = set((feasible + 1).tolist())
            order = [int(a) for a in base.policy.preferences(view, robot)]
            order = [a for a in order if a in allowed]
        else:
            soon = view.arrival[robot, feasible]
            order = (feasible[np.argsort(soon, kind="stable")] + 1).tolist()
        preferred = list(dict.fromkeys(([own] if own != DEPOT else []) + order))
        return own, list(dict.fromkeys([own, *preferred[: self.k], DEPOT]))

    def continuation(self, state: TransportState, robot: int, action: int | None = None) -> int:
        """Tasks completed (or fully reserved, with a ``horizon``) when ``robot`` takes
        ``action`` now (None: the base's own choice) and the freshly reset base plays on from
        a known-only copy of ``state``. ``state`` itself is not changed."""
        line = self._play(state, robot, action, threshold=None)
        assert line is not None
        return line.score

    def _evaluate(
        self, state: Any, robot: int, jobs: Sequence[int | None], best: _Line | None
    ) -> list[_Line | None]:
        """Play the continuations of ``jobs`` in order; each must beat the best so far."""
        out: list[_Line | None] = []
        score = None if best is None else best.score
        for first in jobs:
            line = self._play(state, robot, first, threshold=score)
            out.append(line)
            if line is not None and (score is None or line.score > score):
                score = line.score
        return out

    def _reset_base(self, state: Any) -> None:
        self.base.reset(state.scenario, copy.deepcopy(self._rng0))

    def _play(
        self, state: Any, robot: int, first: int | None, threshold: int | None
    ) -> _Line | None:
        """The continuation of ``state`` after ``robot`` takes ``first`` (None: the base
        decides); None when it is abandoned, unable to complete more than ``threshold``."""
        problem = self._problem
        if problem is None:
            self.reset(state.scenario, self._rng0)
            problem = self._problem
            assert problem is not None
        self._reset_base(state)
        view = _copy(state)
        decide = self.base.decide
        step = problem.step
        action = int(decide(view, robot)) if first is None else first
        step(view, robot, action)
        plan: list[PlanStep] = []
        add = plan.append
        horizon = self.horizon
        taken = 1
        deadline = view.deadline + _SLACK
        if threshold is not None and _bound(view, deadline) <= threshold:
            return None
        for r, has_choice in problem.decisions(view):
            if horizon is not None and taken >= horizon:
                break
            if has_choice:
                a = decide(view, r)
                add((r, view.time, view.version, a))
                step(view, r, a)
                if threshold is not None and _bound(view, deadline) <= threshold:
                    return None
            else:
                step(view, r, DEPOT)
            taken += 1
        score = int(np.count_nonzero(view.task_unreserved == 0))
        return _Line(action, score, plan)

    def _follow(self, state: Any, robot: int) -> _Line | None:
        """The incumbent's next decision, if the real state is where the plan said it would be."""
        plan = self._plan
        ours = self._plan_state is not None and self._plan_state() is state
        if plan is None or not ours:
            return None
        if self._pos >= len(plan):
            self._plan = None
            return None
        r, t, version, action = plan[self._pos]
        if r != robot or t != state.time or version != state.version:
            self._plan = None  # an event the copy did not know, or another caller's decision
            return None
        if action != DEPOT and not state.feasible[robot, action - 1]:
            self._plan = None
            return None
        return _Line(action, self._plan_score, plan, self._pos + 1)

    # ---- worker processes -----------------------------------------------------------------
    def _evaluate_in_workers(
        self, state: Any, robot: int, jobs: Sequence[int | None], best: _Line | None
    ) -> list[_Line | None]:
        """``_evaluate`` with the jobs dealt round-robin to the worker processes (each chunk
        keeps the candidates' order, so the decision is the one ``_evaluate`` takes)."""
        pool = self._workers()
        packed = _pack(_copy(state))
        score = None if best is None else best.score
        n = min(self.processes, len(jobs))
        futures: list[Future[list[_Line | None]]] = [
            pool.submit(_work, packed, robot, list(jobs[j::n]), score, self._rng0) for j in range(n)
        ]
        out: list[_Line | None] = [None] * len(jobs)
        for j, future in enumerate(futures):
            for i, line in zip(range(j, len(jobs), n), future.result(), strict=True):
                out[i] = line
        return out

    def _workers(self) -> ProcessPoolExecutor:
        if self._pool is None:
            config = {
                "base": self.base_name,
                "k": self.k,
                "horizon": self.horizon,
                "base_options": self.base_options,
            }
            self._pool = ProcessPoolExecutor(
                max_workers=self.processes,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
                initargs=(config,),
            )
            self._finalizer = weakref.finalize(self, self._pool.shutdown, wait=False)
        return self._pool

    def close(self) -> None:
        """Stop the worker processes (if any); they start again when needed."""
        if self._finalizer is not None:
            self._finalizer()
        self._pool = self._finalizer = None


def _copy(state: Any) -> Any:
    """A known-only copy of ``state`` (``state.copy(known_only=True)``); ValueError if the
    state offers no copy."""
    make = getattr(state, "copy", None)
    if make is None:
        raise ValueError(
            f"rollout: the state ({type(state).__name__}) has no copy(known_only=True) to "
            "play ahead from"
        )
    return make(known_only=True)


def _bound(view: Any, deadline: np.ndarray) -> int:
    """An upper bound on the tasks ``view``'s episode can still complete: those fully
    reserved, and those some active robot could still reach by their deadline."""
    arrival = view.arrival
    out = view.robot_retired | view.robot_failed
    if out.any():
        if out.all():
            return int(np.count_nonzero(view.task_unreserved == 0))
        arrival = arrival[~out]
    reach = arrival.min(axis=0) <= deadline
    reach |= view.task_unreserved == 0
    return int(np.count_nonzero(reach))


# ---- state transport and the worker side ------------------------------------------------------
def _pack(state: Any) -> tuple[type, dict[str, Any], dict[str, str], list[str]]:
    """A picklable form of a state object whose public arrays are read-only views of its own
    private arrays (pickling would turn a view into an independent array)."""
    d = state.__dict__
    owners = {id(v): key for key, v in d.items() if isinstance(v, np.ndarray)}
    views: dict[str, str] = {}
    plain: dict[str, Any] = {}
    for key, value in d.items():
        base = getattr(value, "base", None) if isinstance(value, np.ndarray) else None
        if (
            base is not None
            and id(base) in owners
            and owners[id(base)] != key
            and _whole_view(value, base)
        ):
            views[key] = owners[id(base)]
        else:
            plain[key] = value  # a partial view (a slice) travels as its own copy
    readonly = [k for k, v in plain.items() if isinstance(v, np.ndarray) and not v.flags.writeable]
    return type(state), plain, views, readonly


def _whole_view(view: np.ndarray, base: np.ndarray) -> bool:
    """True when ``view`` shows all of ``base``, element for element."""
    return (
        view.shape == base.shape
        and view.strides == base.strides
        and view.dtype == base.dtype
        and view.__array_interface__["data"][0] == base.__array_interface__["data"][0]
    )


def _unpack(packed: tuple[type, dict[str, Any], dict[str, str], list[str]]) -> Any:
    cls, plain, views, readonly = packed
    state: Any = object.__new__(cls)
    state.__dict__.update(plain)
    for key in readonly:
        plain[key].flags.writeable = False
    for key, owner in views.items():
        view = plain[owner].view()
        view.flags.writeable = False
        state.__dict__[key] = view
    return state


_WORKER: RolloutPolicy | None = None


def _init_worker(config: dict[str, Any]) -> None:
    global _WORKER
    _WORKER = RolloutPolicy(**config)


def _work(
    packed: tuple[type, dict[str, Any], dict[str, str], list[str]],
    robot: int,
    jobs: list[int | None],
    threshold: int | None,
    rng0: np.random.Generator,
) -> list[_Line | None]:
    worker = _WORKER
    assert worker is not None
    state = _unpack(packed)
    worker.reset(state.scenario, rng0)
    best = None if threshold is None else _Line(DEPOT, threshold, [])
    return worker._evaluate(state, robot, jobs, best)
