"""Checkers for plugin authors, and the independent referee of traces.

Run them in your plugin's tests (Gymnasium's ``check_env`` is the model)::

    from mrta.testing import check_incentive, check_matcher, check_policy, check_trace

    def test_my_incentive_keeps_the_contract():
        check_incentive(MyIncentive())          # or a registered name: check_incentive("mine")

    def test_my_episodes_obey_the_rules():
        check_trace(Allocator(incentive=MyIncentive()).run(generate_scenario(20, 4, seed=0)))

``check_incentive``, ``check_matcher`` and ``check_policy`` play a few small seeded scenarios
(or bigraphs) and check the contract of :mod:`mrta.interfaces` and docs/problem.md; the first
broken rule raises :class:`CheckError`, an ``AssertionError`` (so pytest reports it as a
failed assertion, and it is never mistaken for a ``ValueError`` the plugin raised itself)
naming the plugin, the check and the decision (robot, time) or the bigraph. An exception the
plugin raises is reported the same way, chained to the original.

``check_trace`` is the referee of the ``mrta-trace/1`` format (docs/formats.md): it replays the
episode from the scenario and the decisions alone, with its own straightforward statement of
the rules of docs/problem.md (it shares no code with the Problem that played it), and returns
the list of broken rules (or raises it).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.optimize import linear_sum_assignment

from mrta import plugins
from mrta.files import read_json
from mrta.interfaces import DEPOT, IncentiveModel, Matcher, Policy, Problem
from mrta.problems.collective_transport import CollectiveTransport
from mrta.scenario import Scenario, generate_scenario

__all__ = [
    "CheckError",
    "check_incentive",
    "check_matcher",
    "check_policy",
    "check_trace",
    "default_scenarios",
]

#: The trace format the referee judges (docs/formats.md).
TRACE_FORMAT = "mrta-trace/1"
#: Decisions after which an episode played by a checker is declared endless.
MAX_DECISIONS = 20_000
#: Broken rules after which the referee stops replaying a trace.
MAX_ERRORS = 50


class CheckError(AssertionError):
    """A plugin broke its contract, or a trace broke the rules.

    Attributes:
        plugin: what was checked (``"incentive 'bigmrta'"``, ``"trace"``).
        check: the name of the broken check (``"shape"``, ``"deterministic"``, ...).
        robot, time: the decision where it broke (None where none applies), time in s.
        errors: every broken rule found (``check_trace`` lists them all; the plugin checkers
            stop at the first).
    """

    def __init__(
        self,
        message: str,
        *,
        plugin: str,
        check: str,
        robot: int | None = None,
        time: float | None = None,
        errors: Sequence[str] = (),
    ) -> None:
        super().__init__(message)
        self.plugin = plugin
        self.check = check
        self.robot = robot
        self.time = time
        self.errors = list(errors) or [message]


def default_scenarios() -> list[Scenario]:
    """The small seeded scenarios the checkers play by default: few and many robots per task,
    a small payload (many depot trips) and a short range (robots retire early)."""
    return [
        generate_scenario(8, 3, seed=0),
        generate_scenario(14, 4, seed=1, capacity=3),
        generate_scenario(4, 6, seed=2),
        generate_scenario(10, 2, seed=3, range=1.5),
    ]


# ---- the plugin checkers -------------------------------------------------------------------


def _label(kind: str, part: object) -> str:
    return f"{kind} {getattr(part, 'name', '') or type(part).__name__!r}"


def _build(kind: str, part: Any, options: Mapping[str, Any], method: str) -> Any:
    """``part`` itself, or the registered ``kind`` of that name built with ``options``."""
    if isinstance(part, str):
        return plugins.create(kind, part, **options)
    if options:
        raise ValueError(f"check_{kind}: options {sorted(options)} apply only to a plugin name")
    if not callable(getattr(part, method, None)):
        raise ValueError(
            f"check_{kind}: {part!r} has no {method}() method: not a {kind} (nor the name of a "
            f"registered one)"
        )
    return part


class _Decision:
    """Where a check is: the scenario played and the decision (robot, time, s)."""

    def __init__(self, caller: str, plugin: str, scenario: int, sc: Scenario, seed: int) -> None:
        self.caller, self.plugin = caller, plugin
        self.where = f"scenario {scenario} ({sc.n_tasks} tasks, {sc.n_robots} robots), seed {seed}"
        self.robot: int | None = None
        self.time: float | None = None

    def fail(self, check: str, detail: str, cause: BaseException | None = None) -> CheckError:
        at = self.where
        if self.robot is not None and self.time is not None:
            at = f"decision of robot {self.robot} at t={self.time:.3f} s, {at}"
        error = CheckError(
            f"{self.caller}: {self.plugin} fails check {check!r} at the {at}: {detail}",
            plugin=self.plugin,
            check=check,
            robot=self.robot,
            time=self.time,
        )
        error.__cause__ = cause
        return error

    def call(self, check: str, func: Callable[..., Any], *args: Any) -> Any:
        """``func(*args)``; anything it raises becomes a CheckError chained to it."""
        try:
            return func(*args)
        except CheckError:
            raise
        except Exception as exc:
            raise self.fail(check, f"raised {type(exc).__name__}: {exc}", exc) from exc


#: One decision as a checker records it: robot, time (s), and what the plugin answered.
_Record = tuple[int, float, Any]


def _play(
    part: IncentiveModel[Any] | Policy[Any],
    problem: Problem[Any],
    scenario: Scenario,
    seed: int,
    at: _Decision,
    answer: Callable[[Any, int, _Decision], tuple[Any, int]],
) -> list[_Record]:
    """One episode: ``answer(state, robot, at)`` gives (what to record, action to take)."""
    state = problem.reset(scenario)
    at.robot = at.time = None
    at.call("reset", part.reset, scenario, np.random.default_rng(seed))
    records: list[_Record] = []
    for count, (robot, has_choice) in enumerate(problem.decisions(state)):
        if count >= MAX_DECISIONS:
            raise at.fail("episode ends", f"no end after {MAX_DECISIONS} decisions")
        at.robot, at.time = robot, float(state.time)
        action = DEPOT
        if has_choice:
            value, action = answer(state, robot, at)
            records.append((robot, float(state.time), value))
        try:
            problem.step(state, robot, action)
        except ValueError as exc:
            raise at.fail("valid action", str(exc), exc) from exc
    return records


def _same(first: list[_Record], again: list[_Record], at: _Decision, check: str, why: str) -> None:
    """Two plays of one scenario and seed must agree decision by decision."""
    for (robot, time, a), (robot2, time2, b) in zip(first, again, strict=False):
        at.robot, at.time = robot, time
        if (robot, time) != (robot2, time2):
            raise at.fail(check, f"{why}: the episodes diverged before this decision")
        equal = np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
        if not equal:
            raise at.fail(check, f"{why}: the answer differs ({_short(a)} then {_short(b)})")
    if len(first) != len(again):
        at.robot = at.time = None
        raise at.fail(check, f"{why}: {len(first)} decisions, then {len(again)}")


def _short(value: Any) -> str:
    if isinstance(value, np.ndarray):
        return np.array2string(value, precision=4, threshold=12, edgeitems=2).replace("\n", "")
    return repr(value)


def _check_replays(
    caller: str,
    label: str,
    part: IncentiveModel[Any] | Policy[Any],
    scenarios: Sequence[Scenario] | None,
    seed: int,
    problem: Problem[Any] | None,
    answer: Callable[[Any, int, _Decision], tuple[Any, int]],
) -> None:
    """Play every scenario; the first twice in a row (same seed, same answers) and once more
    at the end (``reset`` forgets the episodes in between)."""
    scenarios = default_scenarios() if scenarios is None else list(scenarios)
    if not scenarios:
        raise ValueError(f"{caller}: scenarios is empty")
    problem = problem or CollectiveTransport()
    plays = []
    for k, scenario in enumerate(scenarios):
        at = _Decision(caller, label, k, scenario, seed + k)
        plays.append(_play(part, problem, scenario, seed + k, at, answer))
        if k == 0:
            again = _play(part, problem, scenario, seed, at, answer)
            _same(plays[0], again, at, "deterministic", "same scenario and seed twice")
    at = _Decision(caller, label, 0, scenarios[0], seed)
    last = _play(part, problem, scenarios[0], seed, at, answer)
    _same(plays[0], last, at, "reset", "replayed after other episodes (reset not honoured?)")


def check_incentive(
    incentive: IncentiveModel[Any] | str,
    scenarios: Sequence[Scenario] | None = None,
    *,
    seed: int = 0,
    problem: Problem[Any] | None = None,
    **options: Any,
) -> None:
    """Check an incentive against the IncentiveModel contract; CheckError at the first break.

    Plays every scenario (default :func:`default_scenarios`) with the incentive's weights
    matched exactly (scipy's ``linear_sum_assignment``) and checks, at every decision with a
    choice, that ``weights(state)`` is an array of shape (N_R, N_T) of real numbers (not
    complex, not bool, not objects), finite and >= 0. Weights on infeasible edges may be
    anything >= 0 (the Allocator masks them). It checks too that one scenario and seed give the
    same weights twice (``reset(scenario, rng)`` is called with a generator seeded from
    ``seed``: draw randomness only from it) and again after other episodes (``reset`` is
    honoured: nothing carries over from one episode to the next).

    Args:
        incentive: an IncentiveModel, or the name of a registered incentive.
        scenarios: the scenarios to play (small ones keep it fast).
        seed: the seed of the first scenario's episodes (scenario k uses ``seed + k``).
        problem: the rules (default: collective-transport).
        **options: built into the named incentive (``check_incentive("bigcam", tasks=10)``).

    Raises:
        CheckError: naming the incentive, the check and the decision (robot, time).
        ValueError: ``incentive`` is neither an IncentiveModel nor a registered name.
    """
    model = _build("incentive", incentive, options, "weights")
    label = _label("incentive", model)

    def answer(state: Any, robot: int, at: _Decision) -> tuple[Any, int]:
        raw = at.call("weights", model.weights, state)
        weights = _checked_weights(raw, state.feasible.shape, at)
        masked = np.where(state.feasible, weights, 0.0)
        rows, cols = linear_sum_assignment(masked, maximize=True)
        action = DEPOT
        for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
            if r == robot and masked[r, c] > 0:
                action = c + 1
        return weights, action

    _check_replays("check_incentive", label, model, scenarios, seed, problem, answer)


def _checked_weights(raw: Any, shape: tuple[int, ...], at: _Decision) -> np.ndarray:
    if not isinstance(raw, np.ndarray):
        raise at.fail("array", f"weights returned a {type(raw).__name__}, not a numpy array")
    if raw.shape != shape:
        raise at.fail("shape", f"weights have shape {raw.shape}, expected (N_R, N_T) = {shape}")
    if raw.dtype.kind not in "iuf":
        raise at.fail("real numbers", f"weights of dtype {raw.dtype} are not real numbers")
    weights = raw.astype(np.float64)  # a copy: the incentive may reuse its buffer
    if not np.isfinite(weights).all():
        r, i = np.argwhere(~np.isfinite(weights))[0]
        raise at.fail("finite", f"weight [{r}, {i}] = {raw[r, i]} is not finite")
    if (weights < 0).any():
        r, i = np.argwhere(weights < 0)[0]
        raise at.fail("non-negative", f"weight [{r}, {i}] = {raw[r, i]} is negative")
    return weights


def check_policy(
    policy: Policy[Any] | str,
    scenarios: Sequence[Scenario] | None = None,
    *,
    seed: int = 0,
    problem: Problem[Any] | None = None,
    **options: Any,
) -> None:
    """Check a policy against the Policy contract; CheckError at the first break.

    Plays every scenario (default :func:`default_scenarios`) and checks, at every decision
    with a choice, that ``decide(state, robot)`` returns an int (not a bool, not a float) that
    ``problem.check_action`` accepts (0 = depot, or a feasible task 1..N_T), and that one
    scenario and seed give the same actions twice and again after other episodes (``reset``
    is honoured). Works for any Policy, an :class:`mrta.Allocator` included.

    Args:
        policy: a Policy, or the name of a registered policy.
        scenarios: the scenarios to play (small ones keep it fast).
        seed: the seed of the first scenario's episodes (scenario k uses ``seed + k``).
        problem: the rules (default: collective-transport).
        **options: built into the named policy (``check_policy("feasrnd", seed=3)``).

    Raises:
        CheckError: naming the policy, the check and the decision (robot, time).
        ValueError: ``policy`` is neither a Policy nor a registered name.
    """
    part = _build("policy", policy, options, "decide")
    label = _label("policy", part)
    rules = problem or CollectiveTransport()

    def answer(state: Any, robot: int, at: _Decision) -> tuple[Any, int]:
        action = at.call("decide", part.decide, state, robot)
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise at.fail("int action", f"decide returned {action!r}, not an int")
        try:
            action = rules.check_action(state, robot, action)
        except ValueError as exc:
            raise at.fail("valid action", str(exc), exc) from exc
        return action, action

    _check_replays("check_policy", label, part, scenarios, seed, rules, answer)


# ---- the matcher checker -------------------------------------------------------------------


#: The fixed bigraphs every matcher must accept: empty and all-zero ones, and a few tiny ones.
_FIXED_BIGRAPHS = (
    np.zeros((0, 0)),
    np.zeros((0, 3)),
    np.zeros((3, 0)),
    np.zeros((3, 4)),
    np.zeros((4, 3)),
    np.ones((1, 1)),
    np.ones((3, 3)),
    np.full((2, 5), 2.0),
)


def _bigraphs(seed: int, trials: int) -> list[list[np.ndarray]]:
    """The fixed bigraphs, then seeded sequences of bigraphs, each like an episode's: the next
    one changes a robot's row and may drop a task's column (fully reserved). Integer weights
    (every other sequence) make ties."""
    rng = np.random.default_rng(seed)
    sequences = [[w] for w in _FIXED_BIGRAPHS]
    shapes = [(int(rng.integers(1, 9)), int(rng.integers(1, 9))) for _ in range(trials)]
    shapes.append((44, 230))  # large enough for the warm-started paths of hungarian
    for k, (n_r, n_t) in enumerate(shapes):
        density = 0.08 if n_r * n_t > 1000 else float(rng.choice([0.2, 0.5, 1.0]))
        ties = k % 2 == 0

        def draw(size: tuple[int, ...], ties: bool = ties, density: float = density) -> Any:
            values = rng.integers(1, 4, size=size) if ties else rng.uniform(0.01, 1.0, size=size)
            return values * (rng.random(size) < density)

        weights = draw((n_r, n_t)).astype(np.float64)
        sequence = [weights.copy()]
        for _ in range(4):
            weights[rng.integers(n_r)] = draw((n_t,))
            if rng.random() < 0.5:
                weights[:, rng.integers(n_t)] = 0.0
            sequence.append(weights.copy())
        sequences.append(sequence)
    return sequences


def check_matcher(
    matcher: Matcher | str, *, seed: int = 0, trials: int = 12, **options: Any
) -> None:
    """Check a matcher against the Matcher contract; CheckError at the first break.

    Hands it empty (0 rows or 0 columns) and all-zero bigraphs and ``trials`` seeded random
    ones (1..8 rows and columns, sparse to dense, with and without ties, plus one 44 x 230),
    each in a sequence that changes one row and may zero one column from call to call, as an
    episode does; ``prepare`` and ``reset`` are called before each sequence. Every answer must
    be an (N_R,) array of ints in -1..N_T-1, with no column twice, only positive-weight edges
    matched, and a total weight equal to the maximum (scipy's ``linear_sum_assignment``; which
    of several equally heavy matchings is free). The input is read-only and must stay so.
    Replaying the first random sequence at once, and again after all the others, must give the
    same answers (deterministic; ``reset`` forgets any warm state).

    Args:
        matcher: a Matcher, or the name of a registered matcher.
        seed: seeds the random bigraphs.
        trials: how many random sequences.
        **options: built into the named matcher.

    Raises:
        CheckError: naming the matcher, the check and the bigraph (its weights when small).
        ValueError: ``matcher`` is neither a Matcher nor a registered name.
    """
    part = _build("matcher", matcher, options, "match")
    label = _label("matcher", part)
    sequences = _bigraphs(seed, trials)
    first = len(_FIXED_BIGRAPHS)  # the first random sequence, played three times
    order = [first, first, *(k for k in range(len(sequences)) if k != first), first]
    if len(sequences) <= first:
        order = list(range(len(sequences)))
    answers: dict[int, list[np.ndarray]] = {}
    for play, k in enumerate(order):
        got = _match_sequence(part, label, k, sequences[k])
        if k not in answers:
            answers[k] = got
            continue
        check, why = (
            ("deterministic", "replayed at once")
            if play == 1
            else ("reset", "replayed after other bigraphs (reset not honoured?)")
        )
        for step, (a, b) in enumerate(zip(answers[k], got, strict=True)):
            if not np.array_equal(a, b):
                raise _matcher_error(
                    label,
                    check,
                    k,
                    step,
                    sequences[k][step],
                    f"{why} it answers {b.tolist()}, first it answered {a.tolist()}",
                )


def _matcher_error(
    label: str, check: str, k: int, step: int, weights: np.ndarray, detail: str
) -> CheckError:
    shown = ""
    if weights.size <= 64:
        shown = "\nweights =\n" + np.array2string(weights, precision=4)
    return CheckError(
        f"check_matcher: {label} fails check {check!r} on bigraph {k}, call {step} "
        f"({weights.shape[0]} x {weights.shape[1]}): {detail}{shown}",
        plugin=label,
        check=check,
    )


def _match_sequence(
    part: Matcher, label: str, k: int, sequence: list[np.ndarray]
) -> list[np.ndarray]:
    n_r, n_t = sequence[0].shape

    def fail(check: str, step: int, detail: str) -> CheckError:
        return _matcher_error(label, check, k, step, sequence[step], detail)

    try:
        for method, args in (("prepare", (n_r, n_t)), ("reset", ())):
            call = getattr(part, method, None)  # both optional for a matcher
            if call is not None:
                call(*args)
    except Exception as exc:
        raise fail("reset", 0, f"prepare/reset raised {type(exc).__name__}: {exc}") from exc
    answers = []
    for step, weights in enumerate(sequence):
        given = weights.copy()
        given.flags.writeable = False
        try:
            raw = part.match(given)
        except Exception as exc:
            raise fail("match", step, f"raised {type(exc).__name__}: {exc}") from exc
        if not np.array_equal(given, weights):
            raise fail("input unchanged", step, "the weights were modified")
        out = np.asarray(raw)
        rows, cols = weights.shape
        if out.shape != (rows,):
            raise fail("shape", step, f"returned shape {out.shape}, expected (N_R,) = ({rows},)")
        if out.dtype.kind not in "iu":
            raise fail("ints", step, f"returned dtype {out.dtype}, expected integers")
        out = out.astype(np.int64)
        if out.size and (out.min() < -1 or out.max() >= cols):
            raise fail("range", step, f"returned {out.tolist()}: columns must be in -1..{cols - 1}")
        matched = np.flatnonzero(out >= 0)
        taken = out[matched]
        if np.unique(taken).size != taken.size:
            raise fail("column once", step, f"returned {out.tolist()}: a column matched twice")
        if (weights[matched, taken] <= 0).any():
            r = int(matched[weights[matched, taken] <= 0][0])
            raise fail(
                "positive edges",
                step,
                f"returned {out.tolist()}: robot {r} matched to column {out[r]} of weight "
                f"{weights[r, out[r]]} (0 is no edge)",
            )
        total = float(weights[matched, taken].sum())
        r_opt, c_opt = linear_sum_assignment(weights, maximize=True)
        best = float(weights[r_opt, c_opt].sum())
        if total < best - 1e-9 * max(1.0, best):
            raise fail(
                "maximum weight",
                step,
                f"returned {out.tolist()} of total weight {total:.12g}; the maximum is {best:.12g}",
            )
        answers.append(out)
    return answers


# ---- the trace referee ---------------------------------------------------------------------


@runtime_checkable
class SupportsTrace(Protocol):
    """What plays an episode and hands out its trace (an :class:`mrta.Episode`)."""

    def to_trace(self) -> dict[str, Any]: ...


def check_trace(
    trace_or_path: Mapping[str, Any] | str | os.PathLike[str] | SupportsTrace,
    *,
    raise_on_error: bool = True,
) -> list[str]:
    """Referee an ``mrta-trace/1`` trace: the list of the rules it breaks (empty if none).

    The referee of the trace format (docs/formats.md). It replays the episode from the trace's
    scenario and decisions alone, with its own straightforward statement of the rules of
    docs/problem.md (it calls no Problem code), and checks:

    - the format: the fields and their types, robots 0..N_R-1, actions 0..N_T;
    - the order: the next to decide is the active robot with the earliest arrival, ties to
      the lowest index, at that arrival time; a robot leaves no record only when it retires
      (at the depot with no feasible task, or waiting with no later robot to wait for);
    - every action: a task must be feasible (demand left to reserve, payload left, reached by
      its deadline, home within range afterwards); it reserves min(payload, unreserved)
      units; the depot restores payload and range; waiting at the depot lasts until the next
      later decision time of another active robot; ``arrival`` is the time of the trip at the
      scenario's speed;
    - the end: every robot has retired at the depot, ``completed`` lists exactly the tasks
      whose whole demand was reserved (hence delivered by the deadline), ``completion_rate``
      is their fraction;
    - the variants (docs/problem.md, section 3): each robot's own capacity, range and speed;
      no task served before its release; no decision at or after a robot's failure, and a
      delivery that had not landed by then handed back (not counted as landed); a robot at
      the depot with nothing feasible waits for the next release or failure (a record with
      action 0) and retires only when none is to come; a chosen wait lasts until the next
      later event of any kind.

    Times and ranges are compared within 1e-9 (relative, at least 1e-9 s or km absolute).

    Args:
        trace_or_path: a trace object (the dict of ``Episode.to_trace()`` or of
            ``mrta.load_trace``; its ``scenario`` a dict or a Scenario), an ``Episode``, or
            the path of a trace file.
        raise_on_error: raise CheckError listing every broken rule (default); with False,
            return the list instead.

    Returns:
        The broken rules, one line each, naming the decision (index, robot, time); empty when
        the trace obeys every rule.

    Raises:
        CheckError: the trace breaks a rule (with ``raise_on_error``); ``.errors`` lists them.
        ValueError: the path cannot be read as JSON (there is no trace to referee).

    Example::

        >>> from mrta import Allocator, generate_scenario
        >>> check_trace(Allocator("bigmrta").run(generate_scenario(10, 2, seed=0)))
        []
    """
    if isinstance(trace_or_path, (str, os.PathLike)):
        data: Any = read_json(Path(trace_or_path))
    elif isinstance(trace_or_path, SupportsTrace):
        data = trace_or_path.to_trace()
    else:
        data = trace_or_path
    errors = _Referee().judge(data)
    if errors and raise_on_error:
        listing = "\n".join(f"  - {e}" for e in errors)
        raise CheckError(
            f"check_trace: the trace breaks {len(errors)} rule(s):\n{listing}",
            plugin="trace",
            check="rules",
            errors=errors,
        )
    return errors


def _real(value: object) -> bool:
    """A finite real JSON number of float range, not a bool."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond float range
        return False


def _integral(value: object) -> bool:
    """An integer JSON value of float range (an integral float like 3.0 included), not a bool."""
    if not _real(value):
        return False
    number = float(value)  # type: ignore[arg-type]  # a real number, checked above
    return number == int(number)


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


class _Referee:
    """One replay of a trace: the episode's state, kept in plain Python lists."""

    def judge(self, data: Any) -> list[str]:
        self.errors: list[str] = []
        records = self._read(data)
        if records is None:
            return self.errors
        try:
            self._replay(records)
        except _Stop as stop:
            self.errors.append(f"... replay stopped: {stop}")
        return self.errors

    def _fail(self, message: str, *, stop: str = "") -> None:
        """Record a broken rule; ``stop`` (why the replay cannot go on) ends the replay."""
        self.errors.append(message)
        if stop:
            raise _Stop(stop)
        if len(self.errors) >= MAX_ERRORS:
            raise _Stop(f"{MAX_ERRORS} broken rules")

    # -- the format ------------------------------------------------------------------------
    def _read(self, data: Any) -> list[tuple[int, float, int, int, float]] | None:
        """The decision records as (robot, time, action, delivered, arrival), or None with
        the format's broken rules in ``self.errors``."""
        if not isinstance(data, Mapping):
            self.errors.append(f"trace: a {type(data).__name__}, not a JSON object")
            return None
        if data.get("format") != TRACE_FORMAT:
            self.errors.append(f"format: {data.get('format')!r} is not {TRACE_FORMAT!r}")
        for key in ("scenario", "allocator", "decisions", "completed", "completion_rate"):
            if key not in data:
                self.errors.append(f"{key}: missing from the trace")
        if self.errors:
            return None
        scenario = data["scenario"]
        try:
            sc = scenario if isinstance(scenario, Scenario) else Scenario.from_dict(scenario)
        except ValueError as exc:
            self.errors.append(f"scenario.{exc}")
            return None
        except OverflowError:  # an integer beyond float range (Scenario should say so itself)
            self.errors.append("scenario: holds a number beyond the range of a float")
            return None
        self.sc = sc
        if not isinstance(data["allocator"], str):
            self.errors.append(f"allocator: {data['allocator']!r} is not a string")
        decisions, records = data["decisions"], []
        if not isinstance(decisions, list):
            self.errors.append(f"decisions: a {type(decisions).__name__}, not a list")
            decisions = []
        bounds: dict[str, int | None] = {
            "robot": sc.n_robots - 1,
            "action": sc.n_tasks,
            "delivered": None,
        }
        for k, rec in enumerate(decisions):
            if not isinstance(rec, Mapping):
                self.errors.append(f"decisions[{k}]: a {type(rec).__name__}, not an object")
                continue
            bad = [key for key in ("time", "arrival") if not _real(rec.get(key))]
            for key, high in bounds.items():
                value: Any = rec.get(key)
                if not (_integral(value) and 0 <= value <= (value if high is None else high)):
                    bad.append(key)
            if bad:
                self.errors.append(
                    f"decisions[{k}]: {', '.join(f'{b}={rec.get(b)!r}' for b in bad)} "
                    f"(robot 0..{sc.n_robots - 1}, action 0..{sc.n_tasks}, delivered an "
                    "integer >= 0, time and arrival finite numbers, s)"
                )
                continue
            records.append(
                (
                    int(rec["robot"]),
                    float(rec["time"]),
                    int(rec["action"]),
                    int(rec["delivered"]),
                    float(rec["arrival"]),
                )
            )
        completed, rate = data["completed"], data["completion_rate"]
        if not isinstance(completed, list) or not all(_integral(c) for c in completed):
            self.errors.append(f"completed: {completed!r} is not a list of task numbers")
        if not _real(rate):
            self.errors.append(f"completion_rate: {rate!r} is not a number")
        self.completed, self.rate = completed, rate
        return None if self.errors else records

    # -- the rules -------------------------------------------------------------------------
    def _replay(self, records: list[tuple[int, float, int, int, float]]) -> None:
        sc = self.sc
        n_r, n_t = sc.n_robots, sc.n_tasks
        self.xy = [(float(sc.depot[0]), float(sc.depot[1]))]  # node locations, km
        self.xy += [(float(x), float(y)) for x, y in sc.task_xy]
        self.deadline = [float(v) for v in sc.deadline]  # s
        self.demand = [int(v) for v in sc.demand]
        # Per robot (a fleet value or one per robot, docs/problem.md section 3.2, rule 1).
        self.speed = self._per_robot(sc.speed, float)  # km/s
        self.capacity = self._per_robot(sc.capacity, int)  # units
        self.range = self._per_robot(sc.range, float)  # km
        self.node = [DEPOT] * n_r  # where each robot is (or is going)
        self.next_time = [0.0] * n_r  # its arrival there = its next decision, s
        self.payload = list(self.capacity)  # units left on arrival
        self.range_left = list(self.range)  # km left on arrival
        self.retired = [False] * n_r
        self.unreserved = list(self.demand)
        self.reserved = [0] * n_t
        # The variants (docs/problem.md, section 3): releases and failures are events, in
        # time order, a failure before a release at the same time; each is applied before
        # any decision at its time.
        release = [float(v) for v in sc.task_release]
        failure = [float(v) for v in sc.robot_failure]
        self.released = [r <= 0.0 for r in release]
        self.failure = failure
        self.failed = [False] * n_r
        self.target = [-1] * n_r  # the task each robot's last trip delivers to, -1 none
        self.load = [0] * n_r  # what it delivers there
        events = [(f, 0, r) for r, f in enumerate(failure) if math.isfinite(f)]
        events += [(t, 1, i) for i, t in enumerate(release) if t > 0.0]
        self.events = sorted(events)
        self.next_event = 0

        for k, record in enumerate(records):
            robot, time = record[0], record[1]
            where = f"decisions[{k}] (robot {robot}, t={time:.6g} s)"
            self._turn_of(robot, where)
            self._decide(where, *record)

        while (last := self._next()) is not None:  # after the last record: all retire
            if not self._retire_silently(last):
                self._fail(
                    f"end: robot {last} (at node {self.node[last]}, next decision at "
                    f"t={self.next_time[last]:.6g} s) has not retired: the trace stops early"
                )
                break
        done = [i + 1 for i in range(n_t) if self.reserved[i] == self.demand[i]]
        if list(self.completed) != done:
            missing = sorted(set(done) - set(self.completed))
            extra = sorted(set(self.completed) - set(done))
            self._fail(
                f"completed: differs from a recount of the decisions (missing {missing}, "
                f"not completed {extra}, or out of order)"
            )
        if not _close(float(self.rate), len(done) / n_t):
            self._fail(
                f"completion_rate: {self.rate!r}, but {len(done)} of {n_t} tasks were "
                f"completed ({len(done) / n_t!r})"
            )

    def _per_robot(self, value: Any, kind: type) -> list[Any]:
        """A scenario's fleet value (a number, or one per robot) as one value per robot."""
        values = np.broadcast_to(np.asarray(value), (self.sc.n_robots,))
        return [kind(v) for v in values.tolist()]

    def d(self, a: int, b: int) -> float:
        """The distance between nodes ``a`` and ``b`` (0 = depot, i = task i), km."""
        (ax, ay), (bx, by) = self.xy[a], self.xy[b]
        return math.hypot(ax - bx, ay - by)

    def _active(self, r: int) -> bool:
        return not (self.retired[r] or self.failed[r])

    def _next(self) -> int | None:
        """The next robot to decide: earliest arrival among the active, ties to lowest index,
        once every release and failure due by then has been applied."""
        while True:
            best = None
            for r, t in enumerate(self.next_time):
                if self._active(r) and (best is None or t < self.next_time[best]):
                    best = r
            if best is None:
                return None
            if self.next_event < len(self.events):
                when = self.events[self.next_event][0]
                if when <= self.next_time[best]:
                    self._apply_event()
                    continue
            return best

    def _apply_event(self) -> None:
        when, kind, index = self.events[self.next_event]
        self.next_event += 1
        if kind == 1:  # a release
            self.released[index] = True
            return
        robot = index  # a failure: a delivery not landed by then goes back to its task
        if not self._active(robot):
            return
        task = self.target[robot]
        if task >= 0 and self.next_time[robot] > when:
            self.unreserved[task] += self.load[robot]
            self.reserved[task] -= self.load[robot]
        self.target[robot], self.load[robot] = -1, 0
        self.failed[robot] = True

    def _event_after(self, t: float) -> float | None:
        """The time of the next release or failure strictly after ``t``, s (None: none)."""
        for when, _, _ in self.events[self.next_event :]:
            if when > t:
                return when
        return None

    def _later_robot(self, robot: int) -> float | None:
        """The next decision time of another active robot strictly after ``robot``'s, s."""
        t = self.next_time[robot]
        later = [
            u for r, u in enumerate(self.next_time) if r != robot and self._active(r) and u > t
        ]
        return min(later) if later else None

    def _feasible(self, robot: int, action: int, slack: float) -> list[str]:
        """Why task ``action`` is infeasible for ``robot`` now (empty: feasible), with the
        time and range limits loosened by ``slack`` (relative; negative tightens)."""
        i, p = action - 1, self.node[robot]
        why = []
        if not self.released[i]:
            why.append(f"task {action} is not released yet (at {self.sc.task_release[i]:.6g} s)")
        if self.unreserved[i] <= 0:
            why.append(f"task {action} has no demand left to reserve")
        if self.payload[robot] <= 0:
            why.append("the robot has no payload left")
        reach = self.next_time[robot] + self.d(p, action) / self.speed[robot]
        if reach > self.deadline[i] + slack * max(1.0, self.deadline[i]):
            why.append(
                f"it reaches task {action} at {reach:.6g} s, after its deadline "
                f"{self.deadline[i]:.6g} s"
            )
        trip = self.d(p, action) + self.d(action, DEPOT)
        if trip > self.range_left[robot] + slack * max(1.0, self.range_left[robot]):
            why.append(
                f"there and home is {trip:.6g} km with {self.range_left[robot]:.6g} km of "
                "range left"
            )
        return why

    def _retire_silently(self, robot: int) -> bool:
        """Retire ``robot`` if the rules let it leave no record now: at the depot with no
        feasible task, or waiting there with no later robot to wait for."""
        if self.node[robot] != DEPOT:
            return False
        if self._event_after(self.next_time[robot]) is not None:
            return False  # a release or a failure is still to come: it waits (a record)
        tasks = range(1, len(self.deadline) + 1)
        nothing = not any(not self._feasible(robot, a, -1e-9) for a in tasks)
        if nothing or self._later_robot(robot) is None:
            self.retired[robot] = True
            return True
        return False

    def _turn_of(self, robot: int, where: str) -> None:
        """Bring the replay to ``robot``'s decision (retiring the robots that may leave no
        record first); a robot out of turn ends the replay."""
        desync = "the decisions no longer follow the order of the rules"
        while (turn := self._next()) is not None and turn != robot:
            if not self._retire_silently(turn):
                self._fail(
                    f"{where}: out of turn: robot {turn} decides next, at "
                    f"t={self.next_time[turn]:.6g} s (earliest arrival, ties to the lowest index)",
                    stop=desync,
                )
        if self.failed[robot]:
            self._fail(
                f"{where}: robot {robot} failed at t={self.failure[robot]:.6g} s: it takes no "
                "decision at or after its failure",
                stop=desync,
            )
        if self.retired[robot]:
            self._fail(
                f"{where}: robot {robot} has retired (or had to): it takes no decision",
                stop=desync,
            )

    def _decide(
        self, where: str, robot: int, time: float, action: int, delivered: int, arrival: float
    ) -> None:
        if not _close(time, self.next_time[robot]):
            self._fail(
                f"{where}: the robot decides at t={time!r} s but arrives at "
                f"t={self.next_time[robot]!r} s",
                stop="the decision times no longer follow the rules",
            )
        t, p = self.next_time[robot], self.node[robot]
        self.target[robot], self.load[robot] = -1, 0  # its last delivery has landed
        if action == DEPOT:
            if delivered != 0:
                self._fail(f"{where}: going to the depot reserves {delivered} units, not 0")
            if p == DEPOT:  # waiting at the depot
                tasks = range(1, len(self.deadline) + 1)
                nothing = all(self._feasible(robot, a, 1e-9) for a in tasks)
                event = self._event_after(t)
                later = self._later_robot(robot)
                if nothing:  # a forced wait, until the next release or failure
                    expected = event
                    if event is None:
                        self._fail(
                            f"{where}: no feasible task at the depot and no release or failure "
                            "to come: it retires, no record"
                        )
                else:  # a chosen wait: until the next later event of any kind
                    times = [u for u in (later, event) if u is not None]
                    expected = min(times) if times else None
                    if expected is None:
                        self._fail(f"{where}: waits with no later robot: it retires, no record")
                if expected is None:
                    expected = arrival
            else:
                leg = self.d(p, DEPOT)
                expected = t + leg / self.speed[robot]
                if leg > self.range_left[robot] * (1 + 1e-9) + 1e-9:
                    self._fail(
                        f"{where}: the trip home is {leg:.6g} km with "
                        f"{self.range_left[robot]:.6g} km of range left"
                    )
            self.payload[robot] = self.capacity[robot]
            self.range_left[robot] = self.range[robot]
        else:
            i = action - 1
            why = self._feasible(robot, action, 1e-9)
            if why:
                self._fail(f"{where}: task {action} is not feasible: {'; '.join(why)}")
            q = max(0, min(self.payload[robot], self.unreserved[i]))
            if delivered != q:
                self._fail(
                    f"{where}: reserves {delivered} units of task {action}; the rule gives "
                    f"min(payload {self.payload[robot]}, unreserved {self.unreserved[i]}) = {q}"
                )
            self.unreserved[i] -= q
            self.reserved[i] += q
            self.target[robot], self.load[robot] = i, q
            self.payload[robot] -= q
            self.range_left[robot] -= self.d(p, action)
            expected = t + self.d(p, action) / self.speed[robot]
        if not _close(arrival, expected):  # reported; the replay goes on at the trace's time
            self._fail(f"{where}: arrival {arrival!r} s, the rules give {expected!r} s")
        self.node[robot] = action
        self.next_time[robot] = arrival


class _Stop(Exception):
    """Too many broken rules: stop the replay."""
