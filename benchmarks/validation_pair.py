"""Two checkpoints of one `mrta analyze validate` output, paired scenario by scenario.

`mrta analyze validate` pairs every candidate with the reference (BiG-MRTA). Choosing whether a
new checkpoint replaces a shipped one asks another question: is the new one better than the
old one on the same scenarios? This prints, per group and then over the paper's groups
(``paper/...``), the other suites' groups and all of them, the reference's, the old and the new
checkpoint's mean completion (%), the new one's paired difference to the reference and to the
old one (percentage points), each with the paired t-test's p and, for new - old, Wilcoxon's p:

    python benchmarks/validation_pair.py results/s21-val/validation.csv \
        --candidate 5005312 --against 3006464

A checkpoint is named by its training steps or by text in its path (exactly one candidate must
match). Only scenarios that all three played are used.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mrta.analysis.validate import read_episodes
from mrta.bench.stats import paired_tests

Episodes = dict[tuple[str, str], float]  # (group, scenario) -> completion fraction


def read(path: Path, reference: str) -> tuple[Episodes, dict[str, tuple[int, Episodes]]]:
    """(the reference's episodes, {checkpoint path: (steps, its episodes)}) of one file."""
    rows = read_episodes(path)
    ref: Episodes = {}
    candidates: dict[str, tuple[int, Episodes]] = {}
    for r in rows:
        key = (r["group"], r["scenario"])
        if r["allocator"] == reference and not r["checkpoint"]:
            ref[key] = float(r["completion_rate"])
        elif r["checkpoint"]:
            steps = int(r["steps"]) if r["steps"] else -1
            candidates.setdefault(r["checkpoint"], (steps, {}))[1][key] = float(
                r["completion_rate"]
            )
    if not ref:
        raise ValueError(f"{path}: holds no episodes of the reference {reference!r}")
    return ref, candidates


def pick(candidates: dict[str, tuple[int, Episodes]], name: str) -> tuple[str, Episodes]:
    """The one checkpoint whose steps equal ``name`` or whose path contains it."""
    found = [
        (path, episodes)
        for path, (steps, episodes) in candidates.items()
        if name == str(steps) or name in path
    ]
    if len(found) != 1:
        known = ", ".join(f"{p} ({s})" for p, (s, _) in sorted(candidates.items())) or "none"
        raise ValueError(f"{len(found)} checkpoints match {name!r}; the file holds: {known}")
    return found[0]


def _group_order(group: str) -> tuple[bool, str, tuple[int, ...], str]:
    """The paper's groups first, then by suite and size (``50x6`` before ``100x12``)."""
    suite, _, size = group.rpartition("/")
    numbers = tuple(int(n) for n in size.split("x") if n.isdigit())
    return (suite != "paper", suite, numbers, size)


def _cell(values: np.ndarray) -> str:
    return f"{100 * values.mean():.2f}"


def rows(ref: Episodes, old: Episodes, new: Episodes) -> list[list[str]]:
    """One table row per group, then the paper, suites and all summaries."""
    keys = sorted(set(ref) & set(old) & set(new))
    if not keys:
        raise ValueError("the two checkpoints and the reference share no scenario")
    groups = sorted({g for g, _ in keys}, key=_group_order)
    selections = [(g, [k for k in keys if k[0] == g]) for g in groups]
    paper = [k for k in keys if k[0].startswith("paper/")]
    suites = [k for k in keys if not k[0].startswith("paper/")]
    if paper and suites:  # the two kinds apart only where the file holds both
        selections += [("**paper**", paper), ("**suites**", suites)]
    selections.append(("**all**", keys))
    out = []
    for label, chosen in selections:
        r = np.array([ref[k] for k in chosen])
        a = np.array([old[k] for k in chosen])
        b = np.array([new[k] for k in chosen])
        to_ref = paired_tests(100 * b, 100 * r)
        to_old = paired_tests(100 * b, 100 * a)
        out.append(
            [
                label,
                str(len(chosen)),
                _cell(r),
                _cell(a),
                _cell(b),
                f"{to_ref['mean_diff']:+.2f}",
                f"{to_ref['t_pvalue']:.2g}",
                f"{to_old['mean_diff']:+.2f}",
                f"{to_old['t_pvalue']:.2g}",
                f"{to_old['w_pvalue']:.2g}",
            ]
        )
    return out


def table(body: list[list[str]], reference: str) -> str:
    head = [
        "group",
        "scenarios",
        reference,
        "old",
        "new",
        f"new - {reference}",
        "p (t)",
        "new - old",
        "p (t)",
        "p (W)",
    ]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "--:|" * (len(head) - 1)]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="a validation.csv")
    parser.add_argument("--candidate", required=True, help="the new checkpoint: steps or path text")
    parser.add_argument("--against", required=True, help="the old checkpoint: steps or path text")
    parser.add_argument("--reference", default="bigmrta", help="the paired allocator (bigmrta)")
    args = parser.parse_args(argv)
    try:
        ref, candidates = read(args.file, args.reference)
        new_path, new = pick(candidates, args.candidate)
        old_path, old = pick(candidates, args.against)
        if new_path == old_path:
            raise ValueError(f"--candidate and --against both name {new_path}")
        body = rows(ref, old, new)
    except (OSError, ValueError) as exc:
        print(f"validation_pair: {exc}", file=sys.stderr)
        return 2
    print(f"new: {new_path}\nold: {old_path}")
    print(table(body, args.reference))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
