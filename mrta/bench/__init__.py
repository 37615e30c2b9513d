"""The evaluation of the paper (docs/evaluation.md): ``mrta benchmark`` as a library.

    >>> from mrta.bench import BenchmarkConfig, run_benchmark
    >>> result = run_benchmark(BenchmarkConfig(count=5, allocators=["bigmrta", "feasrnd"]))
    ... # doctest: +SKIP
    >>> print(result.summary())  # doctest: +SKIP

Modules: ``grid`` (sizes, scenario sets, seeds), ``runner`` (jobs, backends, time limits),
``results`` (the CSV), ``stats`` (statistics and paired tests), ``report`` (markdown, the
terminal summary), ``paper`` (the paper's Table I), ``plots`` (figures, ``ax=None`` panels),
``benchmark`` (the whole run: saved rows, resume checks, Ctrl-C).
"""

from mrta.bench.benchmark import (
    BenchmarkConfig,
    BenchmarkInterrupted,
    BenchmarkResult,
    installed_allocators,
    run_benchmark,
)
from mrta.bench.grid import PAPER_SIZES, QUICK_COUNT, QUICK_SIZES, Size

__all__ = [
    "PAPER_SIZES",
    "QUICK_COUNT",
    "QUICK_SIZES",
    "BenchmarkConfig",
    "BenchmarkInterrupted",
    "BenchmarkResult",
    "Size",
    "installed_allocators",
    "run_benchmark",
]
