"""Progress reports that suit where they go: a tqdm bar on a terminal, plain lines in a log.

A tqdm bar redraws itself with carriage returns, which a log file (``mrta benchmark > log 2>&1``,
a CI job) keeps as one long line of noise. :func:`progress` gives the bar only when its stream is
a terminal; otherwise it prints plain lines such as::

    benchmark: 400/1000 episode (40%), 12.5 episode/s, 48 s left

one whenever another tenth of the work is done or :data:`HEARTBEAT_S` seconds have passed, but
never more often than every :data:`MIN_INTERVAL_S` seconds, and a last one when it closes.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterable, Iterator
from types import TracebackType
from typing import IO, Any, Generic, Protocol, TypeVar

T = TypeVar("T")
T_co = TypeVar("T_co", covariant=True)

#: Shortest time between two plain progress lines, s.
MIN_INTERVAL_S = 5.0
#: Longest time without a plain progress line while work goes on, s.
HEARTBEAT_S = 60.0
#: A plain line is due whenever this fraction more of the total is done.
STEP_FRACTION = 0.1


class Progress(Protocol[T_co]):
    """What callers use of a progress report (a tqdm bar has all of it)."""

    def __iter__(self) -> Iterator[T_co]: ...

    def update(self, n: float = 1) -> bool | None: ...

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None: ...

    def refresh(self) -> None: ...

    def close(self) -> None: ...


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


class PlainProgress(Generic[T]):
    """Periodic one-line progress reports, no carriage returns (for logs and pipes).

    Args:
        iterable: items to pass through, counting one each (None: call :meth:`update`).
        total: the count at the end (default ``len(iterable)`` where it has one).
        initial: the count already done (a resumed run).
        desc: what is being done, the start of every line.
        unit: what is counted.
        file: where the lines go (default stderr).
        disable: print nothing.
        clock: seconds (monotonic), for tests.
    """

    def __init__(
        self,
        iterable: Iterable[T] | None = None,
        *,
        total: float | None = None,
        initial: float = 0,
        desc: str = "",
        unit: str = "it",
        file: IO[str] | None = None,
        disable: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if total is None and iterable is not None and hasattr(iterable, "__len__"):
            total = len(iterable)  # type: ignore[arg-type]
        self.iterable = iterable
        self.total = total
        self.n = initial
        self.desc = desc
        self.unit = unit
        self.file = file
        self.disable = disable
        self.postfix = ""
        self._clock = clock
        self._start = self._last_time = clock()
        self._initial = initial
        self._last_n = initial
        self._closed = False

    # ---- the tqdm subset ---------------------------------------------------------------------
    def __iter__(self) -> Iterator[T]:
        if self.iterable is None:
            raise TypeError("this progress report was not given an iterable")
        try:
            for item in self.iterable:
                yield item
                self.update(1)
        finally:
            self.close()

    def update(self, n: float = 1) -> bool | None:
        """Count ``n`` more done; print a line if one is due."""
        self.n += n
        return self._maybe_print()

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        """Text appended to the lines (what is happening now)."""
        self.postfix = s
        if refresh:
            self._maybe_print()

    def refresh(self) -> None:
        """Print a line if one is due."""
        self._maybe_print()

    def close(self) -> None:
        """Print the last line (if anything moved since the previous one); idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.n != self._last_n:
            self._print()

    def __enter__(self) -> PlainProgress[T]:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ---- the lines ---------------------------------------------------------------------------
    def line(self) -> str:
        """The current report: ``benchmark: 40/100 episode (40%), 2 episode/s, 30 s left``."""
        parts = [f"{self.desc}: " if self.desc else ""]
        n = f"{self.n:g}"
        if self.total:
            parts.append(f"{n}/{self.total:g} {self.unit} ({100 * self.n / self.total:.0f}%)")
        else:
            parts.append(f"{n} {self.unit}")
        elapsed = self._clock() - self._start
        done = self.n - self._initial
        if elapsed > 0 and done > 0:
            rate = done / elapsed
            parts.append(f", {rate:.3g} {self.unit}/s")
            if self.total and self.n < self.total:
                parts.append(f", {_duration((self.total - self.n) / rate)} left")
            else:
                parts.append(f", {_duration(elapsed)}")
        if self.postfix:
            parts.append(f", {self.postfix}")
        return "".join(parts)

    def _due(self) -> bool:
        if self._closed or self.n == self._last_n:
            return False
        since = self._clock() - self._last_time
        if since < MIN_INTERVAL_S:
            return False
        if since >= HEARTBEAT_S:
            return True
        if not self.total:
            return False
        step = STEP_FRACTION * self.total
        return int(self.n // step) > int(self._last_n // step)

    def _maybe_print(self) -> bool | None:
        if self._due():
            self._print()
            return True
        return None

    def _print(self) -> None:
        self._last_n, self._last_time = self.n, self._clock()
        if self.disable:
            return
        stream = self.file if self.file is not None else sys.stderr
        print(self.line(), file=stream, flush=True)


def _is_terminal(stream: IO[str]) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


def progress(
    iterable: Iterable[T] | None = None,
    *,
    total: float | None = None,
    initial: float = 0,
    desc: str = "",
    unit: str = "it",
    disable: bool = False,
    file: IO[str] | None = None,
    **tqdm_options: Any,
) -> Progress[T]:
    """A progress report over ``iterable`` (or counted with ``update``): a tqdm bar when
    ``file`` (default stderr) is a terminal, else a :class:`PlainProgress` of plain lines.

    ``tqdm_options`` (``mininterval``, ``dynamic_ncols``, ...) go to the bar only. With
    ``disable`` nothing is printed.
    """
    stream = file if file is not None else sys.stderr
    if not disable and _is_terminal(stream):
        from tqdm import tqdm

        options = {"dynamic_ncols": True, **tqdm_options}
        bar: Progress[T] = tqdm(
            iterable, total=total, initial=initial, desc=desc, unit=unit, file=stream, **options
        )
        return bar
    return PlainProgress(
        iterable, total=total, initial=initial, desc=desc, unit=unit, file=stream, disable=disable
    )
