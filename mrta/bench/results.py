"""``results.csv``: one row per scenario x allocator, written atomically, read back for --resume.

The file is always whole: every save writes the sorted rows done so far to a temporary file and
renames it into place (:func:`mrta.files.atomic_write`), so an interrupted or killed benchmark
leaves the rows it had saved and nothing half-written.

Columns (:data:`mrta.bench.runner.CSV_COLUMNS`): ``size`` (``"<N_T>x<N_R>"``), ``n_tasks``,
``n_robots``, ``scenario`` (file stem), ``allocator``, ``completion_rate`` (0..1),
``decisions`` (trace records), ``decision_time_total_s`` and ``decision_time_mean_s`` (seconds
spent in the allocator over the episode, and per call), ``policy_calls`` (decisions the
allocator was asked: a robot whose only option is the depot is not asked), ``episode_seed``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mrta.bench.runner import CSV_COLUMNS
from mrta.files import atomic_write

_INT_COLUMNS = ("n_tasks", "n_robots", "decisions", "policy_calls", "episode_seed")
_FLOAT_COLUMNS = ("completion_rate", "decision_time_total_s", "decision_time_mean_s")


def format_rows(rows: Iterable[dict[str, Any]]) -> str:
    """The CSV text of ``rows`` (floats written with ``repr``: they read back exactly)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in rows:
        writer.writerow(
            [repr(row[c]) if isinstance(row[c], float) else row[c] for c in CSV_COLUMNS]
        )
    return buffer.getvalue()


def write_rows(path: str | os.PathLike[str], rows: Iterable[dict[str, Any]]) -> Path:
    """Write ``rows`` (already in their final order) to ``path`` atomically."""
    text = format_rows(rows)
    return atomic_write(path, lambda f: f.write(text))


def read_rows(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read a ``results.csv``; a wrong header or a bad value is a ValueError naming the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read ({exc.strerror})") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None or tuple(header) != CSV_COLUMNS:
        raise ValueError(
            f"{path}: header {header!r} is not the results.csv header {','.join(CSV_COLUMNS)}"
        )
    rows = []
    for line, values in enumerate(reader, start=2):
        if not values:
            continue
        if len(values) != len(CSV_COLUMNS):
            raise ValueError(
                f"{path}, line {line}: {len(values)} values, expected {len(CSV_COLUMNS)}"
            )
        row: dict[str, Any] = dict(zip(CSV_COLUMNS, values, strict=False))
        for column in _INT_COLUMNS + _FLOAT_COLUMNS:
            try:
                number = float(row[column])
                if not math.isfinite(number):
                    raise ValueError
                row[column] = int(row[column]) if column in _INT_COLUMNS else number
            except ValueError:
                raise ValueError(
                    f"{path}, line {line}: {column} {row[column]!r} is not a finite number"
                ) from None
        rows.append(row)
    return rows
