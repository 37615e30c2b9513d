"""mrta.progress: a tqdm bar on a terminal, plain periodic lines (no carriage returns) elsewhere."""

from __future__ import annotations

import io
import re
from pathlib import Path

from tqdm import tqdm

from mrta import progress as progress_module
from mrta.progress import HEARTBEAT_S, MIN_INTERVAL_S, PlainProgress, progress


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_log_gets_plain_lines_at_each_tenth():
    out, clock = io.StringIO(), Clock()
    bar = PlainProgress(total=1000, desc="benchmark", unit="episode", file=out, clock=clock)
    for _ in range(1000):
        clock.now += 0.5  # 50 s per tenth: each tenth is due, no heartbeat in between
        bar.update(1)
    bar.close()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert len(lines) == 10
    for k, line in enumerate(lines, start=1):
        assert line.startswith(f"benchmark: {100 * k}/1000 episode ({10 * k}%), 2 episode/s")
    assert lines[0].endswith(", 8 min left") and lines[-1].endswith("(100%), 2 episode/s, 8 min")


def test_no_more_than_one_line_per_interval_and_always_a_last_one():
    out, clock = io.StringIO(), Clock()
    bar = PlainProgress(total=100, desc="fast", file=out, clock=clock)
    for _ in range(100):
        clock.now += 0.9 * MIN_INTERVAL_S / 100  # the whole job inside one interval
        bar.update(1)
    assert out.getvalue() == ""
    bar.close()
    bar.close()  # idempotent
    assert out.getvalue().splitlines() == [out.getvalue().strip()]
    assert out.getvalue().startswith("fast: 100/100 it (100%)")


def test_a_heartbeat_when_the_tenths_are_slow_or_the_total_unknown():
    out, clock = io.StringIO(), Clock()
    bar = PlainProgress(desc="train", unit="step", file=out, clock=clock)
    for _ in range(3):
        clock.now += HEARTBEAT_S
        bar.update(7)
    bar.set_postfix_str("updating")
    clock.now += HEARTBEAT_S
    bar.refresh()  # nothing new done: no line
    bar.update(1)
    assert [re.sub(r",.*", "", x) for x in out.getvalue().splitlines()] == [
        "train: 7 step",
        "train: 14 step",
        "train: 21 step",
        "train: 22 step",
    ]
    assert out.getvalue().splitlines()[-1].endswith(", updating")


def test_resumed_counts_and_iteration():
    out, clock = io.StringIO(), Clock()
    items = list(range(5))
    bar = PlainProgress(items, initial=0, desc="states", file=out, clock=clock)
    assert bar.total == 5
    assert list(bar) == items
    assert out.getvalue().startswith("states: 5/5 it (100%)")
    out = io.StringIO()
    resumed = PlainProgress(total=10, initial=8, file=out, clock=clock)
    resumed.close()
    assert out.getvalue() == ""  # nothing moved


def test_progress_picks_the_bar_on_a_terminal_only():
    terminal, log = Terminal(), io.StringIO()
    bar = progress(total=3, desc="x", file=terminal)
    assert isinstance(bar, tqdm)
    bar.update(3)
    bar.close()
    assert "\r" in terminal.getvalue()
    plain = progress(range(3), desc="x", file=log)
    assert isinstance(plain, PlainProgress) and list(plain) == [0, 1, 2]
    assert "\r" not in log.getvalue() and log.getvalue().startswith("x: 3/3 it (100%)")
    quiet = io.StringIO()
    for stream in (quiet, Terminal()):
        silent = progress(range(4), file=stream, disable=True)
        assert list(silent) == [0, 1, 2, 3]
        assert stream.getvalue() == ""


def test_every_progress_bar_goes_through_mrta_progress():
    package = Path(progress_module.__file__).parent
    offenders = [
        str(path.relative_to(package.parent))
        for path in package.rglob("*.py")
        if path.name != "progress.py"
        and re.search(r"^\s*(from|import) tqdm", path.read_text(), re.M)
    ]
    assert offenders == []
