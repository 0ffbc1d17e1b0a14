"""Flight recorder: one row per control tick (docs/interfaces.md 3.1), journaled while flying, ``flight.parquet`` at the end.

``FlightRecorder(with_truth, journal=FOLDER, metadata=META)`` writes the crash-safe journal of ``app.recording.journal``
into ``FOLDER`` while the loop flies; without ``journal`` it keeps the flushed batches in memory (tests, quick
studies). Either way ``save(path, metadata)`` writes the log.

Events: ``event(t, kind, details)`` records anything the loop or the operator does (``disturbance``,
``failsafe``, operator actions ...). The recorder adds two kinds itself, so the loops need not:
``gain_change`` (details ``{"changed": {name: [old, new]}}``) whenever the ``Gains`` passed to ``append``
differs from the previous tick's, and ``mode_change`` (details ``{"from": old, "to": new}``) whenever ``mode``
does. In ``flight.parquet`` the events are the ``events`` list of the ``swingfree`` metadata object, each
``{"t": s, "kind": str, "details": {...}}``.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from app.recording.journal import FLUSH_INTERVAL, JournalWriter, iter_batches, log_schema, remove_journal
from app.recording.log_writer import WrittenLog, write_parquet
from core.controllers.base import ControlOutput, Measurement
from core.log_schema import GAIN_COLUMNS, LEG_COLUMN, METADATA_KEY, NUMERIC_COLUMNS
from core.params import GAIN_NAMES, Gains, as_dict


def jsonable(value: Any) -> Any:
    """``value`` with NaN and infinities replaced by None and tuples by lists, so it is strict JSON."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return jsonable(value.item())
    if value is None or isinstance(value, bool | int | str):
        return value
    return str(value)


class FlightRecorder:
    """Collects control ticks and flushes them as Arrow record batches at least every ``flush_interval`` s.

    Appending is cheap (a tuple per tick, about 1 us); gains are flattened only when the ``Gains`` value
    changes. A flush happens when the flight time ``t`` or the wall clock has moved ``flush_interval`` s
    since the last one, so a crash loses at most that much of the flight.
    """

    def __init__(
        self,
        with_truth: bool,
        journal: Path | None = None,
        metadata: Mapping[str, Any] | None = None,
        flush_interval: float = FLUSH_INTERVAL,
    ) -> None:
        self.with_truth = with_truth
        self.metadata: dict[str, Any] = dict(metadata or {})
        self.schema = log_schema(with_truth)
        self.flush_interval = float(flush_interval)
        self.events: list[dict[str, Any]] = []
        self.folder = journal
        self._journal = (
            JournalWriter(journal, log_schema(with_truth, jsonable(self.metadata)))
            if journal is not None
            else None
        )
        self._batches: list[pa.RecordBatch] = []
        self._rows: list[tuple[float, ...]] = []
        self._modes: list[str] = []
        self._n_flushed = 0
        self._gains: Gains | None = None
        self._gain_values: tuple[float, ...] = ()
        self._mode: str | None = None
        self._next_flush_t = -math.inf
        self._next_flush_wall = time.monotonic() + self.flush_interval
        self._closed = False
        self._saved: Path | None = None
        self.t_last = math.nan

    def __len__(self) -> int:
        return self._n_flushed + len(self._rows)

    def append(
        self,
        t: float,
        meas: Measurement,
        target: Sequence[float],
        out: ControlOutput,
        mode: str,
        gains: Gains,
        truth: Measurement | None = None,
        true_m_p: float = math.nan,
        cable: tuple[float, bool] = (math.nan, False),
        leg: int = 0,
    ) -> None:
        """Record one tick: time in s, the measurement the controller used, its output and the gains in force.

        With the truth, also ``cable``: the tension (N) and whether the cable is slack (``core.cable``);
        ``leg``: the mission's leg the tick flies (1-based; 0: none).
        """
        if gains is not self._gains:
            self._gains_changed(t, gains)
        if mode != self._mode:
            self._mode_changed(t, mode)
        est = out.estimates
        row = (
            t,
            *meas.q,
            *meas.dq,
            *target,
            *out.force,
            est.m_p_hat,
            est.c_x_hat,
            est.c_y_hat,
            est.c_z_hat,
            *self._gain_values,
        )
        if self.with_truth:
            tr = truth if truth is not None else meas
            row = (*row, *tr.q, *tr.dq, true_m_p, cable[0], 1.0 if cable[1] else 0.0)
        self._rows.append((*row, float(leg)))
        self._modes.append(mode)
        self.t_last = t
        if t >= self._next_flush_t:
            if self._next_flush_t == -math.inf:
                self._next_flush_t = t + self.flush_interval
            else:
                self.flush()
        elif time.monotonic() >= self._next_flush_wall:
            self.flush()

    def _gains_changed(self, t: float, gains: Gains) -> None:
        values = tuple(as_dict(gains).values())
        if self._gains is not None and values != self._gain_values:
            changed = {
                name: [old, new]
                for name, old, new in zip(GAIN_NAMES, self._gain_values, values, strict=True)
                if old != new
            }
            self.event(t, "gain_change", {"changed": changed})
        self._gains = gains
        self._gain_values = values

    def _mode_changed(self, t: float, mode: str) -> None:
        if self._mode is not None:
            self.event(t, "mode_change", {"from": self._mode, "to": mode})
        self._mode = mode

    def event(self, t: float, kind: str, details: Mapping[str, Any] | None = None) -> None:
        """Record an event (disturbance, gain change, mode change, operator action) at ``t`` s."""
        record = {"t": float(t), "kind": str(kind), "details": jsonable(dict(details or {}))}
        self.events.append(record)
        if self._journal is not None and not self._closed:
            self._journal.event(record)

    def flush(self) -> None:
        """Turn the pending ticks into one record batch and hand it to the journal (or keep it in memory)."""
        now = time.monotonic()
        self._next_flush_wall = now + self.flush_interval
        if not self._rows:
            return
        self._next_flush_t = self.t_last + self.flush_interval
        n = len(self._rows)
        data = np.array(self._rows, dtype=np.float64)
        cols = np.ascontiguousarray(data.T)
        n_num = len(NUMERIC_COLUMNS)
        arrays: list[pa.Array] = [pa.array(cols[i]) for i in range(n_num)]
        arrays.append(pa.array(self._modes, type=pa.string()))
        for i in range(n_num, cols.shape[0]):
            kind = self.schema.field(i + 1).type
            if kind == pa.bool_():
                arrays.append(pa.array(cols[i] != 0.0))
            elif kind == pa.int16():
                arrays.append(pa.array(cols[i].astype(np.int16)))
            else:
                arrays.append(pa.array(cols[i]))
        batch = pa.RecordBatch.from_arrays(arrays, schema=self.schema)
        if self._journal is not None and not self._closed:
            self._journal.write(batch)
        else:
            self._batches.append(batch)
        self._n_flushed += n
        self._rows = []
        self._modes = []

    def batches(self) -> list[pa.RecordBatch]:
        """Every recorded tick as record batches (flushing first)."""
        self.flush()
        if self._saved is not None:
            return pq.read_table(self._saved, schema=self.schema).to_batches()
        if self._journal is not None:
            return list(iter_batches(self._journal.folder))
        return list(self._batches)

    def table(self) -> pa.Table:
        """The recorded ticks as an Arrow table with the columns of docs/interfaces.md 3.1."""
        return pa.Table.from_batches(self.batches(), schema=self.schema)

    def frame(self) -> pd.DataFrame:
        """The recorded ticks as a DataFrame with the columns of docs/interfaces.md 3.1."""
        return self.table().to_pandas()

    def abort(self) -> None:
        """The flight stopped abnormally: flush, close the journal and release it for ``recover``."""
        if self._closed:
            return
        self.flush()
        self._closed = True
        if self._journal is not None:
            self._journal.release()

    def save(self, path: Path, metadata: Mapping[str, Any] | None = None) -> WrittenLog:
        """Write every tick to ``path`` (``flight.parquet``) and remove the journal; ``LogError`` if empty.

        ``metadata`` (default: the one given at start) becomes the ``swingfree`` metadata object, with
        ``events``, ``recovered: false``, ``rows`` and ``t_end`` added.
        """
        self.flush()
        meta = jsonable(dict(self.metadata if metadata is None else metadata))
        if self._journal is not None and not self._closed:
            self._journal.close()
            source = self._journal.folder
            written = write_parquet(
                path, lambda: iter_batches(source), self.schema, meta, self.events, recovered=False
            )
            remove_journal(source)
            self._journal.release()
            self._closed = True
            self._journal = None
            self._saved = path
            return written
        return write_parquet(path, lambda: self._batches, self.schema, meta, self.events, recovered=False)


def save_columns(
    path: Path,
    columns: Mapping[str, np.ndarray],
    mode: str | Sequence[str],
    metadata: Mapping[str, Any],
    events: list[dict[str, Any]],
    with_truth: bool = True,
) -> WrittenLog:
    """Write a whole flight given as arrays (``columns[name]`` for every numeric and, ``with_truth``, every
    ``true_*`` column; ``mode`` the mode of every tick, or one per tick) as ``flight.parquet`` at ``path``: the same schema,
    metadata (``events``, ``recovered: false``, ``rows``, ``t_end``) and row groups as ``FlightRecorder.save``,
    without a journal (for flights computed in one go, e.g. by the compiled engine)."""
    batch = columns_batch(columns, mode, with_truth)
    meta = jsonable(dict(metadata))
    return write_parquet(path, lambda: [batch], batch.schema, meta, jsonable(events), recovered=False)


def columns_batch(
    columns: Mapping[str, np.ndarray], mode: str | Sequence[str], with_truth: bool = True
) -> pa.RecordBatch:
    """The ticks given as arrays (as ``save_columns`` takes them) as one record batch of the log's schema."""
    schema = log_schema(with_truth)
    n = len(columns["t"])
    arrays: list[pa.Array] = []
    for name in schema.names:
        if name == "mode":
            modes = [mode] * n if isinstance(mode, str) else list(mode)
            arrays.append(pa.array(modes, type=pa.string()))
        elif name == LEG_COLUMN:
            arrays.append(pa.array(np.asarray(columns.get(name, np.zeros(n)), dtype=np.int16)))
        elif schema.field(name).type == pa.bool_():
            arrays.append(pa.array(np.asarray(columns[name], dtype=bool)))
        else:
            arrays.append(pa.array(np.ascontiguousarray(columns[name], dtype=np.float64)))
    return pa.RecordBatch.from_arrays(arrays, schema=schema)


def write_log(path: Path, df: pd.DataFrame, metadata: dict[str, Any], events: list[dict[str, Any]]) -> None:
    """Write a DataFrame ``df`` as Parquet with the ``swingfree`` metadata object (events embedded in it)."""
    meta = jsonable(dict(metadata))
    meta["events"] = jsonable(events)
    table = pa.Table.from_pandas(df, preserve_index=False)
    existing = table.schema.metadata or {}
    table = table.replace_schema_metadata({**existing, METADATA_KEY.encode(): json.dumps(meta).encode()})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)


__all__ = ["GAIN_COLUMNS", "FlightRecorder", "columns_batch", "jsonable", "save_columns", "write_log"]
