"""Reading ``flight.parquet`` logs back, with a one-line ``LogError`` for anything that is not a valid log."""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from app.errors import LogError
from core.log_schema import METADATA_KEY, NUMERIC_COLUMNS, REQUIRED_COLUMNS, TRUE_COLUMNS
from core.metrics import SETTLE_MARGIN


@dataclass(frozen=True)
class FlightLog:
    """A flight log: the per-tick table and the ``swingfree`` metadata object. ``stride``: the table holds
    every ``stride``-th tick of the log and its last (``read_log_decimated``); 1: every tick."""

    path: Path
    frame: pd.DataFrame
    metadata: dict[str, Any]
    stride: int = 1

    @property
    def rows(self) -> int:
        """Ticks in the log (more than in ``frame`` when it is decimated)."""
        rows = self.metadata.get("rows")
        if self.stride > 1 and isinstance(rows, int) and not isinstance(rows, bool):
            return rows
        return len(self.frame)

    @property
    def measured(self) -> pd.DataFrame:
        """The ticks the whole-flight metrics count: before the metadata's ``metrics_until`` (s) where a live
        flight ended with the station's own landing (``[live] on_end = land``), else every tick."""
        until = metrics_until(self.metadata)
        return self.frame if until is None else self.frame.loc[self.frame["t"] < until]


def metrics_until(metadata: Mapping[str, Any]) -> float | None:
    """The log metadata's ``metrics_until`` (s): the whole-flight metrics count the ticks before it (a live
    flight that ended with the station's own landing); None when it is absent or not a number."""
    until = metadata.get("metrics_until")
    if isinstance(until, int | float) and not isinstance(until, bool) and until == until:
        return float(until)
    return None


def resolve_log_path(path: str | Path) -> Path:
    """A log path, or a flight folder holding ``flight.parquet``."""
    p = Path(path)
    if p.is_dir():
        if not (p / "flight.parquet").exists() and (p / "journal.arrows").exists():
            raise LogError(
                f"{p}: the flight is still being recorded or was interrupted (try 'swingfree recover {p}')"
            )
        p = p / "flight.parquet"
    if not p.exists():
        raise LogError(f"{p}: no such file")
    return p


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _parse_metadata(p: Path, schema: pa.Schema) -> dict[str, Any]:
    raw = (schema.metadata or {}).get(METADATA_KEY.encode())
    if raw is None:
        raise LogError(f"{p}: not a swingfree flight log (no '{METADATA_KEY}' metadata)")
    try:
        meta = json.loads(raw)
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise LogError(f"{p}: the '{METADATA_KEY}' metadata is not valid JSON") from None
    if not isinstance(meta, dict):
        raise LogError(f"{p}: the '{METADATA_KEY}' metadata is not a JSON object")
    return meta


def _read_schema(p: Path) -> pa.Schema:
    try:
        return pq.read_schema(p)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogError(
            f"{p}: not a readable Parquet file ({type(exc).__name__}: {_first_line(exc)})"
        ) from None


def read_metadata(path: str | Path) -> dict[str, Any]:
    """Only the ``swingfree`` metadata object of a log (reads the Parquet footer, not the data)."""
    p = resolve_log_path(path)
    return _parse_metadata(p, _read_schema(p))


def read_log(path: str | Path, columns: Sequence[str] | None = None) -> FlightLog:
    """Read and check a log; ``LogError`` if it is truncated, corrupt, foreign or missing columns.

    ``columns`` reads only those columns (every required column is still checked in the file's schema).
    """
    p = resolve_log_path(path)
    schema = _read_schema(p)
    meta = _checked_metadata(p, schema)
    wanted = None if columns is None else [c for c in dict.fromkeys(columns) if c in schema.names]
    try:
        table = pq.read_table(p, columns=wanted)
        frame = table.to_pandas()
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogError(
            f"{p}: not a readable Parquet file ({type(exc).__name__}: {_first_line(exc)})"
        ) from None
    if len(frame) == 0:
        raise LogError(f"{p}: the flight is empty (no control ticks recorded)")
    return FlightLog(path=p, frame=frame, metadata=meta)


def _checked_metadata(p: Path, schema: pa.Schema) -> dict[str, Any]:
    meta = _parse_metadata(p, schema)
    missing = [c for c in REQUIRED_COLUMNS if c not in schema.names]
    if missing:
        shown = ", ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
        raise LogError(f"{p}: missing columns {shown}")
    for name in (*NUMERIC_COLUMNS, *TRUE_COLUMNS):
        if name in schema.names:
            kind = schema.field(name).type
            if not (pa.types.is_floating(kind) or pa.types.is_integer(kind)):
                raise LogError(f"{p}: column {name} holds {kind}, not numbers")
    return meta


def iter_row_groups(path: str | Path, columns: Sequence[str]) -> Iterator[dict[str, np.ndarray]]:
    """The ``columns`` of a log that it has, a row group at a time (arrays; bounded memory for a log of any
    length); ``LogError`` if it is unreadable."""
    p = resolve_log_path(path)
    try:
        file = pq.ParquetFile(p)
        wanted = [c for c in dict.fromkeys(columns) if c in file.schema_arrow.names]
        for g in range(file.num_row_groups):
            group = file.read_row_group(g, columns=wanted)
            yield {name: group.column(name).to_numpy() for name in wanted}
            del group
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogError(
            f"{p}: not a readable Parquet file ({type(exc).__name__}: {_first_line(exc)})"
        ) from None
    finally:
        pa.default_memory_pool().release_unused()


def read_log_decimated(path: str | Path, max_rows: int, skip: Sequence[str] = ()) -> FlightLog:
    """``read_log`` of at most ``max_rows`` ticks: every k-th tick from the first, and the last one, read a
    row group at a time, so that a log of any length is read in bounded memory (the report's copy of a long
    flight); the columns ``skip`` are not read. A log of at most ``max_rows`` ticks is read whole."""
    p = resolve_log_path(path)
    try:
        file = pq.ParquetFile(p)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogError(
            f"{p}: not a readable Parquet file ({type(exc).__name__}: {_first_line(exc)})"
        ) from None
    n = file.metadata.num_rows
    wanted = [c for c in file.schema_arrow.names if c not in skip]
    if n <= max_rows:
        return read_log(p, wanted)
    meta = _checked_metadata(p, file.schema_arrow)
    stride = -(-n // max(1, max_rows - 1))
    parts: list[pa.Table] = []
    offset = 0
    try:
        for g in range(file.num_row_groups):  # a row group at a time (iter_batches reads ahead unbounded)
            group = file.read_row_group(g, columns=wanted)
            rows = group.num_rows
            picks = list(range((-offset) % stride, rows, stride))
            if offset + rows == n and (n - 1) % stride:  # the last tick, where the flight ended
                picks.append(rows - 1)
            parts.append(group.take(pa.array(picks, type=pa.int64())))
            offset += rows
            del group
        frame = pa.concat_tables(parts).to_pandas()
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogError(
            f"{p}: not a readable Parquet file ({type(exc).__name__}: {_first_line(exc)})"
        ) from None
    finally:
        pa.default_memory_pool().release_unused()  # the decoded row groups' memory back to the system
    return FlightLog(path=p, frame=frame, metadata=meta, stride=stride)


def require_settling_window(log: FlightLog, t0: float | None = None) -> float:
    """The metrics start ``t0`` (s) of ``log``, checked: ``LogError`` if too little flight follows it to settle.

    An axis needs ``SETTLE_MARGIN`` (1 s) of record after it enters its band (docs/interfaces.md 3.2), so a record
    shorter than that after ``t0`` can settle on no axis.
    """
    start = float(log.metadata.get("t0", 0.0) or 0.0) if t0 is None else float(t0)
    t = log.frame["t"].to_numpy(dtype=float)
    after = t[t >= start]
    span = float(after[-1] - after[0]) if after.size else 0.0
    if after.size == 0 or span < SETTLE_MARGIN:
        raise LogError(
            f"{log.path}: flight too short to settle: {span:.3g} s recorded from t0={start:g} s "
            f"(the record ends at {t[-1]:.3g} s; at least {SETTLE_MARGIN:g} s needed)"
        )
    return start
