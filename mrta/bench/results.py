"""``results.csv``: one row per scenario x allocator, written atomically, read back for --resume.

The file is always whole: every save writes the sorted rows done so far to a temporary file and
renames it into place (:func:`mrta.files.atomic_write`), so an interrupted or killed benchmark
leaves the rows it had saved and nothing half-written.

Columns (:data:`mrta.bench.runner.CSV_COLUMNS`): ``size`` (``"<N_T>x<N_R>"``), ``n_tasks``,
``n_robots``, ``scenario`` (file stem), ``allocator``, ``completion_rate`` (0..1),
``decisions`` (trace records), ``decision_time_total_s`` and ``decision_time_mean_s`` (seconds
spent in the allocator over the episode, and per call), ``policy_calls`` (decisions the
allocator was asked: a robot whose only option is the depot is not asked), ``episode_seed``,
``status`` (``ok``, or ``timeout`` for an episode stopped by ``--episode-timeout``: its measured
columns are empty) and ``plugins`` (the kind, name, package and version of every part that
played, e.g. ``incentive bigmrta: mrta 0.1.0; matcher hungarian: mrta 0.1.0``).

A file written before the last two columns existed (:data:`LEGACY_COLUMNS`) reads back with
status ``ok`` and empty ``plugins``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from mrta.bench.runner import CSV_COLUMNS, MEASURED_COLUMNS, STATUSES
from mrta.files import atomic_write, read_bytes

_INT_COLUMNS = ("n_tasks", "n_robots", "decisions", "policy_calls", "episode_seed")
_FLOAT_COLUMNS = ("completion_rate", "decision_time_total_s", "decision_time_mean_s")
#: The header of files written before ``status`` and ``plugins`` were recorded.
LEGACY_COLUMNS = CSV_COLUMNS[: CSV_COLUMNS.index("status")]


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    return repr(value) if isinstance(value, float) else value


def format_rows(rows: Iterable[dict[str, Any]]) -> str:
    """The CSV text of ``rows`` (floats written with ``repr``: they read back exactly; None
    as an empty cell)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in rows:
        writer.writerow([_cell(row[c]) for c in CSV_COLUMNS])
    return buffer.getvalue()


def write_rows(path: str | os.PathLike[str], rows: Iterable[dict[str, Any]]) -> Path:
    """Write ``rows`` (already in their final order) to ``path`` atomically."""
    text = format_rows(rows)
    return atomic_write(path, lambda f: f.write(text))


def read_rows(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Read a ``results.csv``; a wrong header or a bad value is a ValueError naming the line.

    Measured columns are None in a row whose status is not ``ok``.
    """
    path = Path(path)
    try:
        text = read_bytes(path).decode("utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: is not UTF-8 text, not a results.csv") from None
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    columns = tuple(header) if header is not None else ()
    if columns not in (CSV_COLUMNS, LEGACY_COLUMNS):
        raise ValueError(
            f"{path}: header {header!r} is not the results.csv header {','.join(CSV_COLUMNS)}"
        )
    rows = []
    for line, values in enumerate(reader, start=2):
        if not values:
            continue
        if len(values) != len(columns):
            raise ValueError(f"{path}, line {line}: {len(values)} values, expected {len(columns)}")
        row: dict[str, Any] = dict(zip(columns, values, strict=True))
        row.setdefault("status", "ok")
        row.setdefault("plugins", "")
        if row["status"] not in STATUSES:
            raise ValueError(
                f"{path}, line {line}: status {row['status']!r} is not one of {', '.join(STATUSES)}"
            )
        for column in _INT_COLUMNS + _FLOAT_COLUMNS:
            if row["status"] != "ok" and column in MEASURED_COLUMNS and row[column] == "":
                row[column] = None
                continue
            try:
                number = float(row[column])
                if not math.isfinite(number):
                    raise ValueError
                row[column] = int(row[column]) if column in _INT_COLUMNS else number
            except ValueError:
                raise ValueError(
                    f"{path}, line {line}: {column} {row[column]!r} is not a finite number"
                ) from None
        rows.append({c: row[c] for c in CSV_COLUMNS})
    return rows
