"""Writing ``flight.parquet`` as its ticks come: row groups out as batches come in, the metadata at the end.

Every log is written by ``LogWriter`` (``write_parquet`` streams a journal or a recorder's batches through
it; ``app.sim.long_flight`` hands it a compiled flight chunk by chunk): row groups of ``ROW_GROUP_ROWS``
rows into a temporary file beside the log, then, when the flight has ended, the ``swingfree`` metadata
object (docs/interfaces.md 3.1, with ``events``, ``recovered``, ``rows`` and ``t_end`` added) into the
footer, and the file renamed into place. Memory stays bounded by a row group however long the flight.

``check_space`` refuses a flight whose log the disk cannot hold, before it flies.
"""

from __future__ import annotations

import base64
import contextlib
import json
import math
import shutil
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from app.errors import LogError
from core.log_schema import DICTIONARY_COLUMNS, METADATA_KEY

ROW_GROUP_ROWS = 131_072
#: Bytes of ``flight.parquet`` per tick, the worst measured with a margin (snappy; benchmarks/long_flight.py):
#: case 1 at 1 kHz takes 203 B per tick over 300 s, 82 over 3000 s, 28 over 36000 s (a settled flight's
#: columns compress); under light turbulence 228 over 3000 s (the signals do not).
LOG_BYTES_PER_TICK = 256
#: Bytes of the journal (Arrow IPC, uncompressed) per tick of a flight journaled as it flies.
JOURNAL_BYTES_PER_TICK = 480
#: Room kept free beyond the estimate: the report, the metrics, the file system's own needs.
SPARE_BYTES = 64 * 2**20


@dataclass(frozen=True)
class WrittenLog:
    """What ``write_parquet`` wrote: rows and the last tick's ``t`` (s)."""

    path: Path
    rows: int
    t_end: float


class LogWriter:
    """``flight.parquet`` at ``path`` with the columns of ``schema``, written batch by batch (see the
    module docstring); ``close`` finishes it, ``abort`` leaves nothing behind."""

    def __init__(self, path: Path, schema: pa.Schema) -> None:
        self.path = path
        self.rows = 0
        self.t_end = math.nan
        self._base = schema.remove_metadata()
        self._tmp = path.with_name(path.name + ".tmp")
        self._pending: list[pa.RecordBatch] = []
        self._pending_rows = 0
        dictionary = [name for name in self._base.names if name in DICTIONARY_COLUMNS]
        # The Arrow schema goes into the footer at the end, with the metadata only known then. pyarrow
        # takes a list of column names for use_dictionary (its stubs say only bool).
        self._writer: pq.ParquetWriter | None = pq.ParquetWriter(
            self._tmp,
            self._base,
            use_dictionary=dictionary,  # pyright: ignore[reportArgumentType]
            store_schema=False,
        )

    def write(self, batch: pa.RecordBatch) -> None:
        """Append ``batch`` (the schema's columns); a row group goes to disk every ``ROW_GROUP_ROWS`` rows."""
        if not batch.num_rows:
            return
        self._pending.append(batch.replace_schema_metadata(None))
        self._pending_rows += batch.num_rows
        self.rows += batch.num_rows
        self.t_end = float(batch.column(0)[-1].as_py())
        if self._pending_rows >= ROW_GROUP_ROWS:
            self._flush()

    def _flush(self) -> None:
        if self._pending and self._writer is not None:
            table = pa.Table.from_batches(self._pending, schema=self._base)
            self._writer.write_table(table, row_group_size=ROW_GROUP_ROWS)
        self._pending, self._pending_rows = [], 0

    def close(self, metadata: Mapping[str, Any], events: list[dict[str, Any]], recovered: bool) -> WrittenLog:
        """Finish the log with ``metadata`` (and ``events``, ``recovered``, ``rows``, ``t_end`` added) and move
        it into place; ``LogError`` (and nothing written) if it holds no row."""
        if self.rows == 0:
            self.abort()
            raise LogError(f"{self.path.parent}: the flight is empty (no control ticks recorded)")
        self._flush()
        meta = {**metadata, "events": events, "recovered": recovered, "rows": self.rows, "t_end": self.t_end}
        text = json.dumps(meta, default=str)
        schema = self._base.with_metadata({METADATA_KEY: text})
        # What the writer stores itself when it knows the metadata at the start (store_schema=True).
        arrow = base64.b64encode(schema.serialize().to_pybytes()).decode("ascii")
        assert self._writer is not None
        try:
            self._writer.add_key_value_metadata({"ARROW:schema": arrow, METADATA_KEY: text})
            self._writer.close()
            self._writer = None
            self._tmp.replace(self.path)
        finally:
            self.abort()
        return WrittenLog(path=self.path, rows=self.rows, t_end=self.t_end)

    def abort(self) -> None:
        """Stop writing and remove the unfinished file (the log at ``path``, if any, is left alone)."""
        if self._writer is not None:
            with contextlib.suppress(OSError, pa.ArrowException):
                self._writer.close()
            self._writer = None
        self._pending = []
        self._tmp.unlink(missing_ok=True)


def write_parquet(
    path: Path,
    batches: Callable[[], Iterable[pa.RecordBatch]],
    schema: pa.Schema,
    metadata: Mapping[str, Any],
    events: list[dict[str, Any]],
    recovered: bool,
) -> WrittenLog:
    """Stream the record batches that ``batches()`` yields into ``path`` (atomically, through a temporary
    file) with the ``swingfree`` metadata object (``events``, ``recovered``, ``rows`` and ``t_end`` in s
    added). ``LogError`` if there is no row at all (an empty flight is not a log)."""
    writer = LogWriter(path, schema)
    try:
        for batch in batches():
            writer.write(batch)
    except BaseException:
        writer.abort()
        raise
    return writer.close(metadata, events, recovered)


def check_space(folder: Path, ticks: int, journaled: bool) -> None:
    """Refuse (``LogError``) a flight of ``ticks`` control ticks whose log the disk under ``folder`` cannot
    hold: ``flight.parquet`` at ``LOG_BYTES_PER_TICK``, and the journal beside it while it flies
    (``journaled``), with ``SPARE_BYTES`` to spare."""
    need = ticks * (LOG_BYTES_PER_TICK + (JOURNAL_BYTES_PER_TICK if journaled else 0)) + SPARE_BYTES
    probe = folder
    while not probe.exists() and probe != probe.parent:  # the folder is made when the flight starts
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if need > free:
        raise LogError(
            f"{folder}: a log of {ticks} ticks needs about {need / 2**30:.2f} GiB and the disk has "
            f"{free / 2**30:.2f} GiB free: fly a shorter --duration or log elsewhere (--out)"
        )
