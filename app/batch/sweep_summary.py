"""What ``sweep.html`` shows, gathered from ``sweep.parquet`` a record batch at a time.

Only the columns the report draws are read (``flight``, the varied and random names, the ``T_a`` of each
axis, ``ok``, ``diverged_at``, the largest swing and tilt and the last mass estimate), ``READ_ROWS`` rows at
a time, into sums and counts whose size does not depend on the number of rows: the means of the heat maps
and curves, the histograms (a first pass finds their ranges, a second counts), the counts of rows ok and
diverged, and the best and the worst rows. So a report of a million rows needs no more memory than one of
a thousand, and draws the same page as the whole table would.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

from app.batch import diverged
from app.batch.score import T_A_COLUMNS, t_a_total

READ_ROWS = 16384  # rows read at a time: as many as a row group of sweep.parquet holds
RANKED_ROWS = 5
HEAT_METRICS = (("score", "sum of the five T_a (s)"), ("max_swing_deg", "maximum swing (deg)"))
HIST_METRICS = (*T_A_COLUMNS, "max_swing_deg", "max_tilt_deg", "mp_hat_final")
RANKED_COLUMNS = (*T_A_COLUMNS, "max_swing_deg", "ok")
Source = Path | pa.Table
Columns = dict[str, NDArray[Any]]


def schema_of(source: Source) -> pa.Schema:
    return pq.read_schema(source) if isinstance(source, Path) else source.schema


def _record_batches(source: Source, columns: Sequence[str]) -> Iterator[pa.RecordBatch]:
    if not isinstance(source, Path):
        yield from source.select(list(columns)).to_batches(READ_ROWS)
        return
    file = pq.ParquetFile(source)
    for k in range(file.num_row_groups):  # one row group at a time: iter_batches held 40 MB for 1e6 rows
        yield from file.read_row_group(k, columns=list(columns)).to_batches(READ_ROWS)


def batches(source: Source, columns: Sequence[str]) -> Iterator[Columns]:
    """``columns`` of ``source`` (a file, or a table in memory) as numpy arrays, ``READ_ROWS`` rows at a
    time (nulls as NaN; booleans as bool)."""
    for batch in _record_batches(source, columns):
        out: Columns = {}
        for name in columns:
            col = batch.column(name)
            if pa.types.is_boolean(col.type):
                out[name] = np.asarray(col.fill_null(False).to_numpy(zero_copy_only=False), dtype=bool)
            elif pa.types.is_integer(col.type):
                out[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.int64)
            elif pa.types.is_floating(col.type):
                out[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)
            else:
                out[name] = np.asarray(col.to_pylist(), dtype=object)
        yield out


@dataclass
class GridMean:
    """Means of a metric over the rows at each value of one or two varied names (x across, y up)."""

    ux: NDArray[np.float64]
    uy: NDArray[np.float64]
    total: NDArray[np.float64] = field(init=False)
    count: NDArray[np.float64] = field(init=False)
    seen: NDArray[np.bool_] = field(init=False)

    def __post_init__(self) -> None:
        self.total = np.zeros((self.uy.size, self.ux.size))
        self.count = np.zeros_like(self.total)
        self.seen = np.zeros(self.total.shape, dtype=bool)

    def _index(self, values: NDArray[np.float64], axis: NDArray[np.float64]) -> NDArray[np.intp]:
        return np.clip(np.searchsorted(axis, values), 0, axis.size - 1)

    def add(self, xs: NDArray[np.float64], ys: NDArray[np.float64], metric: NDArray[np.float64]) -> None:
        ix, iy = self._index(xs, self.ux), self._index(ys, self.uy)
        self.seen[iy, ix] = True
        finite = np.isfinite(metric)
        np.add.at(self.total, (iy[finite], ix[finite]), metric[finite])
        np.add.at(self.count, (iy[finite], ix[finite]), 1.0)

    def means(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The values seen on each axis and the mean at each of their points (NaN: no finite value)."""
        cols, rows = self.seen.any(axis=0), self.seen.any(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            grid = np.where(self.count > 0, self.total / np.maximum(self.count, 1.0), np.nan)
        return self.ux[cols], self.uy[rows], grid[np.ix_(rows, cols)]


@dataclass
class Histogram:
    """One metric's values over the rows that did not diverge: their range first, then their counts."""

    lo: float = math.inf
    hi: float = -math.inf
    finite: int = 0
    missing: int = 0
    counts: NDArray[np.float64] | None = None
    edges: NDArray[np.float64] | None = None

    def scan(self, v: NDArray[np.float64]) -> None:
        ok = v[np.isfinite(v)]
        self.finite += ok.size
        self.missing += v.size - ok.size
        if ok.size:
            self.lo, self.hi = min(self.lo, float(ok.min())), max(self.hi, float(ok.max()))

    @property
    def bins(self) -> int:
        # Values that differ only in rounding (every flight at the tilt limit): one bar, not 30 empty bins.
        spread = self.hi - self.lo > 1e-9 * max(1.0, abs(self.hi))
        return min(30, max(5, self.finite // 4)) if spread else 1

    @property
    def range(self) -> tuple[float, float]:
        if self.bins > 1:
            return self.lo, self.hi
        pad = 0.01 * max(1.0, abs(self.hi))  # one bar wide enough to see, not one as wide as the rounding
        return self.lo - pad, self.hi + pad

    def count(self, v: NDArray[np.float64]) -> None:
        if not self.finite:
            return
        counts, edges = np.histogram(v[np.isfinite(v)], bins=self.bins, range=self.range)
        self.counts = counts.astype(float) if self.counts is None else self.counts + counts
        self.edges = edges


@dataclass
class Ranked:
    """The ``RANKED_ROWS`` best (lowest score) and worst rows, ties in row order as a stable sort's."""

    best: list[tuple[float, int, dict[str, Any]]] = field(default_factory=list)
    worst: list[tuple[float, int, dict[str, Any]]] = field(default_factory=list)

    def add(
        self, score: NDArray[np.float64], first_row: int, record: Callable[[int], dict[str, Any]]
    ) -> None:
        rows = np.arange(first_row, first_row + score.size)
        low = np.lexsort((rows, score))[:RANKED_ROWS]
        high = np.lexsort((-rows, -score))[:RANKED_ROWS]
        self.best = sorted(
            self.best + [(float(score[i]), int(rows[i]), record(int(i))) for i in low],
            key=lambda r: (r[0], r[1]),
        )[:RANKED_ROWS]
        self.worst = sorted(
            self.worst + [(float(score[i]), int(rows[i]), record(int(i))) for i in high],
            key=lambda r: (-r[0], -r[1]),
        )[:RANKED_ROWS]


@dataclass
class SweepSummary:
    rows: int = 0
    ok: int = 0
    diverged: int = 0
    heat: dict[str, GridMean] = field(default_factory=dict)
    curve: dict[str, GridMean] = field(default_factory=dict)
    hist: dict[str, Histogram] = field(default_factory=dict)
    ranked: Ranked = field(default_factory=Ranked)


def numeric_names(source: Source, info: Mapping[str, Any]) -> list[str]:
    """The varied names with more than one value and a numeric column: the heat map's and curve's axes."""
    schema = schema_of(source)
    return [
        v["name"]
        for v in info["vary"]
        if len(v["values"]) > 1 and pa.types.is_floating(schema.field(v["name"]).type)
    ]


def summarise(source: Source, info: Mapping[str, Any]) -> SweepSummary:
    """The report's figures and tables over every row of ``source`` (module docstring)."""
    names = [v["name"] for v in info["vary"]] + [r["name"] for r in info["random"]]
    present = set(schema_of(source).names)
    wanted = ["flight", *names, *(c for c in (*HIST_METRICS, "ok", diverged.COLUMN) if c in present)]
    wanted = list(dict.fromkeys(wanted))
    duration = float(info["duration"])
    axes = numeric_names(source, info)
    grid = {
        v["name"]: np.unique(np.asarray(v["values"], dtype=float)) for v in info["vary"] if v["name"] in axes
    }
    out = SweepSummary()
    if len(axes) >= 2:
        out.heat = {key: GridMean(grid[axes[0]], grid[axes[1]]) for key, _ in HEAT_METRICS}
    elif len(axes) == 1:
        out.curve = {c: GridMean(grid[axes[0]], np.zeros(1)) for c in T_A_COLUMNS}
    if info["random"]:
        out.hist = {name: Histogram() for name in (*HIST_METRICS, "score")}
    for cols in batches(source, wanted):
        n = cols["flight"].size
        score = t_a_total(cols, np.full(n, duration))
        gone = diverged.diverged(cols, n)
        out.ok += int(cols["ok"].sum())
        out.diverged += int(gone.sum())
        for key, g in out.heat.items():
            g.add(cols[axes[0]], cols[axes[1]], score if key == "score" else cols[key])
        for key, g in out.curve.items():
            g.add(cols[axes[0]], np.zeros(n), cols[key])
        for key, h in out.hist.items():
            h.scan((score if key == "score" else cols[key])[~gone])
        at = cols.get(diverged.COLUMN, np.full(n, np.nan))

        def record(i: int, cols: Columns = cols, at: NDArray[np.float64] = at) -> dict[str, Any]:
            rec = {c: _plain(cols[c][i]) for c in ("flight", *names, *RANKED_COLUMNS)}
            rec["diverged_at"] = _plain(at[i])
            return rec

        out.ranked.add(score, out.rows, record)
        out.rows += n
    if out.hist:  # the second pass: counts in the ranges the first found
        for cols in batches(source, wanted):
            n = cols["flight"].size
            score = t_a_total(cols, np.full(n, duration))
            gone = diverged.diverged(cols, n)
            for key, h in out.hist.items():
                h.count((score if key == "score" else cols[key])[~gone])
    return out


def _plain(v: Any) -> Any:
    """A numpy scalar as Python (NaN as None, like a null cell)."""
    if isinstance(v, np.bool_ | bool):
        return bool(v)
    if isinstance(v, np.floating | float):
        return None if math.isnan(float(v)) else float(v)
    if isinstance(v, np.integer):
        return int(v)
    return v
