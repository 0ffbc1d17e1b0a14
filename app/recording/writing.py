"""Writing a finished flight into its folder: ``flight.parquet``, then ``metrics.json`` and ``report.html``.

Every flight takes this path (``fly``, the dashboard's sessions and stations, live and MAVLink flights), so
it lives here and not in a command: commands import the app's modules, never the other way round.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from app.recording.flight_result import FlightResult
from app.recording.library import finish_flight


def write_flight(folder: Path, result: FlightResult, controller: str, report: bool = True) -> dict[str, Any]:
    """Write ``flight.parquet``, ``metrics.json`` and ``report.html`` into ``folder``; returns the metrics.

    ``MetricsError`` (after the log is written) when no sample follows ``t0``; see ``finish_flight``.

    The metadata is ``result.metadata``, except that the start time is the recorder's (when the first tick
    was journaled), so ``t`` and ``started_at`` agree.
    """
    metadata = dict(result.metadata)
    started = result.recorder.metadata.get("started_at")
    if started:
        metadata["started_at"] = started
    metadata["controller"] = controller
    folder.mkdir(parents=True, exist_ok=True)
    result.recorder.save(folder / "flight.parquet", metadata)
    return finish_flight(folder, metadata, report=report)
