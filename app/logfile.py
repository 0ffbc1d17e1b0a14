"""Reading ``flight.parquet`` logs back, with a one-line ``LogError`` for anything that is not a valid log."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from app.errors import LogError
from core.log_schema import METADATA_KEY, REQUIRED_COLUMNS


@dataclass(frozen=True)
class FlightLog:
    """A flight log: the per-tick table and the ``swingfree`` metadata object."""

    path: Path
    frame: pd.DataFrame
    metadata: dict[str, Any]


def resolve_log_path(path: str | Path) -> Path:
    """A log path, or a flight folder holding ``flight.parquet``."""
    p = Path(path)
    if p.is_dir():
        p = p / "flight.parquet"
    if not p.exists():
        raise LogError(f"{p}: no such file")
    return p


def read_log(path: str | Path) -> FlightLog:
    """Read and check a log; ``LogError`` if it is truncated, corrupt, foreign or missing columns."""
    p = resolve_log_path(path)
    try:
        table = pq.read_table(p)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise LogError(
            f"{p}: not a readable Parquet file ({type(exc).__name__}: {str(exc).splitlines()[0]})"
        ) from None
    raw_meta = (table.schema.metadata or {}).get(METADATA_KEY.encode())
    if raw_meta is None:
        raise LogError(f"{p}: not a swingfree flight log (no '{METADATA_KEY}' metadata)")
    try:
        meta = json.loads(raw_meta)
    except json.JSONDecodeError:
        raise LogError(f"{p}: the '{METADATA_KEY}' metadata is not valid JSON") from None
    if not isinstance(meta, dict):
        raise LogError(f"{p}: the '{METADATA_KEY}' metadata is not a JSON object")
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        shown = ", ".join(missing[:6]) + (f" and {len(missing) - 6} more" if len(missing) > 6 else "")
        raise LogError(f"{p}: missing columns {shown}")
    frame = table.to_pandas()
    if len(frame) == 0:
        raise LogError(f"{p}: the flight is empty (no control ticks recorded)")
    return FlightLog(path=p, frame=frame, metadata=meta)
