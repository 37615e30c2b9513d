"""``run_benchmark``: the paper's evaluation (docs/evaluation.md) for a set of allocators.

Steps: resolve the allocators (each is built once here to check it can be); load or write the
scenario sets (:mod:`mrta.bench.grid`); play every scenario x allocator job not already in
``results.csv`` (``resume``) on a backend (:mod:`mrta.bench.runner`), saving the CSV atomically
as rows arrive; then write ``summary.json``, ``report.md`` and the PNG plots.

Output folder::

    results.csv                 one row per scenario x allocator (mrta.bench.results)
    summary.json                mrta-benchmark/1: configuration, statistics, tests, timings
    report.md                   the tables, with the plots linked
    completion_boxplot.png      % completion per method at each size (paper's Fig. 4 layout)
    decision_time.png           decision time vs bigraph size, log axes, with the paper's
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mrta import plugins
from mrta.bench import plots as _plots
from mrta.bench import report as _report
from mrta.bench import stats as _stats
from mrta.bench.grid import PAPER_COUNT, PAPER_SIZES, Size, scenario_set
from mrta.bench.results import read_rows, write_rows
from mrta.bench.runner import BACKENDS, Job, build_allocator, default_workers, execute
from mrta.files import atomic_write, write_json
from mrta.progress import Progress, progress

SUMMARY_FORMAT = "mrta-benchmark/1"
#: The paper's methods, in its order: default allocators are listed in this order first.
PAPER_ORDER = ("bigcam", "bigmrta", "capam", "feasrnd")
#: Seconds between two saves of results.csv while jobs run (and at every interrupt or end).
SAVE_EVERY_S = 2.0


class BenchmarkInterrupted(KeyboardInterrupt):
    """Ctrl-C during a benchmark: the rows done are saved in ``path``."""

    def __init__(self, path: Path, done: int, total: int) -> None:
        super().__init__(f"{done}/{total} rows saved in {path}")
        self.path, self.done, self.total = path, done, total


@dataclass
class BenchmarkConfig:
    """What to benchmark and where.

    Attributes:
        sizes: problem sizes (default: the paper's eight).
        count: scenarios per size (paper: 100).
        allocators: names to run; None = every installed incentive and policy, skipping (with
            a warning) those that cannot be built. A named one that cannot be built is an error.
        options: allocator name -> options for ``Allocator(name, **options)``.
        scenarios: the folder of scenario sets (written once, reused).
        out: the output folder.
        seed: scenario k of every size has seed ``seed + k``.
        backend: ``serial``, ``process`` or ``ray``.
        workers: parallel workers (default: every core).
        address: Ray cluster address (``ray`` backend; default: a local instance).
        resume: keep the rows of an existing ``results.csv`` and play only the others.
        progress: show a progress bar (stderr).
        command: the command line, written into the report.
    """

    sizes: Sequence[Size] = PAPER_SIZES
    count: int = PAPER_COUNT
    allocators: Sequence[str] | None = None
    options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    scenarios: Path = Path("results/scenarios")
    out: Path = Path("results/benchmark")
    seed: int = 0
    backend: str = "process"
    workers: int | None = None
    address: str | None = None
    resume: bool = False
    progress: bool = True
    command: str = ""


@dataclass
class BenchmarkResult:
    """What a benchmark produced: the rows, the statistics and the files written."""

    rows: list[dict[str, Any]]
    sizes: list[Size]
    allocators: list[str]
    skipped: dict[str, str]
    completion: list[dict[str, Any]]
    tests: list[dict[str, Any]]
    timing: list[dict[str, Any]]
    files: dict[str, Path]
    wall_time_s: float
    episodes_run: int

    def tables(self) -> str:
        """The stdout tables (mean completion, paired tests, Table I layout)."""
        return _report.stdout_tables(
            self.completion, self.tests, self.timing, self.sizes, self.allocators
        )


def installed_allocators() -> list[str]:
    """Every installed incentive and policy name: the paper's first, in its order."""
    reg = plugins.registry()
    names = set(reg.entries["incentive"]) | set(reg.entries["policy"])
    return [n for n in PAPER_ORDER if n in names] + sorted(names - set(PAPER_ORDER))


def resolve_allocators(
    requested: Sequence[str] | None,
    options: Mapping[str, Mapping[str, Any]],
    warn: Callable[[str], None],
) -> tuple[list[str], dict[str, str]]:
    """The allocators to run, and those skipped with the reason.

    Each is built once. With ``requested`` None every installed one is tried and those that fail
    are skipped (``warn`` gets one line each); a requested one that fails is a ValueError.
    """
    explicit = requested is not None
    names = list(dict.fromkeys(requested)) if explicit else installed_allocators()
    unknown = sorted(set(options) - set(names))
    if unknown:
        raise ValueError(
            f"options given for {', '.join(map(repr, unknown))}, which "
            "is not among the allocators run"
        )
    keep, skipped = [], {}
    for name in names:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                build_allocator(name, json.dumps(dict(options.get(name, {})), sort_keys=True))
        except Exception as exc:
            why = f"{type(exc).__name__}: {exc}" if not isinstance(exc, ValueError) else str(exc)
            if explicit:
                raise ValueError(f"allocator {name!r} cannot be built: {why}") from None
            skipped[name] = why
            warn(
                f"warning: skipping allocator {name!r}: {why} (name it in --allocators to "
                "make this an error)"
            )
            continue
        keep.append(name)
    if not keep:
        raise ValueError(
            "no allocator to run" + (f" (skipped: {', '.join(skipped)})" if skipped else "")
        )
    return keep, skipped


def _machine() -> str:
    """CPU model, cores and Python version, for the report."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            cpu = next(
                (line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), cpu
            )
    except OSError:
        pass
    return f"{cpu}, {default_workers()} cores, Python {platform.python_version()}"


def run_benchmark(
    config: BenchmarkConfig, *, echo: Callable[[str], None] | None = None
) -> BenchmarkResult:
    """Run the benchmark of ``config``; returns its rows and statistics, files written.

    ``echo`` receives the progress lines (default: print to stderr). Ctrl-C saves the rows done
    and raises BenchmarkInterrupted; an episode that fails raises JobError after saving.
    """

    def _stderr(text: str) -> None:
        print(f"mrta benchmark: {text}", file=sys.stderr)

    say = echo or _stderr
    started = time.perf_counter()
    if config.backend not in BACKENDS:
        raise ValueError(f"backend: {config.backend!r} is not one of {', '.join(BACKENDS)}")
    sizes = list(dict.fromkeys(config.sizes))
    if not sizes:
        raise ValueError("sizes: at least one size is needed")
    allocators, skipped = resolve_allocators(config.allocators, config.options, say)
    options = {m: json.dumps(dict(config.options.get(m, {})), sort_keys=True) for m in allocators}
    out = Path(config.out)
    csv_path = out / "results.csv"

    # Scenario sets, and the jobs in their final (CSV) order: size, scenario, allocator.
    jobs: list[Job] = []
    order: dict[tuple[int, int, int], Job] = {}
    for i, size in enumerate(sizes):
        for ref, scenario in scenario_set(config.scenarios, size, config.count, config.seed):
            data = scenario.to_dict()
            for j, m in enumerate(allocators):
                job = Job(size.label, ref.name, data, m, options[m], ref.episode_seed)
                jobs.append(job)
                order[(ref.index, i, j)] = job
    say(
        f"{len(sizes)} size(s) x {config.count} scenario(s) from {config.scenarios}, "
        f"{len(allocators)} allocator(s): {', '.join(allocators)}"
    )
    position = {job.key: n for n, job in enumerate(jobs)}

    rows: dict[tuple[str, str, str], dict[str, Any]] = {}
    if config.resume and csv_path.exists():
        for row in read_rows(csv_path):
            key = (row["size"], row["scenario"], row["allocator"])
            if key not in position:
                raise ValueError(
                    f"{csv_path}: row {','.join(key)} is not part of this "
                    "benchmark; resume with the options of the run that wrote it, "
                    "or choose another --out"
                )
            if row["episode_seed"] != jobs[position[key]].seed:
                raise ValueError(
                    f"{csv_path}: row {','.join(key)} has episode_seed "
                    f"{row['episode_seed']}, this benchmark uses "
                    f"{jobs[position[key]].seed} (another --seed?)"
                )
            rows[key] = row
        say(f"resuming: {len(rows)} of {len(jobs)} rows already in {csv_path}")

    # Play scenario by scenario across sizes, so the progress bar's rate (and ETA) is steady.
    todo = [order[k] for k in sorted(order) if order[k].key not in rows]
    reused = len(rows)

    def save() -> None:
        write_rows(csv_path, [rows[k] for k in sorted(rows, key=position.__getitem__)])

    workers = config.workers or default_workers()
    bar: Progress[Any] = progress(
        total=len(jobs),
        initial=reused,
        unit="episode",
        desc="benchmark",
        disable=not config.progress,
        file=sys.stderr,
    )
    last_save = time.monotonic()
    run_started = time.perf_counter()
    try:
        if todo:
            results = execute(todo, config.backend, workers, config.address)
            try:
                for row in results:
                    rows[(row["size"], row["scenario"], row["allocator"])] = row
                    bar.update(1)
                    if time.monotonic() - last_save >= SAVE_EVERY_S:
                        save()
                        last_save = time.monotonic()
            finally:
                close = getattr(results, "close", None)
                if close is not None:
                    close()
    except KeyboardInterrupt:
        bar.close()
        save()
        raise BenchmarkInterrupted(csv_path, len(rows), len(jobs)) from None
    except BaseException:
        bar.close()
        save()
        raise
    bar.close()
    save()
    run_wall = time.perf_counter() - run_started

    ordered = [rows[k] for k in sorted(rows, key=position.__getitem__)]
    labels = [s.label for s in sizes]
    completion = _stats.completion_stats(ordered, labels, allocators)
    tests = _stats.pairwise_tests(ordered, labels, allocators)
    timing = _stats.timing_stats(ordered, labels, allocators)
    names = {m: _report.label(m) for m in allocators}
    files = {"csv": csv_path}
    files["boxplot"] = _plots.completion_boxplots(
        ordered, sizes, allocators, out / "completion_boxplot.png", names
    )
    files["time_plot"] = _plots.decision_time_plot(
        timing, sizes, allocators, out / "decision_time.png", _report.PAPER_TABLE_I, names
    )
    wall = time.perf_counter() - started
    info = {
        "command": config.command,
        "seed": config.seed,
        "scenarios": str(config.scenarios),
        "skipped": skipped,
        "backend": config.backend,
        "workers": workers,
        "machine": _machine(),
        "wall_time_s": wall,
        "episodes_run": len(todo),
        "episodes_reused": reused,
    }
    text = _report.report_markdown(
        completion=completion,
        tests=tests,
        timing=timing,
        sizes=sizes,
        allocators=allocators,
        info=info,
        plots={
            "% task completion per method and size": "completion_boxplot.png",
            "decision time vs bigraph size": "decision_time.png",
        },
    )
    files["report"] = atomic_write(out / "report.md", lambda f: f.write(text))
    summary = {
        "format": SUMMARY_FORMAT,
        "config": {
            "sizes": labels,
            "count": config.count,
            "allocators": allocators,
            "options": {m: dict(config.options.get(m, {})) for m in allocators},
            "scenarios": str(config.scenarios),
            "seed": config.seed,
            "backend": config.backend,
            "workers": workers,
            "address": config.address,
        },
        "skipped": skipped,
        "machine": _machine(),
        "wall_time_s": wall,
        "run_time_s": run_wall,
        "episodes_run": len(todo),
        "episodes_reused": reused,
        "completion": completion,
        "tests": tests,
        "timing": timing,
        "paper_table_i": {
            f"{k[0]}x{k[1]}": {m: {"total_s": v[0], "per_decision_s": v[1]} for m, v in row.items()}
            for k, row in _report.PAPER_TABLE_I.items()
        },
        "files": {k: os.path.relpath(p, out) for k, p in files.items()},
    }
    files["summary"] = write_json(out / "summary.json", _report.clean_json(summary), indent=1)
    return BenchmarkResult(
        rows=ordered,
        sizes=sizes,
        allocators=allocators,
        skipped=skipped,
        completion=completion,
        tests=tests,
        timing=timing,
        files=files,
        wall_time_s=wall,
        episodes_run=len(todo),
    )
