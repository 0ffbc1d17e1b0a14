"""The flight library: one folder per flight, ``<root>/<UTC time>_<scenario>_<controller>/``.

The root is ``--flights DIR``, else the config file's top-level ``flights`` key, else ``./flights`` (relative
paths are relative to the working directory). A finished flight folder holds ``flight.parquet``,
``metrics.json`` and ``report.html``; a flight in the air holds the journal of ``app.recording.journal``.

The command line calls ``recover_on_start`` before every command: when nothing was interrupted that costs
one directory listing. The report module (matplotlib) is imported only when a report is written.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from app.config import load_config
from app.errors import USER_ERRORS, ConfigError
from app.recording.journal import JOURNAL_FILE, LOG_FILE, JournalState, journal_state, read_header, recover
from app.recording.logfile import FlightLog, read_log, read_log_decimated, read_metadata
from app.recording.streamed_metrics import streamed_log_metrics
from core.log_schema import GAIN_COLUMNS, STATE_COLUMNS, TARGET_COLUMNS
from core.metrics import AXES, MetricsError, compute_metrics, leg_metrics

DEFAULT_ROOT = "flights"
#: The most ticks the report reads of a log: a longer one is drawn from every k-th tick (bounded memory).
REPORT_ROWS = 200_000
#: The columns the report of a long log does not read: it draws neither the rates nor the true state.
REPORT_SKIPS = (*STATE_COLUMNS[5:], *(f"true_{c}" for c in STATE_COLUMNS), "tension")


def flights_root(args: argparse.Namespace, config: Mapping[str, Any] | None = None) -> Path:
    """The library folder: ``--flights``, else the config key ``flights``, else ``./flights``."""
    if getattr(args, "flights", None):
        return Path(args.flights)
    cfg = load_config(getattr(args, "config", None)) if config is None else config
    value = cfg.get("flights")
    if value is not None and not isinstance(value, str):
        raise ConfigError(f"config key 'flights' must be a folder name, got {value!r}")
    return Path(value or DEFAULT_ROOT)


def flight_folder(root: Path, scenario: str, controller: str, now: dt.datetime | None = None) -> Path:
    """``<root>/<UTC time>_<scenario>_<controller>/``, made unique if that name is taken."""
    stamp = (now or dt.datetime.now(dt.UTC)).strftime("%Y%m%dT%H%M%SZ")
    base = root / f"{stamp}_{scenario}_{controller}"
    folder, n = base, 1
    while folder.exists():
        n += 1
        folder = base.with_name(f"{base.name}-{n}")
    return folder


def finish_flight(
    folder: Path,
    metadata: Mapping[str, Any],
    report: bool = True,
    metrics: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``metrics.json`` (and ``report.html``) for the ``flight.parquet`` in ``folder``; returns the metrics.

    The log is already safely written when this runs. ``MetricsError`` when no sample follows ``t0`` (a case-4
    flight interrupted before its disturbance): then neither file is written. A report that cannot be made
    (a flight too short to settle) is skipped with a note on stderr. A log of more than ``REPORT_ROWS`` ticks
    is not read whole: its report is drawn from a decimated copy, and its metrics are those given
    (``metrics``: of every tick already known, ``core.compiled_flight.CompiledFlight.metrics``, with
    ``true_m_p``) or else one pass over its row groups (``app.recording.streamed_metrics``), both equal to
    the log's to rounding. A shorter log's metrics are computed from it, exactly.
    """
    path = folder / "flight.parquet"
    rows = read_metadata(path).get("rows")
    long = isinstance(rows, int) and rows > REPORT_ROWS
    log: FlightLog | None = None
    if long and metrics is not None:  # the flight's own: every tick already known
        found = {k: v for k, v in metrics.items() if k != "true_m_p"}
        found["controller"] = metadata.get("controller")
        found["scenario"] = metadata.get("scenario")
        if "true_m_p" in metrics:
            found["true_m_p"] = metrics["true_m_p"]
    elif long:  # a paced or live flight of hours: its log a row group at a time
        found = streamed_log_metrics(path, metadata)
    else:
        # Without a report only the columns the metrics read (half the time of reading the whole log).
        whole = report
        wanted = (
            None
            if whole
            else ("t", *STATE_COLUMNS[:5], *TARGET_COLUMNS, "mp_hat", "true_m_p", "leg", *GAIN_COLUMNS)
        )
        log = read_log(path, columns=wanted)
        found = _log_metrics(log, metadata)
        if not whole:
            log = None
    tmp = folder / "metrics.json.tmp"
    tmp.write_text(json.dumps(found, indent=2) + "\n")
    tmp.replace(folder / "metrics.json")
    if report:
        from app.recording.report import write_report

        try:
            if log is None:
                log = read_log_decimated(path, REPORT_ROWS, REPORT_SKIPS if long else ())
            write_report([log], folder / "report.html", metrics=[found] if long else None)
        except USER_ERRORS as exc:
            print(f"swingfree: no report for {folder}: {exc}", file=sys.stderr)
    return found


def _log_metrics(log: FlightLog, metadata: Mapping[str, Any]) -> dict[str, Any]:
    """The ``metrics.json`` object of ``log`` (every tick it holds) flown as ``metadata`` says."""
    thresholds = log.metadata.get("thresholds")
    metrics = compute_metrics(
        log.measured,  # a live flight's own landing at its end is not part of the step response
        t0=float(log.metadata.get("t0", 0.0) or 0.0),
        thresholds=thresholds if isinstance(thresholds, dict) else None,
    )
    metrics["controller"] = metadata.get("controller")
    metrics["scenario"] = metadata.get("scenario")
    if "true_m_p" in log.frame:
        metrics["true_m_p"] = float(log.frame["true_m_p"].iloc[-1])
    if "leg" in log.frame and bool((log.frame["leg"] > 0).any()):
        metrics["legs"] = leg_metrics(log.frame, thresholds if isinstance(thresholds, dict) else None)
    return metrics


def recover_folder(folder: Path, report: bool = True) -> str:
    """Recover the interrupted flight in ``folder`` and write its metrics and report; a one-line summary."""
    result = recover(folder)
    if result.action == "empty":
        return f"{folder}: the interrupted flight recorded no control tick; its empty journal was removed"
    if result.action == "finished":
        return f"{folder}: the flight had finished; its leftover journal was removed"
    line = (
        f"{folder}: recovered {result.rows} control ticks up to t = {result.t_end:.3f} s "
        "into flight.parquet (marked recovered)"
    )
    try:
        finish_flight(folder, read_metadata(folder / "flight.parquet"), report=report)
    except MetricsError as exc:
        line += f"; no metrics or report: {exc}"
    return line


def recover_on_start(args: argparse.Namespace) -> list[str]:
    """Recover every interrupted flight in the library before a command runs; prints one line for each.

    Costs one directory listing when nothing was interrupted. Never raises: a flight that cannot be recovered
    is reported and left for ``swingfree recover``.
    """
    try:
        root = flights_root(args)
    except USER_ERRORS:
        return []
    if not root.is_dir() or next(root.glob(f"*/{JOURNAL_FILE}"), None) is None:
        return []
    lines: list[str] = []
    for folder in sorted(p.parent for p in root.glob(f"*/{JOURNAL_FILE}")):
        try:
            if journal_state(folder) is not JournalState.STALE:
                continue
            lines.append("swingfree: " + recover_folder(folder))
        except USER_ERRORS as exc:
            lines.append(f"swingfree: could not recover {folder}: {exc}")
    for line in lines:
        print(line, file=sys.stderr)
    return lines


@dataclass
class FlightSummary:
    """One line of ``swingfree flights``: times in s, ``T_a`` per axis (None: not settled)."""

    folder: str
    started_at: str | None = None
    scenario: str | None = None
    controller: str | None = None
    source: str | None = None
    duration: float | None = None
    T_a: dict[str, float | None] = field(default_factory=dict)
    status: str = "ok"
    recovered: bool = False
    #: The folder name of the flight this one re-flies (metadata ``replay_of``); None for an original.
    replay_of: str | None = None


def _duration(log_path: Path, meta: Mapping[str, Any]) -> float | None:
    t_end = meta.get("t_end")
    if isinstance(t_end, int | float) and math.isfinite(t_end):
        return float(t_end)
    t = pq.read_table(log_path, columns=["t"]).column("t").to_numpy()
    return float(t[-1]) if t.size else None


def summarize(folder: Path) -> FlightSummary:
    """What the library knows about one flight folder (reads footers and ``metrics.json``, not the data)."""
    s = FlightSummary(folder=folder.name)
    state = journal_state(folder)
    log_path = folder / LOG_FILE
    if state is not JournalState.NONE and not log_path.exists():
        s.status = "recording" if state is JournalState.LIVE else "interrupted (swingfree recover)"
        try:
            meta = read_header(folder).metadata
        except USER_ERRORS:
            meta = {}
    else:
        try:
            meta = read_metadata(log_path)
            s.duration = _duration(log_path, meta)
        except USER_ERRORS as exc:
            s.status = f"unreadable: {exc}"
            return s
        s.recovered = bool(meta.get("recovered", False))
        if s.recovered:
            s.status = "recovered"
        try:
            metrics = json.loads((folder / "metrics.json").read_text())
            s.T_a = {a: metrics["axes"][a]["T_a"] for a in AXES}
        except (OSError, ValueError, KeyError, TypeError):
            s.T_a = _t_a_from_log(log_path, meta)
    s.started_at = meta.get("started_at")
    s.scenario = meta.get("scenario")
    s.controller = meta.get("controller")
    s.source = meta.get("source")
    replay_of = meta.get("replay_of")
    s.replay_of = Path(str(replay_of)).name if replay_of else None
    return s


def _t_a_from_log(log_path: Path, meta: Mapping[str, Any]) -> dict[str, float | None]:
    try:
        log = read_log(log_path, columns=["t", *AXES, "x_d", "y_d", "z_d"])
        m = compute_metrics(log.measured, t0=float(meta.get("t0", 0.0) or 0.0))
    except (*USER_ERRORS, MetricsError):
        return {}
    return {a: m["axes"][a]["T_a"] for a in AXES}


def list_flights(root: Path) -> list[FlightSummary]:
    """Every flight folder directly under ``root``, oldest first."""
    if not root.is_dir():
        return []
    folders = [
        p for p in root.iterdir() if p.is_dir() and ((p / LOG_FILE).exists() or (p / JOURNAL_FILE).exists())
    ]
    found = [summarize(p) for p in folders]
    return sorted(found, key=lambda s: (s.started_at or "", s.folder))


def summary_json(s: FlightSummary) -> dict[str, Any]:
    return asdict(s)
