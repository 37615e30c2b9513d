"""Paired comparison of allocators against a reference, across benchmark output folders.

Reads ``results.csv`` of each ``mrta benchmark`` output folder given, matches rows by (group,
scenario) — runs made on the same scenario files pair up, even with different allocator lists —
and prints, per group, every allocator's mean completion and its paired difference to the
reference (mean, paired t-test and Wilcoxon p-values), e.g. for docs/optimality.md::

    python benchmarks/paired_table.py --reference rollout results/rollout results/learned

A group is a size label (``50x6``) or, for ``mrta benchmark --files``, a folder's name. With
``--reference 100`` the reference is a completion of 100 % on every scenario (standard instances
whose best-known routes complete every task). Rows whose status is not ``ok`` are left out.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np
from scipy import stats


def read(folders: list[Path]) -> dict[tuple[str, str], dict[str, float]]:
    """(group, scenario) -> {allocator: completion %} over every folder's results.csv."""
    out: dict[tuple[str, str], dict[str, float]] = defaultdict(dict)
    for folder in folders:
        with open(folder / "results.csv", newline="", encoding="utf-8") as handle:
            for row in csv.DictReader(handle):
                if row.get("status", "ok") not in ("ok", ""):
                    continue
                key = (row["size"], row["scenario"])
                out[key][row["allocator"]] = 100.0 * float(row["completion_rate"])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("folders", type=Path, nargs="+", help="mrta benchmark output folders")
    parser.add_argument("--reference", required=True, help="an allocator name, or 100")
    args = parser.parse_args()
    table = read(args.folders)
    groups = list(dict.fromkeys(group for group, _ in table))
    allocators = sorted({a for cells in table.values() for a in cells} - {args.reference})
    print(
        f"reference: {args.reference}; cells: mean % (mean difference to it, pp; t-test p; "
        "Wilcoxon p; n)"
    )
    print()
    print("| group | " + " | ".join(allocators) + " |")
    print("|---|" + "--:|" * len(allocators))
    for group in groups:
        cells = []
        for name in allocators:
            pairs = [
                (c[name], 100.0 if args.reference == "100" else c[args.reference])
                for (g, _), c in table.items()
                if g == group and name in c and (args.reference == "100" or args.reference in c)
            ]
            if not pairs:
                cells.append("")
                continue
            x, y = np.array(pairs).T
            d = x - y
            t = stats.ttest_rel(x, y).pvalue if np.ptp(d) > 0 else float("nan")
            w = stats.wilcoxon(x, y).pvalue if np.any(d) and len(d) > 1 else float("nan")
            cells.append(f"{x.mean():.1f} ({d.mean():+.2f}; {t:.2g}; {w:.2g}; {len(d)})")
        print(f"| {group} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
