"""Digests of every trace of the quick set, per allocator: is behaviour unchanged?

Plays each allocator on the first 10 scenarios of the four smallest sizes of the paper's grid
(``generate_scenario(n, m, seed=k)``, the benchmark's episode seeds) and prints the sha256 of
its decisions and completed tasks. Run it before and after a change that must not alter
behaviour (a refactor, a speed-up): equal digests mean bit-identical traces. Session 3's
refactor kept these, the digests at its start (CONTRIBUTING.md, "What a change must keep")::

    python benchmarks/trace_digests.py [--json OUT.json]
"""

from __future__ import annotations

import argparse
import hashlib
import json

from mrta import Allocator, generate_scenario
from mrta.bench.grid import QUICK_COUNT, QUICK_SIZES, episode_seed

ALLOCATORS = ("bigmrta", "feasrnd", "capam", "capam-matched", "bigcam", "bigcam-nearest")


def digests() -> dict[str, str]:
    out = {}
    for name in ALLOCATORS:
        allocator = Allocator(name)
        digest = hashlib.sha256()
        for size in QUICK_SIZES:
            for k in range(QUICK_COUNT):
                scenario = generate_scenario(size.n_tasks, size.n_robots, seed=k)
                episode = allocator.run(scenario, seed=episode_seed(size, k))
                digest.update(json.dumps(episode.decisions, sort_keys=True).encode())
                digest.update(json.dumps(episode.completed).encode())
        out[name] = digest.hexdigest()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--json", default=None, help="also write the digests to this file")
    args = parser.parse_args()
    found = digests()
    for name, value in found.items():
        print(f"{name:16s} {value}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(found, handle, indent=1)


if __name__ == "__main__":
    main()
