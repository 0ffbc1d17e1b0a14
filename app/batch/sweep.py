"""``swingfree sweep``: many flights through the compiled engine, one table row per flight.

Outputs in the sweep folder: ``sweep.parquet`` (``flight``, the varied and random names under their dotted
names, then the metric columns of ``core.engine.SUMMARY_COLUMNS``; ``T_a`` null when not settled, ``ok`` last),
``sweep.json`` (the whole specification, the engine and the versions; ``"partial": true`` after Ctrl-C) and
``sweep.html``. Any row can be flown again as a full logged flight (``fly --from-sweep DIR --row N``).
"""

from __future__ import annotations

import json
import math
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from app.batch.engines import Engine, run_all
from app.batch.spec import (
    RandomName,
    SweepSpec,
    Vary,
    check_spec,
    flight_seed,
    flight_values,
    mission_from_json,
    mission_json,
    scenario_of,
)
from app.errors import ConfigError
from app.station.settings import LiveSettings, check_mission
from core.engine import SUMMARY_COLUMNS, FlightSpec
from core.mission_record import mission_column_names
from core.params import as_dict
from core.scenarios import Scenario

TABLE = "sweep.parquet"
SPEC_FILE = "sweep.json"
REPORT = "sweep.html"
#: The metric columns of the table: the engine's, with ``ok`` last (then, for missions, the engine's
#: ``mission.*`` and ``leg<k>.*`` columns of ``core.mission_record``).
METRIC_COLUMNS: tuple[str, ...] = (*(c for c in SUMMARY_COLUMNS if c != "ok"), "ok")


def metric_columns(specs: Sequence[FlightSpec]) -> tuple[str, ...]:
    """The metric columns of a sweep of ``specs``: ``METRIC_COLUMNS``, and the mission's when one flies."""
    n_legs = max((len(s.scenario.mission.legs) for s in specs if s.scenario.mission is not None), default=0)
    missions = any(s.scenario.mission is not None for s in specs)
    return METRIC_COLUMNS + (mission_column_names(n_legs) if missions else ())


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


def flight_specs(spec: SweepSpec) -> tuple[dict[str, list[Any]], list[FlightSpec]]:
    """Every flight of ``spec``: the table's name columns and the engine's specs, in flight order.

    ``ParameterError`` when a value (a grid value or a draw) is outside its parameter's safe range.
    """
    check_spec(spec)
    values = flight_values(spec)
    names = list(values)
    settings = LiveSettings.from_table(spec.live)
    sup = settings.supervision
    specs: list[FlightSpec] = []
    for i in range(spec.n_flights):
        sc = scenario_of(spec, {name: values[name][i] for name in names})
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
    return values, specs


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


def _column(name: str, values: np.ndarray) -> pa.Array:
    if values.dtype == bool:
        return pa.array(values, type=pa.bool_())
    values = values.astype(np.float64)
    return pa.array(values, type=pa.float64(), mask=~np.isfinite(values))  # not settled / undefined -> null


def sweep_table(
    flights: np.ndarray,
    values: Mapping[str, Sequence[Any]],
    metrics: Mapping[str, np.ndarray],
    columns: Sequence[str] = METRIC_COLUMNS,
) -> pa.Table:
    """The table of the finished flights ``flights`` (indices into ``values`` and ``metrics`` rows)."""
    cols: dict[str, pa.Array] = {"flight": pa.array(flights, type=pa.int64())}
    for name, vals in values.items():
        picked = [vals[i] for i in flights]
        cols[name] = pa.array(
            picked, type=pa.string() if picked and isinstance(picked[0], str) else pa.float64()
        )
    for name in columns:
        cols[name] = _column(name, metrics[name][flights])
    return pa.table(cols)


@dataclass(frozen=True)
class SweepResult:
    folder: Path
    table: pa.Table
    spec: dict[str, Any]
    partial: bool


def run_sweep(
    spec: SweepSpec,
    engine: Engine,
    out: Path,
    on_progress: Callable[[int], None] | None = None,
    report: bool = True,
) -> SweepResult:
    """Fly every flight of ``spec`` on ``engine`` and write the table, the specification and the report.

    Ctrl-C (``KeyboardInterrupt``) stops after the chunks that have finished: they are written, the
    specification is marked ``"partial": true``, and the interrupt is raised again.
    """
    values, specs = flight_specs(spec)
    n = len(specs)
    columns = metric_columns(specs)
    metrics = {c: np.full(n, False) if c in ("ok", "mission.done") else np.full(n, np.nan) for c in columns}
    finished = np.zeros(n, dtype=bool)
    info = spec_json(spec, engine.describe())
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    interrupted: BaseException | None = None
    try:
        for indices, summary in run_all(engine, specs, on_progress):
            idx = np.asarray(indices)
            for c in columns:
                metrics[c][idx] = np.asarray(summary.columns[c])
            finished[idx] = True
    except KeyboardInterrupt as exc:
        interrupted = exc
    elapsed = time.monotonic() - started
    done = np.flatnonzero(finished)
    table = sweep_table(done, values, metrics, columns)
    simulated = float(sum(specs[i].scenario.duration for i in done))
    info.update(
        {
            "partial": interrupted is not None,
            "flights_done": int(done.size),
            "wall_s": round(elapsed, 3),
            "flights_per_s": round(done.size / elapsed, 2) if elapsed > 0 else None,
            "simulated_s_per_wall_s": round(simulated / elapsed, 1) if elapsed > 0 else None,
        }
    )
    pq.write_table(table, out / TABLE)
    (out / SPEC_FILE).write_text(json.dumps(info, indent=2) + "\n")
    if report and done.size:
        from app.batch.sweep_report import write_sweep_report

        write_sweep_report(out / REPORT, table, info)
    if interrupted is not None:
        raise interrupted
    return SweepResult(out, table, info, partial=False)


def read_sweep(folder: Path) -> tuple[dict[str, Any], pa.Table]:
    """``sweep.json`` and ``sweep.parquet`` of ``folder``; ``ConfigError`` when either is missing or bad."""
    try:
        info = json.loads((folder / SPEC_FILE).read_text())
        table = pq.read_table(folder / TABLE)
    except FileNotFoundError as exc:
        raise ConfigError(f"{folder} is not a sweep folder: {exc.filename} is missing") from None
    except (json.JSONDecodeError, pa.ArrowInvalid) as exc:
        raise ConfigError(f"{folder} holds a damaged sweep: {exc}") from None
    return info, table


def row_flight(folder: Path, row: int) -> tuple[FlightSpec, dict[str, Any], LiveSettings]:
    """The flight of table row ``row`` (its ``flight`` number) of the sweep in ``folder``, that row, and the
    station settings of the sweep (its ``[live]`` table, for flights with mocap faults).

    The scenario is rebuilt from the specification and the row's values exactly as the sweep built it, with
    the same per-flight seed, so flying it again gives the row's metrics.
    """
    info, table = read_sweep(folder)
    spec = spec_from_json(info)
    flights = table.column("flight").to_pylist()
    if row not in flights:
        raise ConfigError(
            f"{folder} has no row {row} (flights {min(flights, default=0)}-{max(flights, default=-1)})"
        )
    index = flights.index(row)
    record = {name: table.column(name)[index].as_py() for name in table.column_names}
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
