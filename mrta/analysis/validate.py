"""Choosing a learned model on validation scenarios, kept apart from the benchmark's test seeds.

A training run leaves several candidate models: its milestones (``checkpoints/step-N.pt``) and
its latest ``model.pt``. :func:`validate` plays every candidate (greedy, as the benchmark
plays) and a reference allocator (BiG-MRTA by default) on the same validation scenarios:
``count`` scenarios per size of each suite, scenario k drawn with seed ``seed + k`` (default
10 000 + k) and the suite's generator settings (:mod:`mrta.bench.suites`), every episode with
the benchmark's episode seed of that scenario. The benchmark's test scenarios use seeds 0..99,
so seeds below :data:`TEST_SEEDS` are refused: a model chosen on its test set would make the
test numbers meaningless.

The score of a candidate is its mean completion over all its validation episodes, and its
paired difference to the reference on the same episodes (t-test and Wilcoxon,
:func:`mrta.bench.stats.paired_tests`); the best candidate is the one with the highest mean
(ties: fewer training steps). :func:`ship` exports a chosen candidate as a model-only
checkpoint (weights and training metadata, no optimizer state), the form a plugin's
``models/default.pt`` takes.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mrta.bench.grid import Size, episode_seed, scenario_name
from mrta.bench.stats import paired_tests
from mrta.bench.suites import suite as find_suite
from mrta.scenario import generate_scenario

#: The benchmark's test scenarios use seeds 0..TEST_SEEDS - 1 at every size; validation
#: seeds must lie above them.
TEST_SEEDS = 100
#: Default first validation seed (the one docs/training.md has always used).
SEED = 10_000


@dataclass(frozen=True)
class Group:
    """One validation group: ``count`` scenarios of ``size`` in ``suite``."""

    suite: str
    size: Size

    @property
    def label(self) -> str:
        """``paper/50x6``, ``faults/250x30``, ..."""
        return f"{self.suite}/{self.size.label}"


@dataclass
class Candidate:
    """One candidate's validation result.

    Attributes:
        checkpoint: the checkpoint file played.
        steps: its training steps.
        completion: mean completion over every validation episode (fraction of tasks).
        diff: mean paired difference to the reference, percentage points.
        t_pvalue, w_pvalue: paired t-test and Wilcoxon p-values of that difference.
        groups: per group label, {"completion", "diff", "t_pvalue"} (the same, per group).
    """

    checkpoint: str
    steps: int
    completion: float
    diff: float
    t_pvalue: float
    w_pvalue: float
    groups: dict[str, dict[str, float]] = field(default_factory=dict)


@dataclass
class Validation:
    """Every candidate's result, the reference's, and the episodes behind them."""

    model: str
    reference: str
    seed: int
    count: int
    groups: list[str]
    reference_completion: dict[str, float]
    candidates: list[Candidate]
    rows: list[dict[str, Any]]

    @property
    def best(self) -> Candidate:
        """The candidate with the highest mean completion (ties: fewer training steps)."""
        return max(self.candidates, key=lambda c: (c.completion, -c.steps))

    def table(self) -> str:
        """A Markdown table: one row per candidate, one column per group, + the overall."""
        row = _markdown_row
        head = ["checkpoint", "steps", *self.groups, "all", "vs " + self.reference, "p (t)"]
        ref = self.reference_completion
        lines = [
            *_markdown_head(head),
            row(
                [
                    self.reference,
                    "",
                    *(f"{100 * ref[g]:.1f}" for g in [*self.groups, "all"]),
                    "",
                    "",
                ]
            ),
        ]
        best = self.best
        for c in self.candidates:
            name = Path(c.checkpoint).name + (" (best)" if c is best else "")
            cells = [f"{100 * c.groups[g]['completion']:.1f}" for g in self.groups]
            score = [f"{100 * c.completion:.1f}", f"{c.diff:+.2f}", f"{c.t_pvalue:.2g}"]
            lines.append(row([name, str(c.steps), *cells, *score]))
        return "\n".join(lines)

    def diff_table(self, alpha: float = 0.05) -> str:
        """A Markdown table of each candidate's paired difference to the reference per group
        (percentage points; bold where the group's paired t-test has p < ``alpha``)."""

        def cell(diff: float, p: float) -> str:
            text = f"{diff:+.2f}"
            return f"**{text}**" if p < alpha else text

        lines = _markdown_head(["checkpoint", "steps", *self.groups, "all"])
        for c in self.candidates:
            cells = [cell(c.groups[g]["diff"], c.groups[g]["t_pvalue"]) for g in self.groups]
            row = [Path(c.checkpoint).name, str(c.steps), *cells, cell(c.diff, c.t_pvalue)]
            lines.append(_markdown_row(row))
        return "\n".join(lines)

    def report(self) -> str:
        """validation.md: the completion table, then the paired differences per group."""
        return (
            f"{self.table()}\n\nPaired difference to {self.reference} (points; bold: paired "
            f"t-test p < 0.05; {self.count} scenarios per group, seeds {self.seed} + k):\n\n"
            f"{self.diff_table()}"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (without the episode rows)."""
        return {
            "model": self.model,
            "reference": self.reference,
            "seed": self.seed,
            "count": self.count,
            "groups": self.groups,
            "reference_completion": self.reference_completion,
            "candidates": [c.__dict__ for c in self.candidates],
            "best": self.best.checkpoint,
        }


def _markdown_row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _markdown_head(head: Sequence[str]) -> list[str]:
    """A table's header and rule: the first two columns left-aligned, the rest right."""
    return [_markdown_row(head), "|" + "---|" * 2 + "--:|" * (len(head) - 2)]


def groups_of(suites: Sequence[str], sizes: Sequence[Size] | None = None) -> list[Group]:
    """The validation groups: each size of each suite (``sizes``: only those, each of which
    must be one of every listed suite's sizes)."""
    if not suites:
        raise ValueError("suites: none given")
    out = []
    for name in suites:
        s = find_suite(name)
        chosen = s.sizes if sizes is None else tuple(sizes)
        for size in chosen:
            if size not in s.sizes:
                raise ValueError(
                    f"sizes: {size.label} is not a size of suite {name!r} "
                    f"({', '.join(z.label for z in s.sizes)})"
                )
            out.append(Group(name, size))
    return out


def check_seed(seed: int, count: int) -> None:
    """ValueError unless ``seed`` is an integer >= TEST_SEEDS and ``count`` an integer >= 1."""
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count: {count!r} scenarios per group must be an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < TEST_SEEDS:
        raise ValueError(
            f"seed: {seed!r} must be an integer >= {TEST_SEEDS}: the benchmark's test scenarios "
            f"use seeds 0..{TEST_SEEDS - 1}, and a model must not be chosen on them"
        )


def validation_jobs(groups: Sequence[Group], count: int, seed: int) -> list[tuple[Group, Any]]:
    """(group, (name, scenario dict, episode seed)) for every validation scenario."""
    from mrta.bench.suites import SUITES

    out = []
    for group in groups:
        generator = dict(SUITES[group.suite].generator)
        for k in range(count):
            s = seed + k
            name = scenario_name(group.size, s)
            scenario = generate_scenario(
                group.size.n_tasks, group.size.n_robots, s, name=name, **generator
            )
            out.append((group, (name, scenario.to_dict(), episode_seed(group.size, s))))
    return out


#: The columns of a validation's episode file (``validation.csv`` of ``mrta analyze validate``):
#: a candidate's checkpoint path and training steps, empty for the reference.
EPISODE_COLUMNS = ("allocator", "checkpoint", "steps", "group", "scenario", "completion_rate")


def read_episodes(path: str | os.PathLike[str]) -> list[dict[str, str]]:
    """The episodes of a ``validation.csv``, one dict per row (values as written).

    Raises ValueError naming the file and the columns it lacks if it is not such a file.
    """
    import csv

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    missing = set(EPISODE_COLUMNS) - (set(rows[0]) if rows else set())
    if not rows or missing:
        raise ValueError(f"{path}: not a validation.csv (missing {sorted(missing)})")
    return rows


#: The columns of an episode cache file (:class:`EpisodeCache`).
CACHE_COLUMNS = (
    "allocator",
    "options",
    "models",
    "group",
    "scenario",
    "scenario_sha1",
    "episode_seed",
    "cpu",
    "completion_rate",
)


def cpu_class() -> str:
    """The CPU's kernel class, e.g. ``x86_64/AVX512_SKX``: numpy's and torch's kernels differ
    by it (AVX-512 or AVX2 code paths), and the last bits of a float can break a tie between
    two robots the other way (CONTRIBUTING.md, "The digests depend on the CPU")."""
    import platform

    try:
        from numpy._core._multiarray_umath import (  # type: ignore[import-not-found]
            __cpu_features__ as features,
        )
    except ImportError:  # pragma: no cover - numpy's private module moved
        features = {}
    levels = ("AVX512_SKX", "AVX512F", "AVX2", "AVX", "SSE42", "SVE", "ASIMD", "NEON")
    level = next((name for name in levels if features.get(name)), "")
    return f"{platform.machine()}/{level}"


def file_digest(path: str | os.PathLike[str]) -> str:
    """``sha256:<hex>`` of a file's bytes."""
    import hashlib

    with open(path, "rb") as f:
        return f"sha256:{hashlib.file_digest(f, 'sha256').hexdigest()}"


def shipped_models_digest() -> str:
    """One digest of every model shipped in the installed ``mrta_plugins`` packages (their
    ``models/*.pt``): what an allocator that loads a shipped model reads."""
    import hashlib
    import importlib.util

    from mrta.plugins import registry
    from mrta.rl.checkpoint import shipped_models

    packages = set()
    for entry in registry().all():
        module = getattr(entry.factory, "__module__", "") or ""
        parts = module.split(".")
        if len(parts) >= 2 and parts[0] == "mrta_plugins":
            packages.add(".".join(parts[:2]))
    digest = hashlib.sha256()
    for package in sorted(packages):
        if importlib.util.find_spec(package) is None:
            continue
        for name, path in sorted(shipped_models(package).items()):
            digest.update(f"{package}/{name}={file_digest(path)};".encode())
    return f"sha256:{digest.hexdigest()}"


def may_load_a_shipped_model(allocator: str) -> bool:
    """Whether the registered ``allocator`` may read a shipped model when given no checkpoint
    file: its factory takes a ``checkpoint`` or ``base`` option (a planner over a base), or
    any option (``**kwargs``); an allocator not found counts as one that may."""
    from mrta.plugins import registry

    entries = [e for e in registry().all() if e.name == allocator]
    if not entries:
        return True
    for entry in entries:
        names = entry.option_names()
        if names is None or "checkpoint" in names or "base" in names:
            return True
    return False


class EpisodeCache:
    """Validation episodes already played, kept in a CSV file and read back instead of played.

    An episode's identity is the allocator, its options (a ``checkpoint`` file by the
    sha256 of its bytes, so a copied or moved milestone is the same candidate; an allocator
    given no checkpoint file by the digest of every shipped model, since it may load one), the
    group, the scenario's name and the sha1 of its JSON data, the episode seed and the CPU's
    kernel class (:func:`cpu_class`: another CPU may break a tie the other way). An
    allocator that cannot load a model (:func:`may_load_a_shipped_model`: BiG-MRTA, Feas-Rnd)
    has no model digest, so its episodes stay valid when a new model is shipped. Rows are
    appended as episodes end, so an interrupted validation keeps what it played. The cache
    does not know about code: start a new file after changing an allocator or the simulator.

    Raises ValueError naming the file and the line if it is not such a cache.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        import csv

        self.path = Path(path)
        self.rows: dict[tuple[str, ...], float] = {}
        if self.path.is_dir():
            raise ValueError(f"cache: {self.path} is a folder, not a CSV file")
        if not self.path.exists() or self.path.stat().st_size == 0:
            return
        with open(self.path, newline="") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None or tuple(header) != CACHE_COLUMNS:
                raise ValueError(
                    f"cache: {self.path} is not a validation episode cache (its header "
                    f"must be {','.join(CACHE_COLUMNS)})"
                )
            for line, row in enumerate(reader, start=2):
                if not row:
                    continue
                if len(row) != len(CACHE_COLUMNS):
                    raise ValueError(
                        f"cache: {self.path} line {line} has {len(row)} fields, not "
                        f"{len(CACHE_COLUMNS)}"
                    )
                try:
                    value = float(row[-1])
                except ValueError:
                    value = float("nan")
                if not 0.0 <= value <= 1.0:
                    raise ValueError(
                        f"cache: {self.path} line {line}: completion_rate {row[-1]!r} is not "
                        "a fraction in [0, 1]"
                    )
                self.rows[tuple(row[:-1])] = value

    def __len__(self) -> int:
        return len(self.rows)

    def get(self, key: tuple[str, ...]) -> float | None:
        """The cached completion of an episode, or None."""
        return self.rows.get(key)

    def add(self, key: tuple[str, ...], completion: float) -> None:
        """Record an episode (appended to the file at once)."""
        import csv

        new = not self.path.exists() or self.path.stat().st_size == 0
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", newline="") as f:
            writer = csv.writer(f, lineterminator="\n")
            if new:
                writer.writerow(CACHE_COLUMNS)
            writer.writerow([*key, repr(float(completion))])
        self.rows[key] = float(completion)


def _scenario_digest(data: dict[str, Any]) -> str:
    import hashlib
    import json

    text = json.dumps(data, sort_keys=True, separators=(",", ":"))
    return hashlib.sha1(text.encode(), usedforsecurity=False).hexdigest()


def _play(
    allocator: str,
    options: dict[str, Any],
    scenarios: Sequence[tuple[Group, Any]],
    workers: int | None,
    bar: Any,
    cache: EpisodeCache | None = None,
) -> dict[tuple[str, str], float]:
    """Completion of ``allocator`` on each scenario, by (group label, scenario name); the
    episodes ``cache`` holds are read from it, the others played and added to it."""
    from mrta.bench.runner import Job, execute, options_json

    text = options_json(options)
    jobs = [Job(g.label, name, data, allocator, text, ep) for g, (name, data, ep) in scenarios]
    out: dict[tuple[str, str], float] = {}
    keys: dict[tuple[str, str], tuple[str, ...]] = {}
    if cache is not None:
        checkpoint = options.get("checkpoint")
        if checkpoint is not None and Path(checkpoint).is_file():
            keyed = options_json({**options, "checkpoint": file_digest(checkpoint)})
            models = ""
        else:
            keyed = text
            models = shipped_models_digest() if may_load_a_shipped_model(allocator) else ""
        todo = []
        cpu = cpu_class()
        for job in jobs:
            key = (
                allocator,
                keyed,
                models,
                job.size,
                job.scenario_name,
                _scenario_digest(job.scenario),
                str(job.seed),
                cpu,
            )
            cached = cache.get(key)
            if cached is None:
                keys[(job.size, job.scenario_name)] = key
                todo.append(job)
            else:
                out[(job.size, job.scenario_name)] = cached
                bar.update(1)
        jobs = todo
    if jobs:
        with execute(jobs, workers=workers) as execution:
            for row in execution:
                name = (row["size"], row["scenario"])
                out[name] = float(row["completion_rate"])
                if cache is not None:
                    cache.add(keys[name], out[name])
                bar.update(1)
    return out


def validate(
    checkpoints: Sequence[str | os.PathLike[str]],
    *,
    model: str | None = None,
    suites: Sequence[str] = ("paper",),
    sizes: Sequence[Size] | None = None,
    count: int = 20,
    seed: int = SEED,
    reference: str = "bigmrta",
    workers: int | None = None,
    progress: bool = True,
    cache: str | os.PathLike[str] | EpisodeCache | None = None,
) -> Validation:
    """Play every checkpoint and ``reference`` on the validation scenarios; their scores.

    Args:
        checkpoints: the candidate checkpoint files.
        model: the allocator that plays them (default: the learned model the first one names;
            its plugin takes a ``checkpoint`` option).
        suites, sizes: the groups (:func:`groups_of`).
        count: scenarios per group.
        seed: scenario k of a group has seed ``seed + k``; must be >= :data:`TEST_SEEDS`.
        reference: the allocator each candidate is paired against.
        workers: parallel episodes (default: every core).
        progress: show a progress report (stderr).
        cache: a CSV file of episodes already played (or its :class:`EpisodeCache`): those it holds
            are read instead of played, the others are played and appended to it (created if
            missing). Validating a run's next milestone then plays only the new candidate.
    """
    from mrta.analysis.sinkhorn import checkpoint_model, checkpoint_steps
    from mrta.progress import progress as progress_report

    if not checkpoints:
        raise ValueError("checkpoints: none given")
    check_seed(seed, count)
    paths = [Path(p) for p in checkpoints]
    for p in paths:
        if not p.is_file():
            raise ValueError(f"checkpoints: {p} is not a checkpoint file")
    if model is None:
        model = checkpoint_model(paths[0])
    groups = groups_of(suites, sizes)
    episodes = cache if cache is None or isinstance(cache, EpisodeCache) else EpisodeCache(cache)
    scenarios = validation_jobs(groups, count, seed)
    labels = [g.label for g in groups]
    bar: Any = progress_report(
        total=len(scenarios) * (len(paths) + 1),
        desc="validation",
        unit="episode",
        disable=not progress,
    )
    rows: list[dict[str, Any]] = []
    try:
        ref = _play(reference, {}, scenarios, workers, bar, episodes)
        keys = [(g.label, name) for g, (name, _, _) in scenarios]
        ref_values = np.array([ref[k] for k in keys])
        rows += [
            {"allocator": reference, "checkpoint": "", "steps": "", "group": g, "scenario": n}
            | {"completion_rate": ref[(g, n)]}
            for g, n in keys
        ]
        in_group = {g: np.array([k[0] == g for k in keys]) for g in labels}
        reference_completion = {g: float(ref_values[in_group[g]].mean()) for g in labels}
        reference_completion["all"] = float(ref_values.mean())
        candidates = []
        for path in paths:
            got = _play(model, {"checkpoint": str(path)}, scenarios, workers, bar, episodes)
            values = np.array([got[k] for k in keys])
            steps = checkpoint_steps(path)
            rows += [
                {"allocator": model, "checkpoint": str(path), "steps": steps, "group": g}
                | {"scenario": n, "completion_rate": got[(g, n)]}
                for g, n in keys
            ]
            tests = paired_tests(100 * values, 100 * ref_values)
            per_group = {}
            for g in labels:
                t = paired_tests(100 * values[in_group[g]], 100 * ref_values[in_group[g]])
                per_group[g] = {
                    "completion": float(values[in_group[g]].mean()),
                    "diff": t["mean_diff"],
                    "t_pvalue": t["t_pvalue"],
                }
            candidates.append(
                Candidate(
                    str(path),
                    steps,
                    float(values.mean()),
                    tests["mean_diff"],
                    tests["t_pvalue"],
                    tests["w_pvalue"],
                    per_group,
                )
            )
    finally:
        bar.close()
    return Validation(model, reference, seed, count, labels, reference_completion, candidates, rows)


def run_candidates(folder_or_files: Sequence[str | os.PathLike[str]]) -> list[Path]:
    """The candidate files, ordered by training steps: each argument a checkpoint file, or a
    folder whose milestones (``checkpoints/*.pt``, else its own ``*.pt`` but ``state.pt``) and
    ``model.pt`` (a training run's latest model) are taken. A file named twice, or a
    ``model.pt`` at the steps of its own run's milestone, is played once (two runs' files at
    the same steps are two candidates)."""
    from mrta.analysis.sinkhorn import checkpoint_steps

    found: list[Path] = []
    for item in folder_or_files:
        p = Path(item)
        if p.is_dir():
            sub = p / "checkpoints"
            files = sorted(sub.glob("*.pt")) if sub.is_dir() else sorted(p.glob("*.pt"))
            files = [f for f in files if f.name not in ("state.pt", "model.pt")]
            if (p / "model.pt").is_file():
                files.append(p / "model.pt")
            if not files:
                raise ValueError(f"checkpoints: {p} holds no *.pt checkpoint")
            found += files
        elif p.is_file():
            found.append(p)
        else:
            raise ValueError(f"checkpoints: {p} is neither a checkpoint file nor a folder")
    out: list[tuple[int, Path]] = []
    seen: set[Path] = set()
    steps_seen: set[tuple[Path, int]] = set()  # (run folder, steps): another run's differ
    for p in found:
        steps = checkpoint_steps(p)  # reads the file: once per candidate
        run = (p.parent.parent if p.parent.name == "checkpoints" else p.parent).resolve()
        if p.resolve() in seen or (p.name == "model.pt" and (run, steps) in steps_seen):
            continue
        seen.add(p.resolve())
        steps_seen.add((run, steps))
        out.append((steps, p))
    return [p for _, p in sorted(out, key=lambda item: item[0])]


def ship(checkpoint: str | os.PathLike[str], out: str | os.PathLike[str]) -> Path:
    """Write ``checkpoint``'s model alone (no optimizer or resume state) to ``out``."""
    from mrta.rl.checkpoint import Checkpoint, load_checkpoint, save_checkpoint

    c = load_checkpoint(checkpoint)
    return save_checkpoint(
        out, Checkpoint(c.model, c.arch, c.weights, c.training, observation=c.observation)
    )


def plot(validation: Validation, path: str | os.PathLike[str]) -> Path:
    """Validation completion against training steps, one line per group, the reference
    dashed in the same colour (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mrta.bench.plots import save_figure

    order = sorted(validation.candidates, key=lambda c: c.steps)
    steps = [max(c.steps, 1) for c in order]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for k, g in enumerate([*validation.groups, "all"]):
        colour = f"C{k % 10}"
        values = [100 * (c.completion if g == "all" else c.groups[g]["completion"]) for c in order]
        ax.plot(steps, values, marker="o", color=colour, label=g, lw=2 if g == "all" else 1)
        ax.axhline(100 * validation.reference_completion[g], color=colour, ls="--", lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("training steps")
    ax.set_ylabel("validation completion (%)")
    ax.set_title(
        f"{validation.model} checkpoints (solid) vs {validation.reference} (dashed), "
        f"{validation.count} scenarios per group"
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    out = save_figure(fig, path, dpi=120)
    plt.close(fig)
    return out
