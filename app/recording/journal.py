"""The crash-safe flight journal: what a flight folder holds while the flight is in the air.

While flying, the recorder writes three files into the flight folder:

``journal.arrows``
    An Arrow IPC *stream*: the schema (the columns of docs/interfaces.md 3.1, with the flight's ``swingfree``
    metadata object in the schema metadata) followed by one record batch per flush. The recorder flushes at
    least every ``FLUSH_INTERVAL`` s of flight time and of wall-clock time; each batch goes to the operating
    system with one unbuffered write, so a ``kill -9`` loses only the ticks since the last flush. A batch cut
    in half by a crash is dropped when the journal is read; every batch before it is intact.
``journal.events.jsonl``
    One JSON object ``{"t": s, "kind": str, "details": {...}}`` per line, written and flushed per event. A
    half-written last line is ignored.
``journal.lock``
    Holds the recording process's id. The process keeps an exclusive ``flock`` on it; the kernel drops the lock
    when the process dies, however it dies, so "journal present and lock free" means "interrupted flight".

When the flight ends, ``write_parquet`` (``app.recording.log_writer``) streams the journal into
``flight.parquet`` (row groups of ``ROW_GROUP_ROWS`` rows, metadata with the ``events`` list, ``recovered``,
``rows`` and ``t_end``), and the journal files are removed. ``recover`` does the same for an interrupted flight and sets ``recovered: true``.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import enum
import fcntl
import json
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import pyarrow as pa
import pyarrow.parquet as pq

from app.errors import LogError
from app.recording.log_writer import write_parquet
from core.log_schema import (
    CABLE_COLUMNS,
    LEG_COLUMN,
    METADATA_KEY,
    NUMERIC_COLUMNS,
    TRUE_COLUMNS,
)

JOURNAL_FILE = "journal.arrows"
EVENTS_FILE = "journal.events.jsonl"
LOCK_FILE = "journal.lock"
LOG_FILE = "flight.parquet"
#: Longest stretch of flight (s of flight time, and s of wall-clock time) kept only in memory.
FLUSH_INTERVAL = 0.25


def log_schema(with_truth: bool, metadata: Mapping[str, Any] | None = None) -> pa.Schema:
    """Arrow schema of a log: float64 ``NUMERIC_COLUMNS``, string ``mode``, then the ``true_*`` columns,
    then the int16 ``leg``."""
    fields = [pa.field(name, pa.float64()) for name in NUMERIC_COLUMNS]
    fields.append(pa.field("mode", pa.string()))
    if with_truth:
        fields += [pa.field(name, pa.float64()) for name in TRUE_COLUMNS]
        fields += [pa.field(CABLE_COLUMNS[0], pa.float64()), pa.field(CABLE_COLUMNS[1], pa.bool_())]
    fields.append(pa.field(LEG_COLUMN, pa.int16()))  # the mission's leg (1-based; 0: none)
    schema = pa.schema(fields)
    if metadata is not None:
        schema = schema.with_metadata({METADATA_KEY: json.dumps(dict(metadata))})
    return schema


class JournalState(enum.Enum):
    NONE = "none"
    """No journal in the folder."""
    LIVE = "live"
    """A process is recording into it right now."""
    STALE = "stale"
    """The recording process is gone without finishing: an interrupted flight to recover."""


def _try_lock(folder: Path) -> IO[str] | None:
    """The lock file opened and exclusively locked, or None if another process holds it."""
    fh = (folder / LOCK_FILE).open("a+", encoding="utf-8")
    try:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        fh.close()
        return None
    return fh


def _release(fh: IO[str]) -> None:
    with contextlib.suppress(OSError):
        fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
    fh.close()


def _holder(folder: Path) -> str:
    try:
        pid = (folder / LOCK_FILE).read_text(encoding="utf-8").strip()
    except OSError:
        pid = ""
    return f"process {pid}" if pid else "another process"


def journal_state(folder: Path) -> JournalState:
    """Whether ``folder`` holds no journal, a journal being written, or an interrupted one."""
    if not (folder / JOURNAL_FILE).exists():
        return JournalState.NONE
    fh = _try_lock(folder)
    if fh is None:
        return JournalState.LIVE
    _release(fh)
    return JournalState.STALE


class JournalWriter:
    """Appends record batches and events to the journal of one flight folder, holding its lock."""

    def __init__(self, folder: Path, schema: pa.Schema) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        lock = _try_lock(folder)
        if lock is None:
            raise LogError(f"{folder}: a flight is being recorded there by {_holder(folder)}")
        if (folder / JOURNAL_FILE).exists():
            _release(lock)
            raise LogError(
                f"{folder}: holds the journal of an interrupted flight; run 'swingfree recover {folder}' first"
            )
        lock.seek(0)
        lock.truncate()
        lock.write(f"{os.getpid()}\n")
        lock.flush()
        self.folder = folder
        self.schema = schema
        self._lock: IO[str] | None = lock
        # A new recording replaces whatever an earlier flight left in this folder (``--out`` reused), so a
        # ``flight.parquet`` found next to a journal is always this journal's own finished log.
        for name in (LOG_FILE, "metrics.json", "report.html"):
            (folder / name).unlink(missing_ok=True)
        self._sink = pa.OSFile(str(folder / JOURNAL_FILE), "wb")
        self._writer = pa.ipc.new_stream(self._sink, schema)
        # The stream writer emits the schema with the first batch: an empty one puts it on disk now.
        self._writer.write_batch(_empty(schema))
        self._events = (folder / EVENTS_FILE).open("a", encoding="utf-8")

    def write(self, batch: pa.RecordBatch) -> None:
        """Hand one batch to the operating system (unbuffered: it survives a crash of this process)."""
        self._writer.write_batch(batch)

    def event(self, record: Mapping[str, Any]) -> None:
        """Append one event line and flush it."""
        self._events.write(json.dumps(record, allow_nan=False, default=str) + "\n")
        self._events.flush()

    def close(self) -> None:
        """Close the stream (with its end marker) and the events file; the lock stays held."""
        if not self._sink.closed:
            self._writer.close()
            self._sink.close()
            self._events.close()

    def release(self) -> None:
        """Close everything and drop the lock (the journal files stay until ``remove_journal``)."""
        self.close()
        if self._lock is not None:
            _release(self._lock)
            self._lock = None


def _empty(schema: pa.Schema) -> pa.RecordBatch:
    return pa.RecordBatch.from_arrays([pa.array([], type=f.type) for f in schema], schema=schema)


def remove_journal(folder: Path) -> None:
    """Delete the journal files of ``folder`` (after its ``flight.parquet`` is safely written)."""
    for name in (JOURNAL_FILE, EVENTS_FILE, LOCK_FILE):
        (folder / name).unlink(missing_ok=True)


@dataclass(frozen=True)
class JournalHeader:
    """The schema (with the flight's metadata object) and the events of a journal."""

    schema: pa.Schema
    metadata: dict[str, Any]
    events: list[dict[str, Any]]


def read_header(folder: Path) -> JournalHeader:
    """Schema, metadata and events of the journal in ``folder``; ``LogError`` if it holds no schema."""
    path = folder / JOURNAL_FILE
    try:
        with pa.OSFile(str(path)) as src:
            schema = pa.ipc.open_stream(src).schema
    except (pa.ArrowInvalid, OSError) as exc:
        raise LogError(f"{path}: the journal holds no data ({str(exc).splitlines()[0]})") from None
    raw = (schema.metadata or {}).get(METADATA_KEY.encode())
    try:
        meta = json.loads(raw) if raw is not None else {}
    except json.JSONDecodeError:
        meta = {}
    return JournalHeader(
        schema=schema, metadata=meta if isinstance(meta, dict) else {}, events=read_events(folder)
    )


def read_events(folder: Path) -> list[dict[str, Any]]:
    """The complete event lines of ``folder``'s journal (a line cut by a crash is skipped)."""
    path = folder / EVENTS_FILE
    if not path.exists():
        return []
    events: list[dict[str, Any]] = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        try:
            ev = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(ev, dict) and isinstance(ev.get("t"), int | float) and isinstance(ev.get("kind"), str):
            events.append(ev)
    return events


def iter_batches(folder: Path) -> Iterator[pa.RecordBatch]:
    """The intact record batches of the journal, in order; stops quietly at a batch cut by a crash.

    The file is memory-mapped, so the batches are zero-copy views and a pass over them is cheap.
    """
    path = folder / JOURNAL_FILE
    if path.stat().st_size == 0:
        return
    with pa.memory_map(str(path)) as src:
        try:
            reader = pa.ipc.open_stream(src)
        except (pa.ArrowInvalid, OSError):
            return
        while True:
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                return
            except (pa.ArrowInvalid, OSError):
                return
            if batch.num_rows:
                yield batch


def read_table(folder: Path) -> pa.Table:
    """The whole journal as one table (intact batches only)."""
    header = read_header(folder)
    return pa.Table.from_batches(list(iter_batches(folder)), schema=header.schema)


def _finished_log_matches(folder: Path, header: JournalHeader) -> bool:
    """True if ``folder`` already holds this journal's finished ``flight.parquet`` (crash after writing it)."""
    try:
        raw = (pq.read_schema(folder / LOG_FILE).metadata or {}).get(METADATA_KEY.encode())
        meta = json.loads(raw) if raw else {}
    except (pa.ArrowException, OSError, ValueError):
        return False
    return isinstance(meta, dict) and meta.get("started_at") == header.metadata.get("started_at")


@dataclass(frozen=True)
class Recovery:
    """The outcome of ``recover``: the folder, what was done, and the rows and ``t_end`` (s) of the log."""

    folder: Path
    action: str  # "recovered", "finished" (journal was a leftover), "empty" (nothing journaled)
    rows: int = 0
    t_end: float = math.nan


def recover(folder: Path) -> Recovery:
    """Turn the journal of an interrupted flight in ``folder`` into ``flight.parquet`` marked ``recovered``.

    ``LogError`` if the folder holds no journal or its flight is still being recorded.
    """
    if not (folder / JOURNAL_FILE).exists():
        raise LogError(f"{folder}: no flight journal to recover")
    lock = _try_lock(folder)
    if lock is None:
        raise LogError(f"{folder}: the flight is still being recorded by {_holder(folder)}")
    try:
        try:
            header = read_header(folder)
        except LogError:
            # Killed before the first batch reached the disk: no tick was recorded, nothing to keep.
            header = None
        if header is None or not any(b.num_rows for b in iter_batches(folder)):
            if read_events(folder):
                (folder / EVENTS_FILE).rename(folder / "events-without-ticks.jsonl")
            remove_journal(folder)
            return Recovery(folder=folder, action="empty")
        if (folder / LOG_FILE).exists() and _finished_log_matches(folder, header):
            remove_journal(folder)
            return Recovery(folder=folder, action="finished")
        meta = dict(header.metadata)
        meta["recovered_at"] = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
        written = write_parquet(
            folder / LOG_FILE,
            lambda: iter_batches(folder),
            header.schema,
            meta,
            header.events,
            recovered=True,
        )
        remove_journal(folder)
        return Recovery(folder=folder, action="recovered", rows=written.rows, t_end=written.t_end)
    finally:
        _release(lock)


def pending_journals(root: Path) -> list[Path]:
    """Flight folders directly under ``root`` holding a journal (live or interrupted); cheap: one listing."""
    if not root.is_dir():
        return []
    return sorted(p.parent for p in root.glob(f"*/{JOURNAL_FILE}"))
