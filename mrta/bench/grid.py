"""The paper's evaluation grid (docs/evaluation.md): sizes, scenario sets and episode seeds.

A size is N_T = 50 s_t tasks and N_R = 6 s_t s_r robots, s_t in {1, 2, 5, 10}, s_r in {1, 2}.
Its test set is a folder of scenario files written once and reused, so that every allocator (and
every later run) sees the same scenarios::

    <scenarios>/<N_T>x<N_R>/scenario_<N_T>_<N_R>_<seed:05d>.json

Scenario ``k`` of a size is drawn with seed ``base_seed + k`` exactly as ``mrta generate`` draws
its files (``mrta generate --tasks 50 --robots 6 --seed 0 --count 100 --out DIR`` writes the same
set). The robot count is not drawn, so the sizes s_r = 1 and s_r = 2 of one s_t share their task
layouts scenario by scenario: the effect of doubling the fleet is seen on the same tasks. A set of
count ``n`` is the first ``n`` files of any larger set, so ``--quick`` reuses the full grid's files.

The episode seed (the generator handed to the allocator, e.g. Feas-Rnd's draws) is a function of
the scenario alone (:func:`episode_seed`), never of worker order.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mrta.scenario import Scenario, generate_scenario


@dataclass(frozen=True, order=True)
class Size:
    """One problem size of the grid: ``n_tasks`` tasks and ``n_robots`` robots."""

    n_tasks: int
    n_robots: int

    def __post_init__(self) -> None:
        for field_name in ("n_tasks", "n_robots"):
            value = getattr(self, field_name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"size.{field_name}: {value!r} must be an integer >= 1")

    @property
    def label(self) -> str:
        """``"<N_T>x<N_R>"``, e.g. ``"50x6"`` (the CSV's ``size`` column and folder name)."""
        return f"{self.n_tasks}x{self.n_robots}"

    @classmethod
    def parse(cls, text: str) -> Size:
        """``"50x6"`` (or ``"50/6"``) -> Size(50, 6); ValueError naming the text otherwise."""
        parts = text.replace("/", "x").lower().split("x")
        if len(parts) != 2:
            raise ValueError(f"size: {text!r} must be N_TxN_R, e.g. 50x6")
        try:
            n_t, n_r = int(parts[0]), int(parts[1])
        except ValueError:
            raise ValueError(f"size: {text!r} must be N_TxN_R with integers, e.g. 50x6") from None
        if n_t < 1 or n_r < 1:
            raise ValueError(f"size: {text!r} needs N_T >= 1 and N_R >= 1")
        return cls(n_t, n_r)


#: The paper's eight sizes, (s_t, s_r) in {1, 2, 5, 10} x {1, 2}, in the paper's order.
PAPER_SIZES: tuple[Size, ...] = tuple(
    Size(50 * s_t, 6 * s_t * s_r) for s_t in (1, 2, 5, 10) for s_r in (1, 2)
)
#: Scenarios per size in the paper.
PAPER_COUNT = 100
#: ``--quick``: the four smallest sizes (both panels of the 50- and 100-task rows of Fig. 4).
QUICK_SIZES: tuple[Size, ...] = PAPER_SIZES[:4]
#: ``--quick``: scenarios per size.
QUICK_COUNT = 10


def scale_factors(size: Size) -> tuple[float, float]:
    """(s_t, s_r) of a size: s_t = N_T / 50, s_r = N_R / (6 s_t) (not integers off the grid)."""
    s_t = size.n_tasks / 50
    return s_t, size.n_robots / (6 * s_t)


def scenario_name(size: Size, seed: int) -> str:
    """The file stem of a scenario, as ``mrta generate`` names it."""
    return f"scenario_{size.n_tasks}_{size.n_robots}_{seed:05d}"


def episode_seed(size: Size, scenario_seed: int) -> int:
    """The seed of every episode played on a scenario: a hash of (seed, N_T, N_R), 32 bits.

    Deterministic, the same for every allocator (common random numbers) and independent of the
    stream that drew the scenario itself.
    """
    sequence = np.random.SeedSequence(
        entropy=int(scenario_seed), spawn_key=(size.n_tasks, size.n_robots, 1)
    )
    return int(sequence.generate_state(1, dtype=np.uint32)[0])


@dataclass(frozen=True)
class ScenarioRef:
    """One scenario of a test set: where it is, and the seeds that identify it."""

    size: Size
    index: int  # k, 0-based position in the set
    seed: int  # scenario seed (base_seed + k)
    name: str  # file stem
    path: Path

    @property
    def episode_seed(self) -> int:
        """The seed of episodes played on this scenario (:func:`episode_seed`)."""
        return episode_seed(self.size, self.seed)


@dataclass(frozen=True, order=True)
class FileGroup(Size):
    """A folder of scenario files played as one group (``mrta benchmark --files``): its label
    is the folder's name; ``n_tasks`` and ``n_robots`` are those of its largest scenario."""

    name: str = ""

    @property
    def label(self) -> str:
        return self.name


def file_set(
    folder: str | os.PathLike[str], label: str | None = None
) -> tuple[FileGroup, list[tuple[ScenarioRef, Scenario]]]:
    """The scenario files (``*.json``, sorted by name) of ``folder`` as one group.

    Scenario k gets seed k for its episodes (:func:`episode_seed` of its own size), so every
    allocator plays it with the same seed. ValueError for a folder with no scenario file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"--files: {folder} is not a folder of scenario files")
    paths = sorted(folder.glob("*.json"))
    if not paths:
        raise ValueError(f"--files: {folder} holds no *.json scenario file")
    scenarios = [Scenario.load(p) for p in paths]
    group = FileGroup(
        max(s.n_tasks for s in scenarios),
        max(s.n_robots for s in scenarios),
        name=label or folder.name,
    )
    out = []
    for k, (path, scenario) in enumerate(zip(paths, scenarios, strict=True)):
        size = Size(scenario.n_tasks, scenario.n_robots)
        out.append((ScenarioRef(size, k, k, path.stem, path), scenario))
    return group, out


def scenario_set(
    folder: str | os.PathLike[str], size: Size, count: int, base_seed: int = 0, **generator: object
) -> list[tuple[ScenarioRef, Scenario]]:
    """The ``count`` scenarios of ``size`` in ``folder/<label>/``: loaded, or drawn and written.

    A file that exists is read (and checked against the size); a missing one is generated
    with seed ``base_seed + k`` and written atomically. ``generator`` options go to
    :func:`mrta.scenario.generate_scenario` (capacity, range, speed, demand, deadline, area).
    """
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"count: {count!r} scenarios per size must be an integer >= 1")
    if isinstance(base_seed, bool) or not isinstance(base_seed, int) or base_seed < 0:
        raise ValueError(f"seed: {base_seed!r} must be an integer >= 0")
    directory = Path(folder) / size.label
    out = []
    for k in range(count):
        seed = base_seed + k
        name = scenario_name(size, seed)
        path = directory / f"{name}.json"
        if path.exists():
            scenario = Scenario.load(path)
            if (scenario.n_tasks, scenario.n_robots) != (size.n_tasks, size.n_robots):
                raise ValueError(
                    f"{path}: has {scenario.n_tasks} tasks / {scenario.n_robots} "
                    f"robots, expected {size.n_tasks} / {size.n_robots}"
                )
        else:
            scenario = generate_scenario(size.n_tasks, size.n_robots, seed, name=name, **generator)  # type: ignore[arg-type]
            scenario.save(path)
        out.append((ScenarioRef(size, k, seed, name, path), scenario))
    return out
