"""Playing benchmark jobs (one scenario x one allocator each) serially, in processes or on Ray.

A :class:`Job` carries everything an episode needs as plain data (the scenario as its JSON object,
the allocator's name and options, the episode seed), so a worker anywhere can play it and
:func:`run_job` gives the same row whatever runs it. The backends differ only in where jobs run
and in the order rows come back; the caller sorts them.

Backends (:func:`execute` returns an :class:`Execution`):
    ``serial``: in this process, in order.
    ``process``: ``workers`` spawned processes, each playing one episode at a time. Workers
        ignore SIGINT, so Ctrl-C reaches only the parent, and die with it (Linux: the parent-death
        signal); a worker that dies (segfault, out-of-memory kill) is a :class:`JobError` naming
        the episode it was playing.
    ``ray``: Ray tasks (``pip install 'mrta[ray]'``), on a running cluster (``address``) or a local
        instance started here with ``num_cpus=workers`` and shut down at the end.

Stopping: :meth:`Execution.stop` starts no new episode and lets the running ones finish (their
rows still come back); :meth:`Execution.close` stops at once, killing the workers. Neither leaves
a worker process behind.

Episode time limit (``timeout``, seconds): an episode still playing after it gets the row
``status = "timeout"`` (its measured columns empty) instead of a result, and its worker is
killed and replaced. The clock starts once the allocator is built (after its warm-up), so the
limit is on the episode alone; on Ray it starts when the task is submitted. The serial backend
interrupts the episode with SIGALRM (main thread only), which stops Python code but not a
plugin stuck inside one long native call: the process backend kills such a worker.
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import PurePath
from types import TracebackType
from typing import Any

from mrta.allocator import Allocator
from mrta.scenario import Scenario, generate_scenario

BACKENDS = ("serial", "process", "ray")

#: The columns of ``results.csv``, in order (one row per scenario x allocator).
CSV_COLUMNS = (
    "size",
    "n_tasks",
    "n_robots",
    "scenario",
    "allocator",
    "completion_rate",
    "decisions",
    "decision_time_total_s",
    "decision_time_mean_s",
    "policy_calls",
    "episode_seed",
    "status",
    "plugins",
)
#: Columns measured by the clock: the only ones that differ between two runs of the same jobs.
TIMING_COLUMNS = ("decision_time_total_s", "decision_time_mean_s")
#: Columns an episode measures: empty (None) in a row whose status is not "ok".
MEASURED_COLUMNS = (
    "completion_rate",
    "decisions",
    "decision_time_total_s",
    "decision_time_mean_s",
    "policy_calls",
)
#: Row statuses: played to the end, or stopped by the episode time limit.
STATUSES = ("ok", "timeout")
#: Seconds an idle poll of the workers waits (how fast Ctrl-C and time limits are noticed).
POLL_S = 0.2


class JobError(ValueError):
    """An episode failed; the message names the allocator, the scenario and the cause."""


class _EpisodeTimeout(BaseException):
    """Raised by SIGALRM inside a serial episode (a BaseException: plugins catch Exception)."""


@dataclass(frozen=True)
class Job:
    """One episode to play: ``allocator`` on the scenario ``scenario_name`` of ``size``.

    Attributes:
        size: the size label, e.g. ``"50x6"``.
        scenario_name: the scenario's file stem.
        scenario: the scenario's ``mrta-scenario/1`` object (plain JSON data, cheap to ship).
        allocator: a registered incentive or policy name.
        options: the allocator's options as a JSON object text (:func:`options_json`).
        seed: the episode seed.
    """

    size: str
    scenario_name: str
    scenario: dict[str, Any] = field(repr=False, compare=False)
    allocator: str
    options: str = "{}"
    seed: int = 0

    @property
    def key(self) -> tuple[str, str, str]:
        """(size, scenario, allocator): the identity of the job's CSV row."""
        return (self.size, self.scenario_name, self.allocator)

    def describe(self) -> str:
        """``allocator 'bigmrta' on scenario_50_6_00003 (50x6)``: how errors name the job."""
        return f"allocator {self.allocator!r} on {self.scenario_name} ({self.size})"


def _plain(value: Any) -> Any:
    """JSON for the option values JSON lacks: paths as text, numpy scalars as numbers."""
    if isinstance(value, PurePath):
        return os.fspath(value)
    item = getattr(value, "item", None)
    if callable(item):
        return item()
    raise TypeError(f"option value {value!r} ({type(value).__name__}) cannot be written as JSON")


def options_json(options: Mapping[str, Any]) -> str:
    """An allocator's options as JSON object text, sorted keys (a path becomes its text).

    Raises ValueError naming the value if one cannot be written as JSON.
    """
    try:
        return json.dumps(dict(options), sort_keys=True, default=_plain)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"options {dict(options)!r}: {exc}") from None


#: Allocators built in this process, by (name, options): built once, reused for every episode.
_ALLOCATORS: dict[tuple[str, str], Allocator] = {}


def build_allocator(name: str, options: str = "{}") -> Allocator:
    """The allocator ``name`` with its options (JSON text), cached per process.

    A new one plays a small warm-up episode (10 tasks, 2 robots) first, so that first-call
    costs (lazy imports, caches) do not land in the timings of the first scenario. A warm-up
    the allocator refuses (a plan for other scenarios: ``routes``) is skipped: a real error
    shows up in the first real episode.
    """
    key = (name, options)
    if key not in _ALLOCATORS:
        allocator = Allocator(name, **json.loads(options))
        with warnings.catch_warnings(), contextlib.suppress(ValueError):
            warnings.simplefilter("ignore")
            allocator.run(generate_scenario(10, 2, seed=0), seed=0)
        _ALLOCATORS[key] = allocator
    return _ALLOCATORS[key]


def plugins_text(parts: Sequence[Mapping[str, str]]) -> str:
    """The ``plugins`` cell: ``"incentive bigmrta: mrta 0.1.0; matcher hungarian: mrta 0.1.0"``.

    ``parts`` are provenance records (kind, name, plugin, package, version), as
    :meth:`mrta.allocator.Allocator.provenance` gives them.
    """
    cells = []
    for part in parts:
        origin = f"{part.get('package', '')} {part.get('version', '')}".strip()
        if not origin:
            origin = f"plugin {part['plugin']}" if part.get("plugin") else "not registered"
        cells.append(f"{part.get('kind', '?')} {part.get('name', '?')}: {origin}")
    return "; ".join(cells)


def allocator_plugins(name: str, options: str = "{}") -> str:
    """The ``plugins`` cell of the allocator ``name`` as built in this process."""
    provenance = getattr(build_allocator(name, options), "provenance", None)
    return plugins_text(provenance()) if callable(provenance) else ""


def run_job(job: Job, started: Callable[[], None] | None = None) -> dict[str, Any]:
    """Play one job; returns its CSV row (a dict over :data:`CSV_COLUMNS`, status "ok").

    ``started`` is called once the allocator is built, when the episode itself begins (the
    episode time limit counts from there). Raises JobError naming the job if the allocator
    cannot be built or the episode fails.
    """
    try:
        scenario = Scenario.from_dict(job.scenario, name=job.scenario_name)
        allocator = build_allocator(job.allocator, job.options)
        if started is not None:
            started()
        episode = allocator.run(scenario, seed=job.seed)
    except Exception as exc:
        raise JobError(f"{job.describe()}: {type(exc).__name__}: {exc}") from exc
    summary = episode.summary()
    parts = getattr(episode, "plugins", None) or []
    return {
        "size": job.size,
        "n_tasks": scenario.n_tasks,
        "n_robots": scenario.n_robots,
        "scenario": job.scenario_name,
        "allocator": job.allocator,
        "completion_rate": float(summary["completion_rate"]),
        "decisions": int(summary["decisions"]),
        "decision_time_total_s": float(summary["decision_time_total_s"]),
        "decision_time_mean_s": float(summary["decision_time_mean_s"]),
        "policy_calls": int(summary["policy_calls"]),
        "episode_seed": job.seed,
        "status": "ok",
        "plugins": plugins_text(parts),
    }


def timeout_row(job: Job, plugins: str = "") -> dict[str, Any]:
    """The row of a job stopped by the episode time limit: status "timeout", nothing measured."""
    n_tasks, _, n_robots = job.size.partition("x")
    return {
        "size": job.size,
        "n_tasks": int(n_tasks),
        "n_robots": int(n_robots),
        "scenario": job.scenario_name,
        "allocator": job.allocator,
        **dict.fromkeys(MEASURED_COLUMNS),
        "episode_seed": job.seed,
        "status": "timeout",
        "plugins": plugins,
    }


def _die_with_parent(parent: int) -> None:
    """Linux: have the kernel kill this worker when its parent dies (no orphan, even after a
    SIGKILL of the parent)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the call
        os._exit(1)


def _init_worker(parent: int | None = None) -> None:
    """Worker start-up: Ctrl-C is the parent's business; one thread per worker for numpy/torch."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if parent is not None:
        _die_with_parent(parent)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _worker_main(conn: Connection, parent: int) -> None:
    """A process worker: receive a Job, answer ("started", None) then ("row", row) or
    ("error", message); None (or the parent gone) ends it."""
    _init_worker(parent)
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return
        if job is None:
            return
        try:
            row = run_job(job, started=lambda: conn.send(("started", None)))
        except JobError as exc:
            conn.send(("error", str(exc)))
        except BaseException as exc:  # still one line that names the episode
            conn.send(("error", f"{job.describe()}: {type(exc).__name__}: {exc}"))
        else:
            conn.send(("row", row))


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _exit_text(code: int | None) -> str:
    """A worker's exit code in words."""
    if code is None:
        return "it stopped answering"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        why = {
            "SIGKILL": ": out of memory (the kernel's OOM killer sends SIGKILL), or killed",
            "SIGSEGV": ": a crash in native code",
            "SIGBUS": ": a crash in native code",
            "SIGABRT": ": a native library aborted",
            "SIGILL": ": a crash in native code",
            "SIGFPE": ": a crash in native code",
        }.get(name, "")
        return f"killed by {name}{why}"
    return f"exit status {code}"


class Execution:
    """Jobs being played on a backend.

    ``poll`` returns the rows finished since the last call (waiting up to ``timeout`` s for
    one); ``finished`` is True once nothing runs and nothing is left to start; ``stop`` starts
    no new episode (safe to call from a signal handler); ``close`` stops at once and kills the
    workers (idempotent; also on leaving a ``with`` block). Iterating yields every row.
    """

    def __init__(self, jobs: Sequence[Job], timeout: float | None) -> None:
        self._todo: deque[Job] = deque(jobs)
        self.total = len(jobs)
        self.timeout = timeout
        self._stopping = False
        self._closed = False
        #: An error met while other rows came back: raised by the next ``poll``.
        self._error: JobError | None = None

    @property
    def running(self) -> int:
        """Episodes being played now."""
        raise NotImplementedError

    @property
    def finished(self) -> bool:
        """Nothing runs, nothing more will start, and no error is left to raise."""
        return (
            self._error is None
            and self.running == 0
            and (self._stopping or self._closed or not self._todo)
        )

    def stop(self) -> None:
        """Start no new episode; the running ones finish and their rows come back."""
        self._stopping = True

    def poll(self, timeout: float = POLL_S) -> list[dict[str, Any]]:
        """The rows finished now (waits up to ``timeout`` seconds for one).

        Raises JobError when an episode failed or its worker died; rows that finished at the
        same moment are returned first, and the error comes with the next call.
        """
        if self._error is not None:
            error, self._error = self._error, None
            raise error
        return self._poll(timeout)

    def _poll(self, timeout: float) -> list[dict[str, Any]]:
        raise NotImplementedError

    def _rows_then(
        self, rows: list[dict[str, Any]], errors: list[JobError]
    ) -> list[dict[str, Any]]:
        """``rows``; the first of ``errors`` is raised now if there is no row, else next poll."""
        if errors:
            if not rows:
                raise errors[0]
            self._error = errors[0]
        return rows

    def close(self) -> None:
        """Stop at once: kill what runs, start nothing more."""
        self._stopping = self._closed = True

    def __iter__(self) -> Iterator[dict[str, Any]]:
        try:
            while not self.finished:
                yield from self.poll()
        finally:
            self.close()

    def __enter__(self) -> Execution:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        value: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def execute(
    jobs: Sequence[Job],
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
    timeout: float | None = None,
) -> Execution:
    """Start playing ``jobs``; iterate the result (or ``poll`` it) for their rows, in any order.

    Args:
        jobs: the jobs.
        backend: ``serial``, ``process`` or ``ray`` (see the module docstring).
        workers: parallel workers (default: every core); ``process`` with 1 worker and no
            ``timeout`` runs serially.
        address: a Ray cluster address (``ray`` only; default: start a local instance).
        timeout: the episode time limit, seconds (None: no limit).
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers: {workers!r} must be an integer >= 1")
    if address is not None and backend != "ray":
        raise ValueError(f"address: {address!r} applies only to the ray backend")
    if timeout is not None and (
        isinstance(timeout, bool)
        or not isinstance(timeout, (int, float))
        or not math.isfinite(timeout)
        or timeout <= 0
    ):
        raise ValueError(f"episode timeout: {timeout!r} must be a number of seconds > 0")
    workers = workers or default_workers()
    if backend == "ray":
        return _Ray(jobs, workers, address, timeout)
    if backend == "serial" or (timeout is None and (workers == 1 or len(jobs) <= 1)):
        return _Serial(jobs, timeout)
    return _Processes(jobs, max(1, min(workers, len(jobs))), timeout)


class _Serial(Execution):
    """In this process, one job per ``poll``."""

    def __init__(self, jobs: Sequence[Job], timeout: float | None) -> None:
        super().__init__(jobs, timeout)
        if timeout is not None and (
            not hasattr(signal, "setitimer")
            or threading.current_thread() is not threading.main_thread()
        ):
            raise ValueError(
                "episode timeout: the serial backend needs SIGALRM in the main thread; "
                "use the process backend"
            )
        self._running = 0

    @property
    def running(self) -> int:
        return self._running

    def _poll(self, timeout: float) -> list[dict[str, Any]]:
        if self._stopping or self._closed or not self._todo:
            return []
        job = self._todo.popleft()
        self._running = 1
        try:
            return [self._play(job)]
        finally:
            self._running = 0

    def _play(self, job: Job) -> dict[str, Any]:
        limit = self.timeout
        if limit is None:
            return run_job(job)
        armed = False

        def alarm(signum: int, frame: Any) -> None:
            if armed:
                raise _EpisodeTimeout

        def start() -> None:
            nonlocal armed
            armed = True
            signal.setitimer(signal.ITIMER_REAL, limit)

        previous = signal.signal(signal.SIGALRM, alarm)
        try:
            try:
                row = run_job(job, started=start)
                armed = False
            except _EpisodeTimeout:
                return timeout_row(job, allocator_plugins(job.allocator, job.options))
            return row
        finally:
            armed = False
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, previous)


@dataclass(eq=False)
class _Worker:
    """One worker process, its end of the pipe, and the job it plays (None: idle)."""

    process: Any
    conn: Connection
    job: Job | None = None
    started: float | None = None  # time.monotonic() when its episode began


class _Processes(Execution):
    """``size`` spawned worker processes, one episode each at a time."""

    def __init__(self, jobs: Sequence[Job], size: int, timeout: float | None) -> None:
        super().__init__(jobs, timeout)
        # spawn, not fork: the parent has threads (a progress bar's monitor) and maybe torch.
        self._context = multiprocessing.get_context("spawn")
        self._size = size
        self._workers: list[_Worker] = []

    @property
    def running(self) -> int:
        return sum(1 for w in self._workers if w.job is not None)

    def _start_worker(self) -> _Worker:
        mine, theirs = self._context.Pipe(duplex=True)
        process = self._context.Process(
            target=_worker_main,
            args=(theirs, os.getpid()),
            daemon=True,
            name="mrta-benchmark-worker",
        )
        process.start()
        theirs.close()
        worker = _Worker(process, mine)
        self._workers.append(worker)
        return worker

    def _hand_out(self) -> None:
        if self._stopping or self._closed:
            return
        for worker in list(self._workers):
            if self._todo and worker.job is None:
                self._send(worker, self._todo.popleft())
        while self._todo and len(self._workers) < self._size:
            self._send(self._start_worker(), self._todo.popleft())

    def _send(self, worker: _Worker, job: Job) -> None:
        worker.job, worker.started = job, None
        try:
            worker.conn.send(job)
        except OSError:
            self._crashed(worker)

    def _poll(self, timeout: float) -> list[dict[str, Any]]:
        if self._closed:
            return []
        self._hand_out()
        busy = [w for w in self._workers if w.job is not None]
        if not busy:
            return []
        wait_s = timeout
        if self.timeout is not None:
            now = time.monotonic()
            for w in busy:
                if w.started is not None:
                    wait_s = min(wait_s, w.started + self.timeout - now)
            wait_s = max(wait_s, 0.0)
        ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], wait_s))
        rows, errors = [], []
        for w in busy:
            if w.conn in ready or w.process.sentinel in ready:
                try:
                    row = self._receive(w)
                except JobError as exc:
                    errors.append(exc)
                    continue
                if row is not None:
                    rows.append(row)
        if self.timeout is not None:
            now = time.monotonic()
            for w in busy:
                if w.job is not None and w.started is not None and now - w.started >= self.timeout:
                    job = w.job
                    self._kill(w)
                    rows.append(timeout_row(job, allocator_plugins(job.allocator, job.options)))
        return self._rows_then(rows, errors)

    def _receive(self, worker: _Worker) -> dict[str, Any] | None:
        """The row a worker sent, None if it sent none yet; JobError if it failed or died."""
        try:
            while worker.conn.poll():
                kind, payload = worker.conn.recv()
                if kind == "started":
                    worker.started = time.monotonic()
                    continue
                worker.job, worker.started = None, None
                if kind == "row":
                    return dict(payload)
                raise JobError(str(payload))
        except (EOFError, OSError):
            pass  # the worker is gone
        else:
            if worker.process.is_alive():
                return None
        self._crashed(worker)
        return None  # not reached: _crashed raises

    def _crashed(self, worker: _Worker) -> None:
        job, pid = worker.job, worker.process.pid
        worker.process.join(1.0)
        code = worker.process.exitcode
        self._kill(worker)
        what = job.describe() if job is not None else "an idle benchmark worker"
        raise JobError(
            f"{what}: the worker process (pid {pid}) died while playing it ({_exit_text(code)})"
        )

    def _kill(self, worker: _Worker) -> None:
        if worker.process.is_alive():
            worker.process.kill()
        worker.process.join(5.0)
        worker.conn.close()
        if worker in self._workers:
            self._workers.remove(worker)

    def close(self) -> None:
        if self._closed:
            return
        super().close()
        for w in self._workers:
            if w.job is None:
                with suppress(OSError):
                    w.conn.send(None)
            elif w.process.is_alive():
                w.process.kill()
        deadline = time.monotonic() + 5.0
        for w in self._workers:
            w.process.join(max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join()
            w.conn.close()
        self._workers.clear()


def ray_missing_message() -> str:
    """What to install for the ray backend."""
    return (
        "the ray backend needs Ray, which is not installed: pip install 'mrta[ray]' "
        "(or pip install 'ray>=2.9')"
    )


class _Ray(Execution):
    """Ray tasks, at most ``workers`` in flight (so that stopping stops soon)."""

    def __init__(
        self, jobs: Sequence[Job], workers: int, address: str | None, timeout: float | None
    ) -> None:
        super().__init__(jobs, timeout)
        try:
            import ray
        except ImportError:
            raise ValueError(ray_missing_message()) from None
        self._ray = ray
        self._started = False
        if not ray.is_initialized():
            import logging

            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "logging_level": logging.ERROR,
            }
            if address is None:
                kwargs["num_cpus"] = workers
            ray.init(address=address, **kwargs)
            self._started = True
        self._size = workers
        self._remote = ray.remote(num_cpus=1, max_retries=0)(run_job)
        self._pending: dict[Any, tuple[Job, float]] = {}

    @property
    def running(self) -> int:
        return len(self._pending)

    def _poll(self, timeout: float) -> list[dict[str, Any]]:
        if self._closed:
            return []
        while not self._stopping and self._todo and len(self._pending) < self._size:
            job = self._todo.popleft()
            self._pending[self._remote.remote(job)] = (job, time.monotonic())
        if not self._pending:
            return []
        ray, now = self._ray, time.monotonic()
        wait_s = timeout
        if self.timeout is not None:
            first = min(t for _, t in self._pending.values())
            wait_s = max(0.0, min(wait_s, first + self.timeout - now))
        refs = list(self._pending)
        done, rest = ray.wait(refs, num_returns=1, timeout=wait_s)
        if done and rest:
            more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
            done += more
        rows, errors = [], []
        for ref in done:
            job, _ = self._pending.pop(ref)
            try:
                rows.append(ray.get(ref))
            except ray.exceptions.RayTaskError as exc:
                cause = getattr(exc, "cause", None)
                if isinstance(cause, JobError):
                    errors.append(JobError(str(cause)))
                else:
                    errors.append(JobError(f"{job.describe()}: {type(exc).__name__}: {exc}"))
            except ray.exceptions.RayError as exc:  # the worker died (segfault, OOM kill)
                what = str(exc).splitlines()[0] if str(exc) else ""
                errors.append(
                    JobError(
                        f"{job.describe()}: the Ray worker died while playing it "
                        f"({type(exc).__name__}: {what})"
                    )
                )
        if self.timeout is not None:
            now = time.monotonic()
            for ref, (job, submitted) in list(self._pending.items()):
                if now - submitted >= self.timeout:
                    ray.cancel(ref, force=True)
                    del self._pending[ref]
                    rows.append(timeout_row(job, allocator_plugins(job.allocator, job.options)))
        return self._rows_then(rows, errors)

    def close(self) -> None:
        if self._closed:
            return
        super().close()
        for ref in self._pending:
            with suppress(Exception):
                self._ray.cancel(ref, force=True)
        self._pending.clear()
        if self._started:
            self._ray.shutdown()
