"""``swingfree sweep``: many flights through the compiled engine, one table row per flight.

Outputs in the sweep folder: ``sweep.parquet`` (``flight``, the varied and random names under their dotted
names, then the metric columns of ``core.engine.SUMMARY_COLUMNS``; ``T_a`` null when not settled, ``ok`` last),
``sweep.json`` (the whole specification, the engine and the versions; ``"partial": true`` after Ctrl-C) and
``sweep.html``. Any row can be flown again as a full logged flight (``fly --from-sweep DIR --row N``).

A sweep of any number of flights runs in bounded memory: the flights are built a chunk at a time as the
engine asks for them, each finished chunk's rows are written to ``sweep.parquet`` (in flight order, row
groups of at least ``ROW_GROUP_ROWS``), and the report reads the file back a batch of rows at a time.
"""

from __future__ import annotations

import contextlib
import gc
import itertools
import json
import math
import platform
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from app.batch.engines import Engine
from app.batch.spec import (
    RandomName,
    SweepSpec,
    Value,
    Vary,
    check_spec,
    flight_seed,
    mission_from_json,
    mission_json,
    scenario_builder,
    scenario_of,
    value_chunks,
)
from app.errors import ConfigError
from app.station.settings import LiveSettings, check_mission
from core.engine import SUMMARY_COLUMNS, BatchSummary, FlightSpec
from core.mission_record import mission_column_names
from core.params import ParameterError, as_dict
from core.scenarios import Scenario

TABLE = "sweep.parquet"
SPEC_FILE = "sweep.json"
REPORT = "sweep.html"
#: The metric columns of the table: the engine's, with ``ok`` last (then, for missions, the engine's
#: ``mission.*`` and ``leg<k>.*`` columns of ``core.mission_record``).
METRIC_COLUMNS: tuple[str, ...] = (*(c for c in SUMMARY_COLUMNS if c != "ok"), "ok")
BOOL_COLUMNS = ("ok", "mission.done")
#: Rows per row group of ``sweep.parquet`` (at least): finished chunks are gathered until they hold this many.
ROW_GROUP_ROWS = 16384


def metric_columns(spec: SweepSpec) -> tuple[str, ...]:
    """The metric columns of a sweep: ``METRIC_COLUMNS``, and the mission's when one flies (every flight
    flies the same mission: the mission file's or the case's)."""
    mission = base_scenario(spec).mission
    return METRIC_COLUMNS + (mission_column_names(len(mission.legs)) if mission is not None else ())


def versions(engine_name: str) -> dict[str, str]:
    """Versions of what computed the rows (swingfree, Python, numpy, numba, pyarrow; dask on a cluster)."""
    out = {"python": platform.python_version()}
    packages = ["swingfree", "numpy", "numba", "pyarrow"] + (
        ["dask", "distributed"] if engine_name == "dask" else []
    )
    for name in packages:
        try:
            out[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            out[name] = "unknown"
    return out


@dataclass(frozen=True)
class FlightChunk:
    """Consecutive flights of a sweep: their numbers, the value of each varied and random name for each
    (the table's name columns) and the engine's specs."""

    flights: range
    values: dict[str, list[Value]]
    specs: list[FlightSpec]


def flight_chunks(spec: SweepSpec, size: int) -> Iterator[FlightChunk]:
    """The flights of ``spec`` in chunks of ``size``, built as they are asked for (one chunk in memory).

    ``check_spec(spec)`` must have passed (``run_sweep`` calls it); ``ParameterError`` when a flight cannot
    be built all the same (its mission, or two names admissible alone and not together).
    """
    settings = LiveSettings.from_table(spec.live)
    sup = settings.supervision
    build = scenario_builder(spec)
    for flights, values in value_chunks(spec, size):
        specs: list[FlightSpec] = []
        for k, i in enumerate(flights):
            sc = build({name: column[k] for name, column in values.items()})
            if sc.mission is not None:
                check_mission(sc, settings)
            specs.append(
                FlightSpec(
                    scenario=sc,
                    controller=spec.controller,
                    seed=flight_seed(spec.seed, i),
                    supervision=sup,
                    station=True,  # a vehicle flight as the station flies it: modes and failsafes too
                )
            )
        yield FlightChunk(flights, values, specs)


def base_scenario(spec: SweepSpec) -> Scenario:
    return scenario_of(spec, {})


def spec_json(spec: SweepSpec, engine: dict[str, Any]) -> dict[str, Any]:
    """The ``sweep.json`` object, before the run's figures are added."""
    sc = base_scenario(spec)
    return {
        "case": spec.case,
        "controller": spec.controller,
        "scenario": sc.name,
        "duration": sc.duration,
        "base_overrides": {k: v for k, v in spec.base.items()},
        "gains": as_dict(sc.gains),
        "plant": as_dict(sc.plant),
        "vary": [{"name": v.name, "values": list(v.values)} for v in spec.vary],
        "random": [{"name": r.name, "dist": r.text, "kind": r.kind, "a": r.a, "b": r.b} for r in spec.random],
        "samples": spec.samples,
        "seed": spec.seed,
        "live": dict(spec.live),
        "mission": mission_json(spec.mission if spec.mission is not None else sc.mission),
        "flights": spec.n_flights,
        "engine": engine,
        "versions": versions(str(engine.get("name"))),
    }


def spec_from_json(obj: Mapping[str, Any]) -> SweepSpec:
    """The ``SweepSpec`` a ``sweep.json`` describes."""
    return SweepSpec(
        case=obj["case"] if isinstance(obj["case"], str) else int(obj["case"]),
        controller=str(obj["controller"]),
        base=dict(obj["base_overrides"]),
        vary=tuple(Vary(v["name"], tuple(v["values"])) for v in obj["vary"]),
        random=tuple(RandomName(r["name"], r["kind"], float(r["a"]), float(r["b"])) for r in obj["random"]),
        samples=int(obj["samples"]),
        seed=int(obj["seed"]),
        live=dict(obj.get("live") or {}),
        mission=mission_from_json(obj.get("mission")),
    )


def table_schema(spec: SweepSpec, columns: Sequence[str]) -> pa.Schema:
    """The schema of ``sweep.parquet``: ``flight`` (int64), each varied name (string for words such as
    ``vehicle``, else float64) and random name (float64), then ``columns`` (``ok`` and ``mission.done``
    bool, the others float64)."""
    fields = [pa.field("flight", pa.int64())]
    for v in spec.vary:
        fields.append(pa.field(v.name, pa.string() if isinstance(v.values[0], str) else pa.float64()))
    fields += [pa.field(r.name, pa.float64()) for r in spec.random]
    fields += [pa.field(c, pa.bool_() if c in BOOL_COLUMNS else pa.float64()) for c in columns]
    return pa.schema(fields)


def chunk_table(chunk: FlightChunk, summary: BatchSummary, schema: pa.Schema) -> pa.Table:
    """The rows of one finished chunk; a metric that is not finite (not settled, undefined) is null."""
    cols: list[pa.Array] = [pa.array(np.arange(chunk.flights.start, chunk.flights.stop), type=pa.int64())]
    for f in schema:
        if f.name == "flight":
            continue
        if f.name in chunk.values:
            cols.append(pa.array(chunk.values[f.name], type=f.type))
        elif f.type == pa.bool_():
            cols.append(pa.array(np.asarray(summary.columns[f.name], dtype=bool), type=pa.bool_()))
        else:
            v = np.asarray(summary.columns[f.name], dtype=np.float64)
            cols.append(pa.array(v, type=pa.float64(), mask=~np.isfinite(v)))
    return pa.Table.from_arrays(cols, schema=schema)


class RowGroups:
    """``sweep.parquet`` written as chunks finish: in flight order (a chunk that finishes before the ones
    ahead of it, on a cluster, waits for them), gathered into row groups of at least ``rows`` rows (every
    row group costs the writer its footer metadata until the file closes: about 50 kB for ours)."""

    def __init__(self, path: Path, schema: pa.Schema, rows: int = ROW_GROUP_ROWS) -> None:
        self.writer = pq.ParquetWriter(path, schema)
        self.rows = max(1, rows)
        self.next = 0  # the first flight not yet in order
        self.waiting: dict[int, tuple[range, pa.Table]] = {}
        self.buffer: list[pa.Table] = []
        self.buffered = 0

    def add(self, flights: range, table: pa.Table) -> None:
        self.waiting[flights.start] = (flights, table)
        while self.next in self.waiting:
            done, t = self.waiting.pop(self.next)
            self.next = done.stop
            self._keep(t)

    def _keep(self, table: pa.Table) -> None:
        self.buffer.append(table)
        self.buffered += table.num_rows
        if self.buffered >= self.rows:
            self.flush()

    def flush(self) -> None:
        if self.buffered:
            self.writer.write_table(pa.concat_tables(self.buffer), row_group_size=self.buffered)
        self.buffer, self.buffered = [], 0

    def close(self) -> None:
        """Every finished row written (after Ctrl-C, the chunks past a gap too, still in flight order)."""
        for start in sorted(self.waiting):
            self._keep(self.waiting.pop(start)[1])
        self.flush()
        self.writer.close()


@contextlib.contextmanager
def long_lived_frozen() -> Iterator[None]:
    """Leave the objects alive now out of the garbage collector's full passes until the block ends.

    Why: a sweep's process holds some 160,000 long-lived objects (numba's, pyarrow's), none of them garbage
    the sweep makes, and the full pass that building the specs sets off scanned them all: 0.1 s, 7 % of a
    sweep of 1000 flights of 10 s. (Not when someone else froze objects: ``gc.unfreeze`` would free theirs.)
    """
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


@dataclass(frozen=True)
class SweepResult:
    folder: Path
    spec: dict[str, Any]
    partial: bool


def run_sweep(
    spec: SweepSpec,
    engine: Engine,
    out: Path,
    on_progress: Callable[[int], None] | None = None,
    report: bool = True,
    row_group: int = ROW_GROUP_ROWS,
) -> SweepResult:
    """Fly every flight of ``spec`` on ``engine`` and write the table, the specification and the report.

    The flights are built chunk by chunk as the engine asks for them and each finished chunk's rows go to
    ``sweep.parquet`` (row groups of at least ``row_group`` rows), so memory does not grow with the number
    of flights. Ctrl-C (``KeyboardInterrupt``) stops after the chunks that have finished: they are written,
    the specification is marked ``"partial": true``, and the interrupt is raised again; so does a flight
    found invalid on the way (``ParameterError``, after the rows before it).
    """
    check_spec(spec)
    columns = metric_columns(spec)
    schema = table_schema(spec, columns)
    info = spec_json(spec, engine.describe())
    chunks = flight_chunks(spec, engine.chunk)
    first = next(chunks)  # a flight that cannot be built (its mission) is refused before any file
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    rows = RowGroups(out / TABLE, schema, row_group)
    started = time.monotonic()
    done, simulated = 0, 0.0
    stopped: BaseException | None = None
    stream = engine.stream((c, c.specs) for c in itertools.chain([first], chunks))
    try:
        with long_lived_frozen():
            for chunk, summary in stream:
                rows.add(chunk.flights, chunk_table(chunk, summary, schema))
                done += len(chunk.flights)
                simulated += sum(s.scenario.duration for s in chunk.specs)
                if on_progress is not None:
                    on_progress(int(done))
    except (KeyboardInterrupt, ParameterError) as exc:
        stopped = exc
    finally:
        stream.close()  # on a cluster: the chunks still queued are cancelled
        rows.close()
    if isinstance(stopped, ParameterError) and not done:  # refused before any row: leave nothing behind
        (out / TABLE).unlink()
        if created:
            out.rmdir()
        raise stopped
    elapsed = time.monotonic() - started
    info.update(
        {
            "partial": stopped is not None,
            "flights_done": int(done),
            "wall_s": round(elapsed, 3),
            "flights_per_s": round(done / elapsed, 2) if elapsed > 0 else None,
            "simulated_s_per_wall_s": round(simulated / elapsed, 1) if elapsed > 0 else None,
        }
    )
    (out / SPEC_FILE).write_text(json.dumps(info, indent=2) + "\n")
    if report and done:
        from app.batch.sweep_report import write_sweep_report

        write_sweep_report(out / REPORT, out / TABLE, info)
    if isinstance(stopped, ParameterError) and done:
        raise ParameterError(f"{stopped} (the {done} rows before it are kept in {out / TABLE})") from None
    if stopped is not None:
        raise stopped
    return SweepResult(out, info, partial=False)


def read_sweep(folder: Path, row: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """``sweep.json`` of ``folder`` and the row of flight ``row`` of its ``sweep.parquet``, read alone (the
    file may hold millions); ``ConfigError`` when either file is missing or bad, or the row is not there."""
    try:
        info = json.loads((folder / SPEC_FILE).read_text())
        table = pq.read_table(folder / TABLE, filters=[("flight", "=", row)])
        if table.num_rows == 0:
            flights = pq.read_table(folder / TABLE, columns=["flight"]).column("flight").to_numpy()
            lo, hi = (int(flights.min()), int(flights.max())) if flights.size else (0, -1)
            raise ConfigError(f"{folder} has no row {row} (flights {lo}-{hi})")
    except FileNotFoundError as exc:
        raise ConfigError(f"{folder} is not a sweep folder: {exc.filename} is missing") from None
    except (json.JSONDecodeError, pa.ArrowInvalid) as exc:
        raise ConfigError(f"{folder} holds a damaged sweep: {exc}") from None
    return info, {name: table.column(name)[0].as_py() for name in table.column_names}


def row_flight(folder: Path, row: int) -> tuple[FlightSpec, dict[str, Any], LiveSettings]:
    """The flight of table row ``row`` (its ``flight`` number) of the sweep in ``folder``, that row, and the
    station settings of the sweep (its ``[live]`` table, for flights with mocap faults).

    The scenario is rebuilt from the specification and the row's values exactly as the sweep built it, with
    the same per-flight seed, so flying it again gives the row's metrics.
    """
    info, record = read_sweep(folder, row)
    spec = spec_from_json(info)
    sc = scenario_of(spec, {name: record[name] for name in spec.names})
    settings = LiveSettings.from_table(spec.live)
    return (
        FlightSpec(sc, spec.controller, flight_seed(spec.seed, row), settings.supervision, station=True),
        record,
        settings,
    )


def metric_value(metrics: Mapping[str, Any], column: str) -> float | None:
    """The value of table column ``column`` (``T_a.x``, ``tail.sigma_d.gamma_y``) in a ``metrics.json`` object."""
    parts = column.split(".")
    if parts[0] == "tail":
        v = metrics["axes"][parts[2]]["tail"][parts[1]]
    elif len(parts) == 2:
        v = metrics["axes"][parts[1]][parts[0]]
    else:
        v = metrics.get(column)
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)
