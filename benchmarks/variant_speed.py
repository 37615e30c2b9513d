"""What the variants cost in time: BiG-MRTA episodes, plain and with each variant suite.

Prints a table of whole-episode wall times (mean over seeds) for

- 500 tasks / 120 robots, plain (the paper grid's largest size: the 2 s target), and
- 500 / 60, plain and under each variant suite's generator (mrta/bench/suites.py): the target
  is at most 1.5x the plain episode.

With ``--baseline DIR`` (a source tree of another commit, e.g. ``git worktree add /tmp/base
<commit>``) the plain rows are also measured with that tree's code, in a subprocess, in the same
run, alternating with this tree's, so the two columns share the machine's state::

    python benchmarks/variant_speed.py --seeds 5 --baseline /tmp/base

Timings are noisy on a shared machine (+-30 % between runs of the same code): compare columns of
one run, never across runs. Nothing here is a test; it prints numbers for docs/performance.md.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MEASURE = r"""
import json, sys, time
from mrta import Allocator, generate_scenario
spec = json.loads(sys.argv[1])
allocator = Allocator("bigmrta")
allocator.run(generate_scenario(60, 40, seed=99))  # load the compiled matcher once
out = []
for seed in spec["seeds"]:
    scenario = generate_scenario(spec["n_tasks"], spec["n_robots"], seed=seed, **spec["generator"])
    start = time.perf_counter()
    episode = allocator.run(scenario)
    out.append([time.perf_counter() - start, len(episode.decisions), episode.completion_rate])
print(json.dumps(out))
"""


def _measure(
    tree: Path | None, n_tasks: int, n_robots: int, seeds: list[int], generator: dict
) -> list[list[float]]:
    """Run MEASURE with this tree's code (tree None) or another source tree's."""
    env = dict(os.environ)
    if tree is not None:
        shim = Path(tempfile.mkdtemp(prefix="mrta-baseline-"))
        (shim / "mrta_plugins").symlink_to(tree.resolve() / "plugins")
        env["PYTHONPATH"] = f"{tree.resolve()}{os.pathsep}{shim}"
    spec = json.dumps(
        {"n_tasks": n_tasks, "n_robots": n_robots, "seeds": seeds, "generator": generator}
    )
    done = subprocess.run(
        [sys.executable, "-c", MEASURE, spec], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=5, help="scenarios per row (default 5)")
    parser.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="a source tree of another commit to time side by side",
    )
    args = parser.parse_args()
    from mrta.bench.suites import SUITES, VARIANT_SUITES

    seeds = list(range(args.seeds))
    rows = []

    def mean(runs: list[list[float]], k: int) -> float:
        return sum(r[k] for r in runs) / len(runs)

    for label, size, generator in [("plain", (500, 120), {}), ("plain", (500, 60), {})] + [
        (name, (500, 60), dict(SUITES[name].generator)) for name in VARIANT_SUITES
    ]:
        now = _measure(None, *size, seeds, generator)
        before = (
            _measure(args.baseline, *size, seeds, {})
            if (args.baseline is not None and not generator)
            else None
        )
        rows.append((label, size, now, before))
        print(f"  measured {label} {size[0]}x{size[1]}", file=sys.stderr, flush=True)

    plain60 = next(mean(r[2], 0) for r in rows if r[0] == "plain" and r[1] == (500, 60))
    print(f"BiG-MRTA whole episodes, mean of {len(seeds)} seeds ({time.strftime('%Y-%m-%d')})")
    print()
    print(
        "| scenarios | N_T x N_R | episode s | decisions | ms / decision | vs plain 500x60 |"
        + (" baseline episode s |" if args.baseline else "")
    )
    print("|---|---|--:|--:|--:|--:|" + ("--:|" if args.baseline else ""))
    for label, (n_t, n_r), now, before in rows:
        wall, decisions = mean(now, 0), mean(now, 1)
        ratio = f"{wall / plain60:.2f}x" if n_r == 60 else ""
        line = (
            f"| {label} | {n_t}x{n_r} | {wall:.2f} | {decisions:.0f} | "
            f"{1000 * wall / decisions:.3f} | {ratio} |"
        )
        if args.baseline:
            line += f" {mean(before, 0):.2f} |" if before else " |"
        print(line)


if __name__ == "__main__":
    main()
