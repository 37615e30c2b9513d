"""The evaluation of the paper (docs/evaluation.md): ``mrta benchmark`` as a library.

    >>> from mrta.bench import BenchmarkConfig, run_benchmark
    >>> result = run_benchmark(BenchmarkConfig(count=5, allocators=["bigmrta", "feasrnd"]))
    ... # doctest: +SKIP
    >>> print(result.tables())  # doctest: +SKIP

Modules: ``grid`` (sizes, scenario sets, seeds), ``runner`` (jobs and backends), ``results``
(the CSV), ``stats`` (statistics and paired tests), ``report`` (markdown, Table I), ``plots``
(PNG figures), ``benchmark`` (the whole run).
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
