"""A compiled flight of any length, its log written as it flies: ``flight.parquet`` chunk by chunk.

``write_compiled_flight`` flies ``core.compiled_flight.CompiledFlight`` a chunk of ``CHUNK_TICKS`` ticks at
a time and hands each chunk to the log writer (``app.recording.log_writer``) before it flies the next, so a
flight of hours needs the memory of one chunk: the log has the columns, types, metadata and row groups of
the one that ``app.sim.headless.fly_engine``'s arrays give, its events (the disturbance, the mode changes)
gathered on the way, and the metrics are the kernel's one-pass accumulators (``metrics.json``), not a
second read of the log.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from app.recording.flight_result import flight_metadata
from app.recording.journal import log_schema
from app.recording.library import finish_flight
from app.recording.log_writer import ROW_GROUP_ROWS, LogWriter, WrittenLog
from app.recording.recorder import columns_batch, jsonable
from app.sim.headless import EngineEvents, log_columns
from core.compiled_flight import CompiledFlight
from core.engine import FlightSpec, Supervision
from core.flight_arrays import FlightArrays
from core.metrics import THRESHOLDS
from core.scenarios import Scenario, validate

#: Ticks per chunk: half a row group of the log (65.5 s at 1 kHz; the writer joins two into one): the
#: memory of a flight of any length.
CHUNK_TICKS = ROW_GROUP_ROWS // 2

#: Whether the flight so far may go on into this log (False: abandon it, nothing written).
Accept = Callable[[FlightArrays, CompiledFlight], bool]
#: The log's metadata and events, finished once the flight has ended: given its rows and first ``q``.
Finish = Callable[[dict[str, Any], list[dict[str, Any]], int, tuple[float, ...]], None]


@dataclass(frozen=True)
class WrittenFlight:
    """A compiled flight written into its folder: the log and the metrics of ``metrics.json``."""

    log: WrittenLog
    metadata: dict[str, Any]
    metrics: dict[str, Any]


def write_compiled_flight(
    folder: Path,
    sc: Scenario,
    controller: str,
    *,
    started_at: str | None = None,
    seed: int = 0,
    supervision: Supervision | None = None,
    station: bool = False,
    report: bool = True,
    accept: Accept | None = None,
    finish: Finish | None = None,
    chunk_ticks: int = CHUNK_TICKS,
) -> WrittenFlight | None:
    """Fly ``sc`` with ``controller`` in compiled code (as ``app.sim.headless.fly_engine`` with the same
    arguments) and write ``flight.parquet``, ``metrics.json`` and (``report``) ``report.html`` into
    ``folder``, chunk by chunk. ``accept(ticks, flight)``, asked of every chunk: False abandons the flight
    (nothing is written; returns None). ``finish(metadata, events, rows, q0)`` may complete the log's
    metadata and events in place once the flight has ended (``q0``: the first tick's ``q``, m and rad).
    ``MetricsError`` (after the log is written) when no tick follows ``t0``. A mission's log is
    ``fly_engine``'s alone (its legs' metrics are read from the log)."""
    validate(sc)
    if sc.mission is not None:
        raise ValueError("a mission's log is written from its whole record (fly_engine)")
    used = supervision if supervision is not None else Supervision()
    flight = CompiledFlight(FlightSpec(sc, controller, seed, used, station), chunk_ticks)
    folder.mkdir(parents=True, exist_ok=True)
    writer = LogWriter(folder / "flight.parquet", log_schema(True))
    events = EngineEvents(sc)
    try:
        flown = _fly_into(writer, flight, events, accept, sc.plant.m_p)
    except BaseException:
        writer.abort()
        raise
    if flown is None:
        writer.abort()
        return None
    metadata = flight_metadata(sc, controller, "sim", started_at, seed)
    found = events.events()
    if finish is not None and flown:
        finish(metadata, found, writer.rows, flown)
    written = writer.close(jsonable(metadata), jsonable(found), recovered=False)
    metrics = {**flight.metrics(THRESHOLDS), "true_m_p": sc.plant.m_p}
    del flight  # its record buffer, before the report reads the log
    pa.default_memory_pool().release_unused()  # the chunks' Arrow memory back to the system
    return WrittenFlight(written, metadata, finish_flight(folder, metadata, report=report, metrics=metrics))


def _fly_into(
    writer: LogWriter, flight: CompiledFlight, events: EngineEvents, accept: Accept | None, true_m_p: float
) -> tuple[float, ...] | None:
    """Fly ``flight`` to its end, every chunk into ``writer`` and ``events``: the first tick's ``q`` (empty
    without ticks), or None when ``accept`` refused a chunk."""
    q0: tuple[float, ...] = ()
    for ticks in flight.chunks():
        arrays = flight.arrays(ticks)
        if accept is not None and not accept(arrays, flight):
            return None
        q0 = q0 or tuple(float(v) for v in arrays.q[0])
        events.add(arrays)
        modes = arrays.modes if arrays.modes is not None else arrays.mode
        writer.write(columns_batch(log_columns(arrays, true_m_p), modes))
    return q0
