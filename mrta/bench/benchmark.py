"""``run_benchmark``: the paper's evaluation (docs/evaluation.md) for a set of allocators.

Steps: check ``--out`` (writable; its saved rows are not replaced without ``overwrite``);
resolve the allocators (each is built once here to check it can be); load or write the
scenario sets (:mod:`mrta.bench.grid`); play every scenario x allocator job not already in
``results.csv`` (``resume``, which refuses rows saved under other settings) on a backend
(:mod:`mrta.bench.runner`), saving the CSV atomically as rows arrive; then write
``summary.json``, ``report.md`` and the PNG plots.

Output folder::

    results.csv                 one row per scenario x allocator (mrta.bench.results)
    run.json                    mrta-benchmark-run/1: the settings the rows were made with
    summary.json                mrta-benchmark/1: configuration, statistics, tests, timings
    report.md                   the tables, with the plots linked
    completion_boxplot.png      % completion per method at each size (paper's Fig. 4 layout)
    decision_time.png           decision time vs bigraph size, log axes, with the paper's

Ctrl-C while episodes run: the first starts no new episode, saves the rows done and waits for
the running episodes (their rows are saved too); the second stops at once (workers killed, rows
saved). Either way :class:`BenchmarkInterrupted` is raised and no worker process is left.
"""

from __future__ import annotations

import json
import math
import os
import platform
import signal
import sys
import threading
import time
import warnings
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from contextlib import suppress
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from mrta import plugins
from mrta.bench import paper, suites
from mrta.bench import plots as _plots
from mrta.bench import report as _report
from mrta.bench import stats as _stats
from mrta.bench.grid import PAPER_COUNT, Size, file_set, scenario_set
from mrta.bench.results import read_rows, write_rows
from mrta.bench.runner import (
    BACKENDS,
    Execution,
    Job,
    JobError,
    allocator_plugins,
    build_allocator,
    default_workers,
    execute,
    options_json,
)
from mrta.files import atomic_write, check_writable_dir, read_json, write_json
from mrta.progress import Progress, progress

SUMMARY_FORMAT = "mrta-benchmark/1"
#: The format of ``run.json``, the settings of the rows in ``results.csv``.
RUN_FORMAT = "mrta-benchmark-run/1"
#: Settings that ``--resume`` requires to be those of the saved run.
RESUME_SETTINGS = (
    "sizes",
    "count",
    "allocators",
    "options",
    "scenarios",
    "seed",
    "plugins",
    "suite",
    "files",
    "problem",
)
#: What a run.json written before a setting existed means by its absence.
SETTING_DEFAULTS: dict[str, Any] = {
    "suite": "paper",
    "files": [],
    "problem": "collective-transport",
}
#: The files a benchmark writes in its output folder (``overwrite`` removes them first).
OUTPUT_FILES = (
    "results.csv",
    "run.json",
    "summary.json",
    "report.md",
    "completion_boxplot.png",
    "decision_time.png",
)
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
        sizes: problem sizes (default: the suite's; the paper's eight for ``paper``).
        suite: the scenario distribution (:mod:`mrta.bench.suites`): ``paper`` (default),
            ``mixed-fleet``, ``dynamic``, ``faults``, ``all-variants``, ``routes``.
        files: folders of scenario files to play instead of generated sets, one group per
            folder (sizes, count, suite and seed do not apply).
        problem: the registered Problem the generated scenarios name (their files carry it;
            files of ``files`` name their own).
        count: scenarios per size (paper: 100).
        allocators: names to run; None = every installed incentive and policy (built-ins
            first), skipping (with a warning) those that cannot be built. A named one that
            cannot be built is an error.
        options: allocator name -> options for ``Allocator(name, **options)`` (typed values;
            the command line parses them with ``plugins.registry().parse_options``).
        scenarios: the folder of scenario sets (written once, reused).
        out: the output folder.
        seed: scenario k of every size has seed ``seed + k``.
        backend: ``serial``, ``process`` or ``ray``.
        workers: parallel workers (default: every core).
        address: Ray cluster address (``ray`` backend; default: a local instance).
        resume: keep the rows of an existing ``results.csv`` and play only the others; refused
            when ``run.json`` says they were made with other settings (:data:`RESUME_SETTINGS`).
        overwrite: replace the rows of an existing ``results.csv`` (without it, and without
            ``resume``, a folder holding saved rows is refused).
        episode_timeout: seconds an episode may play (None: no limit); one that runs longer
            gets a row with status ``timeout``.
        progress: show a progress bar (stderr).
        command: the command line, written into the report.
    """

    sizes: Sequence[Size] | None = None
    count: int = PAPER_COUNT
    suite: str = "paper"
    files: Sequence[Path] = ()
    problem: str = "collective-transport"
    allocators: Sequence[str] | None = None
    options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    scenarios: Path = Path("results/scenarios")
    out: Path = Path("results/benchmark")
    seed: int = 0
    backend: str = "process"
    workers: int | None = None
    address: str | None = None
    resume: bool = False
    overwrite: bool = False
    episode_timeout: float | None = None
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
    labels: dict[str, str] = field(default_factory=dict)
    timeouts: list[dict[str, Any]] = field(default_factory=list)

    def tables(self) -> str:
        """The full tables (mean completion, every paired test, Table I layout)."""
        return _report.stdout_tables(
            self.completion, self.tests, self.timing, self.sizes, self.allocators, self.labels
        )

    def summary(self) -> str:
        """What ``mrta benchmark`` prints: the compact summary, pointing at report.md."""
        return _report.terminal_summary(
            self.completion,
            self.tests,
            self.timing,
            self.sizes,
            self.allocators,
            self.labels,
            timeouts=self.timeouts,
            report=str(self.files.get("report", "")),
        )


def installed_allocators() -> list[str]:
    """Every installed incentive and policy name that takes part in the default benchmark (a
    class attribute ``benchmark = False`` opts out: the route replayer, which needs a plan, and
    the rollout planner, which is a yardstick and slow), the built-ins first, each by name."""
    reg = plugins.registry()
    entries = {**reg.entries["policy"], **reg.entries["incentive"]}
    names = [n for n, e in entries.items() if getattr(e.factory, "benchmark", True) is not False]
    return sorted(names, key=lambda name: (not entries[name].builtin, name))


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
    names = list(dict.fromkeys(requested)) if requested is not None else installed_allocators()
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
                build_allocator(name, options_json(options.get(name, {})))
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


def allocator_label(name: str, options: str = "{}") -> str:
    """How reports name an allocator: its plugin's ``label`` (the class attribute of its
    incentive or policy, e.g. ``"BiG-MRTA"``), else its registry name."""
    allocator = build_allocator(name, options)
    part = allocator.policy if allocator.policy is not None else allocator.incentive
    text = getattr(part, "label", None)
    return text.strip() if isinstance(text, str) and text.strip() else name


def allocator_labels(allocators: Sequence[str], options: Mapping[str, str]) -> dict[str, str]:
    """:func:`allocator_label` of each (``options``: name -> JSON text); labels that two
    allocators share get the registry name appended, ``"BiG-CAM [bigcam]"``."""
    labels = {m: allocator_label(m, options.get(m, "{}")) for m in allocators}
    counts = Counter(labels.values())
    return {m: f"{text} [{m}]" if counts[text] > 1 else text for m, text in labels.items()}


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


def run_settings(
    config: BenchmarkConfig,
    sizes: Sequence[Size],
    allocators: Sequence[str],
    options: Mapping[str, str],
    played: Mapping[str, str],
) -> dict[str, Any]:
    """The ``run.json`` object: what the rows of ``results.csv`` depend on.

    ``options``: allocator -> options as JSON text; ``played``: allocator -> its ``plugins``
    cell (kind, name, package and version of every part).
    """
    return {
        "format": RUN_FORMAT,
        "sizes": [s.label for s in sizes],
        "count": config.count,
        "allocators": list(allocators),
        "options": {m: json.loads(options[m]) for m in allocators},
        "scenarios": str(Path(config.scenarios).resolve()),
        "seed": config.seed,
        "plugins": {m: played[m] for m in allocators},
        "episode_timeout_s": config.episode_timeout,
        "suite": config.suite,
        "files": [str(Path(f).resolve()) for f in config.files],
        "problem": config.problem,
    }


def read_settings(path: Path) -> dict[str, Any] | None:
    """The settings in ``run.json`` (None if there is none); ValueError if it is not one."""
    if not path.exists() and not path.is_symlink():
        return None
    data = read_json(path)
    if not isinstance(data, dict) or data.get("format") != RUN_FORMAT:
        raise ValueError(f"{path}: is not a {RUN_FORMAT} file")
    return data


def settings_differences(saved: Mapping[str, Any], now: Mapping[str, Any]) -> list[str]:
    """One line per setting of :data:`RESUME_SETTINGS` that differs: ``"seed: 0 there, 9 now"``."""
    out = []
    for key in RESUME_SETTINGS:
        default = SETTING_DEFAULTS.get(key)
        if saved.get(key, default) != now.get(key, default):
            there = json.dumps(saved.get(key), sort_keys=True)
            here = json.dumps(now.get(key), sort_keys=True)
            out.append(f"{key}: {there} there, {here} now")
    return out


def _stderr_now(text: str) -> None:
    """One line on stderr, written straight to the file descriptor (safe in a signal handler,
    where a buffered write could be re-entered)."""
    line = f"\nmrta benchmark: {text}\n"
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        print(line, end="", file=sys.stderr)
        return
    with suppress(OSError):
        os.write(fd, line.encode("utf-8", "replace"))


class _Interrupts:
    """SIGINT while installed (main thread only): the first stops handing out episodes and
    says how many still run; the second, while ``armed``, raises KeyboardInterrupt; later ones
    (while cleaning up) are ignored."""

    def __init__(self, execution: Execution, notify: Callable[[str], None]) -> None:
        self.execution, self.notify = execution, notify
        self.count = 0
        self.armed = True
        self._previous: Any = None
        self._installed = False

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            previous = self._previous if self._previous is not None else signal.SIG_DFL
            signal.signal(signal.SIGINT, previous)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.count += 1
        if self.count == 1:
            self.execution.stop()
            n = self.execution.running
            self.notify(
                f"interrupted: starting no new episode, waiting for {n} running "
                f"episode{'' if n == 1 else 's'} (Ctrl-C again to stop at once)"
            )
        elif self.armed:
            self.armed = False
            raise KeyboardInterrupt


def _check_timeout(value: float | None) -> None:
    if value is not None and (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not math.isfinite(value)
        or value <= 0
    ):
        raise ValueError(f"episode_timeout: {value!r} must be a number of seconds > 0")


def _saved_rows(csv_path: Path) -> list[dict[str, Any]]:
    """The rows of an existing results.csv ([] if there is none)."""
    if not csv_path.exists() and not csv_path.is_symlink():
        return []
    try:
        return read_rows(csv_path)
    except ValueError as exc:
        raise ValueError(f"{exc} (--overwrite replaces it, or choose another --out)") from None


def run_benchmark(
    config: BenchmarkConfig, *, echo: Callable[[str], None] | None = None
) -> BenchmarkResult:
    """Run the benchmark of ``config``; returns its rows and statistics, files written.

    ``echo`` receives the progress lines (default: print to stderr). Ctrl-C saves the rows done
    and raises BenchmarkInterrupted (see the module docstring); an episode that fails raises
    JobError after saving. Refuses (ValueError) an ``out`` holding rows unless ``resume`` or
    ``overwrite``, and a ``resume`` whose settings are not the saved run's.
    """

    def _stderr(text: str) -> None:
        print(f"mrta benchmark: {text}", file=sys.stderr)

    say = echo or _stderr
    notify = echo or _stderr_now
    started = time.perf_counter()
    if config.backend not in BACKENDS:
        raise ValueError(f"backend: {config.backend!r} is not one of {', '.join(BACKENDS)}")
    chosen = suites.suite(config.suite)
    groups = [file_set(folder) for folder in config.files]
    if groups:
        names = [g.label for g, _ in groups]
        if len(set(names)) != len(names):
            groups = [file_set(f, str(f)) for f in config.files]  # same names: full paths
        sizes: list[Size] = [g for g, _ in groups]
    else:
        sizes = list(dict.fromkeys(config.sizes or chosen.sizes))
    if not sizes:
        raise ValueError("sizes: at least one size is needed")
    if config.resume and config.overwrite:
        raise ValueError(
            "resume and overwrite: choose one (continue the saved rows, or replace them)"
        )
    _check_timeout(config.episode_timeout)
    out = Path(config.out)
    check_writable_dir(out)
    csv_path, run_path = out / "results.csv", out / "run.json"
    saved = _saved_rows(csv_path)
    if saved and not config.resume and not config.overwrite:
        raise ValueError(
            f"{csv_path}: holds {len(saved)} rows of an earlier benchmark; --resume continues "
            "it (with the same settings), --overwrite replaces it, or choose another --out"
        )
    allocators, skipped = resolve_allocators(config.allocators, config.options, say)
    options = {m: options_json(config.options.get(m, {})) for m in allocators}
    labels = allocator_labels(allocators, options)
    settings = run_settings(
        config,
        sizes,
        allocators,
        options,
        {m: allocator_plugins(m, options[m]) for m in allocators},
    )
    replay_timeouts = False
    if config.resume and saved:
        previous = read_settings(run_path)
        if previous is None:
            say(f"resuming without {run_path} (an older run): checking the saved rows only")
        else:
            differences = settings_differences(previous, settings)
            if differences:
                raise ValueError(
                    f"{run_path}: --resume continues the run saved there, made with other "
                    f"settings ({'; '.join(differences)}); resume with its settings, "
                    "--overwrite to replace its rows, or choose another --out"
                )
            replay_timeouts = previous.get("episode_timeout_s") != config.episode_timeout

    # Scenario sets, and the jobs in their final (CSV) order: size, scenario, allocator.
    jobs: list[Job] = []
    order: dict[tuple[int, int, int], Job] = {}
    folder = Path(config.scenarios) / chosen.folder
    generator = dict(chosen.generator)
    if config.problem != "collective-transport":
        generator["problem"] = config.problem
        folder = folder / config.problem  # never mixed with another problem's files
    for i, size in enumerate(sizes):
        members = (
            groups[i][1]
            if groups
            else scenario_set(folder, size, config.count, config.seed, **generator)
        )
        for ref, scenario in members:
            data = scenario.to_dict()
            for j, m in enumerate(allocators):
                job = Job(size.label, ref.name, data, m, options[m], ref.episode_seed)
                jobs.append(job)
                order[(ref.index, i, j)] = job
    where = (
        f"{len(groups)} folder(s) of scenario files"
        if groups
        else f"suite {chosen.name}: {len(sizes)} size(s) x {config.count} scenario(s) from {folder}"
    )
    say(f"{where}, {len(allocators)} allocator(s): {', '.join(allocators)}")
    position = {job.key: n for n, job in enumerate(jobs)}

    rows: dict[tuple[str, str, str], dict[str, Any]] = {}
    if config.resume and saved:
        for row in saved:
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
            if replay_timeouts and row["status"] == "timeout":
                continue
            rows[key] = row
        replayed = len(saved) - len(rows)
        say(
            f"resuming: {len(rows)} of {len(jobs)} rows already in {csv_path}"
            + (
                f"; playing again the {replayed} stopped by another episode time limit"
                if replayed
                else ""
            )
        )
    if saved and config.overwrite:
        for name in OUTPUT_FILES:
            target = out / name
            if target.is_file() and not target.is_symlink():  # a link is kept: rewritten
                target.unlink()
        say(f"overwriting the {len(saved)} rows of {csv_path}")
    write_json(run_path, settings, indent=1)

    # Play scenario by scenario across sizes, so the progress bar's rate (and ETA) is steady.
    todo = [order[k] for k in sorted(order) if order[k].key not in rows]
    reused = len(rows)

    def save() -> None:
        write_rows(csv_path, [rows[k] for k in sorted(rows, key=position.__getitem__)])

    save()  # the CSV now matches run.json, whatever happens next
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
    interrupted = False
    try:
        execution = execute(
            todo, config.backend, workers, config.address, timeout=config.episode_timeout
        )
    except BaseException:
        bar.close()
        raise
    try:
        with _Interrupts(execution, notify) as interrupts:
            try:
                saved_at_stop, dirty = False, False
                while not execution.finished:
                    done = execution.poll()
                    for row in done:
                        rows[(row["size"], row["scenario"], row["allocator"])] = row
                        bar.update(1)
                    dirty = dirty or bool(done)
                    if interrupts.count and not saved_at_stop:
                        save()
                        saved_at_stop, dirty, last_save = True, False, time.monotonic()
                    elif dirty and time.monotonic() - last_save >= SAVE_EVERY_S:
                        save()
                        dirty, last_save = False, time.monotonic()
            except KeyboardInterrupt:
                interrupted = True
            finally:
                interrupts.armed = False
                execution.close()
                bar.close()
                save()
    except JobError as exc:
        raise JobError(f"{exc}; {len(rows)} rows saved in {csv_path} (--resume continues)") from exc
    if interrupted or (interrupts.count and len(rows) < len(jobs)):
        raise BenchmarkInterrupted(csv_path, len(rows), len(jobs))
    run_wall = time.perf_counter() - run_started

    ordered = [rows[k] for k in sorted(rows, key=position.__getitem__)]
    size_labels = [s.label for s in sizes]
    completion = _stats.completion_stats(ordered, size_labels, allocators)
    tests = _stats.pairwise_tests(ordered, size_labels, allocators)
    timing = _stats.timing_stats(ordered, size_labels, allocators)
    timeouts = _stats.timeouts(ordered, size_labels, allocators)
    played: dict[str, dict[str, int]] = {m: {} for m in allocators}
    for row in ordered:
        cells = played[row["allocator"]]
        cells[row["plugins"]] = cells.get(row["plugins"], 0) + 1
    for m, cells in played.items():
        if len(cells) > 1:
            say(
                f"warning: the rows of {m!r} were made by different plugins or versions: "
                + "; ".join(f"[{k or 'not recorded'}] ({n} rows)" for k, n in cells.items())
            )
    files = {"csv": csv_path, "run": run_path}
    files["boxplot"] = _plots.completion_boxplots(
        ordered, sizes, allocators, out / "completion_boxplot.png", labels
    )
    files["time_plot"] = _plots.decision_time_plot(
        timing, sizes, allocators, out / "decision_time.png", labels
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
        "episode_timeout_s": config.episode_timeout,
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
        labels=labels,
        plugins=played,
        timeouts=timeouts,
    )
    files["report"] = atomic_write(out / "report.md", lambda f: f.write(text))
    summary = {
        "format": SUMMARY_FORMAT,
        "config": {
            "sizes": size_labels,
            "count": config.count,
            "allocators": allocators,
            "options": settings["options"],
            "scenarios": str(config.scenarios),
            "seed": config.seed,
            "backend": config.backend,
            "workers": workers,
            "address": config.address,
            "episode_timeout_s": config.episode_timeout,
        },
        "labels": labels,
        "plugins": played,
        "skipped": skipped,
        "machine": _machine(),
        "wall_time_s": wall,
        "run_time_s": run_wall,
        "episodes_run": len(todo),
        "episodes_reused": reused,
        "completion": completion,
        "tests": tests,
        "timing": timing,
        "timeouts": timeouts,
        "paper_table_i": paper.as_json(),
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
        labels=labels,
        timeouts=timeouts,
    )
