"""Playing benchmark jobs (one scenario x one allocator each) serially, in processes or on Ray.

A :class:`Job` carries everything an episode needs as plain data (the scenario as its JSON object,
the allocator's name and options, the episode seed), so a worker anywhere can play it and
:func:`run_job` gives the same row whatever runs it. The backends differ only in where jobs run
and in the order rows come back; the caller sorts them.

Backends:
    ``serial``: in this process, in order.
    ``process``: ``workers`` spawned processes (concurrent.futures); workers ignore SIGINT so that
        Ctrl-C reaches only the parent, which stops handing out work.
    ``ray``: Ray tasks (``pip install 'mrta[ray]'``), on a running cluster (``address``) or a local
        instance started here with ``num_cpus=workers`` and shut down at the end.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import signal
import sys
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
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
)
#: Columns measured by the clock: the only ones that differ between two runs of the same jobs.
TIMING_COLUMNS = ("decision_time_total_s", "decision_time_mean_s")


class JobError(ValueError):
    """An episode failed; the message names the allocator, the scenario and the cause."""


@dataclass(frozen=True)
class Job:
    """One episode to play: ``allocator`` on the scenario ``scenario_name`` of ``size``.

    Attributes:
        size: the size label, e.g. ``"50x6"``.
        scenario_name: the scenario's file stem.
        scenario: the scenario's ``mrta-scenario/1`` object (plain JSON data, cheap to ship).
        allocator: a registered incentive or policy name.
        options: the allocator's options as a JSON object text (sorted keys).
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


#: Allocators built in this process, by (name, options): built once, reused for every episode.
_ALLOCATORS: dict[tuple[str, str], Allocator] = {}


def build_allocator(name: str, options: str = "{}") -> Allocator:
    """The allocator ``name`` with its options (JSON text), cached per process.

    A new one plays a small warm-up episode (10 tasks, 2 robots) first, so that first-call
    costs (lazy imports, caches) do not land in the timings of the first scenario.
    """
    key = (name, options)
    if key not in _ALLOCATORS:
        allocator = Allocator(name, **json.loads(options))
        allocator.run(generate_scenario(10, 2, seed=0), seed=0)
        _ALLOCATORS[key] = allocator
    return _ALLOCATORS[key]


def run_job(job: Job) -> dict[str, Any]:
    """Play one job; returns its CSV row (a dict over :data:`CSV_COLUMNS`).

    Raises JobError naming the job if the allocator cannot be built or the episode fails.
    """
    try:
        scenario = Scenario.from_dict(job.scenario, name=job.scenario_name)
        episode = build_allocator(job.allocator, job.options).run(scenario, seed=job.seed)
    except Exception as exc:
        raise JobError(
            f"allocator {job.allocator!r} on {job.scenario_name} ({job.size}): "
            f"{type(exc).__name__}: {exc}"
        ) from None
    summary = episode.summary()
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
    }


def _init_worker() -> None:
    """Worker start-up: Ctrl-C is the parent's business; one thread per worker for numpy/torch."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def execute(
    jobs: Sequence[Job],
    backend: str = "process",
    workers: int | None = None,
    address: str | None = None,
) -> Iterator[dict[str, Any]]:
    """Play ``jobs``; yields their rows as they finish (in any order).

    Args:
        jobs: the jobs.
        backend: ``serial``, ``process`` or ``ray`` (see the module docstring).
        workers: parallel workers (default: every core); ``process`` with 1 worker runs serially.
        address: a Ray cluster address (``ray`` only; default: start a local instance).

    Closing the generator early (or Ctrl-C while it waits) stops handing out jobs; jobs already
    running finish and are discarded.
    """
    if backend not in BACKENDS:
        raise ValueError(f"backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ValueError(f"workers: {workers!r} must be an integer >= 1")
    if address is not None and backend != "ray":
        raise ValueError(f"address: {address!r} applies only to the ray backend")
    workers = workers or default_workers()
    if backend == "ray":
        return _execute_ray(jobs, workers, address)
    if backend == "serial" or workers == 1 or len(jobs) <= 1:
        return (run_job(job) for job in jobs)
    return _execute_processes(jobs, min(workers, len(jobs)))


def _execute_processes(jobs: Sequence[Job], workers: int) -> Iterator[dict[str, Any]]:
    # spawn, not fork: the parent has threads (tqdm's monitor) and maybe torch.
    context = multiprocessing.get_context("spawn")
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker)
    todo = iter(jobs)
    running: set[Future[dict[str, Any]]] = set()
    try:
        # Keep a few jobs queued per worker, not all of them: Ctrl-C then stops quickly.
        for job in _take(todo, 2 * workers):
            running.add(pool.submit(run_job, job))
        while running:
            done, running = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                row = future.result()
                for job in _take(todo, 1):
                    running.add(pool.submit(run_job, job))
                yield row
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _take(iterator: Iterator[Job], n: int) -> Iterable[Job]:
    for _ in range(n):
        try:
            yield next(iterator)
        except StopIteration:
            return


def ray_missing_message() -> str:
    """What to install for the ray backend."""
    return (
        "the ray backend needs Ray, which is not installed: pip install 'mrta[ray]' "
        "(or pip install 'ray>=2.9')"
    )


def _execute_ray(
    jobs: Sequence[Job], workers: int, address: str | None
) -> Iterator[dict[str, Any]]:
    try:
        import ray
    except ImportError:
        raise ValueError(ray_missing_message()) from None
    started = False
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
        started = True

    def generate() -> Iterator[dict[str, Any]]:
        remote = ray.remote(num_cpus=1)(run_job)
        pending = [remote.remote(job) for job in jobs]
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    try:
                        yield ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        cause = getattr(exc, "cause", None)
                        if isinstance(cause, JobError):
                            raise JobError(str(cause)) from None
                        raise
        finally:
            for ref in pending:
                ray.cancel(ref)
            if started:
                ray.shutdown()

    return generate()
