"""Flights of any length in bounded memory (issue 27): the compiled flights resume from their state record,
so a flight flown in chunks flies the ticks of the flight flown in one go, bit for bit, and its log is
written chunk by chunk with the columns, types, metadata and row groups of the whole-flight log; its
metrics (the kernel's one pass) equal those computed from the log; the report of a long log reads a
decimated copy; a log the disk cannot hold is refused before the flight."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from app.cli import main
from app.commands.fly import save_engine_flight
from app.recording import library, log_writer
from app.recording.log_writer import LogWriter
from app.recording.logfile import read_log, read_log_decimated
from app.sim.headless import EngineEvents, fly_engine
from app.sim.long_flight import write_compiled_flight
from app.station.settings import LiveSettings
from app.station.sim_port import fly_supervised_compiled, write_supervised_compiled
from core.compiled_flight import CompiledFlight
from core.engine import FlightSpec, run_flight
from core.metrics import AXES, THRESHOLDS, compute_metrics
from core.scenarios import Disturbance, apply_overrides, case

STARTED = "2025-01-01T00:00:00.000+00:00"

FLIGHTS: dict[str, FlightSpec] = {
    # the plain flight: the paper's model, a disturbance at 19.5 s
    "case4-paper/lqr": FlightSpec(
        apply_overrides(case(4), {"scenario.duration": 21.0, "scenario.limits": "paper"}), "lqr"
    ),
    # wind and turbulence: the series is drawn once and read by every chunk
    "case2-lag-wind-paper": FlightSpec(
        apply_overrides(
            case(2),
            {
                "scenario.duration": 4.0,
                "scenario.plant_model": "attitude",
                "scenario.limits": "paper",
                "scenario.wind": "1.5,0,0",
                "scenario.turbulence": "light",
            },
        ),
        "adaptive",
        seed=3,
    ),
    # the station on the true state (what `fly` flies by default)
    "case1-station": FlightSpec(
        apply_overrides(case(1), {"scenario.duration": 6.0}), "adaptive", station=True
    ),
    # mocap faults: frames in flight, the gate and the estimator carried across chunks, mid-loss too
    "faults": FlightSpec(
        apply_overrides(
            case(1),
            {
                "scenario.duration": 6.0,
                "scenario.mocap_loss": "2:0.5",
                "scenario.payload_loss": "3:1",
                "scenario.mocap_noise": 0.002,
                "scenario.mocap_latency": 0.01,
            },
        ),
        "adaptive",
        seed=2,
    ),
    # a mission: its phases and legs across chunks (floor to floor, a hybrid cable)
    "floor-mission": FlightSpec(apply_overrides(case("floor"), {"scenario.duration": 25.0}), "adaptive"),
}

FIELDS = ("t", "q", "dq", "target", "force", "estimates", "tilt", "at_limit", "tension", "slack")


def _joined(parts: list[Any], name: str) -> np.ndarray:
    return np.concatenate([getattr(p, name) for p in parts])


@pytest.mark.parametrize("name", list(FLIGHTS))
@pytest.mark.parametrize("chunk", [7, 977, 2250])
def test_a_flight_flown_in_chunks_flies_the_whole_flights_ticks_bit_for_bit(name: str, chunk: int) -> None:
    # 2250 ticks end the first chunk inside the mocap loss (2.0 to 2.5 s); 977 split the mission's phases.
    spec = FLIGHTS[name]
    whole = run_flight(spec)
    flight = CompiledFlight(spec, chunk)
    parts = [flight.arrays(ticks) for ticks in flight.chunks()]
    assert flight.done and len(parts) == math.ceil(whole.t.size / chunk)
    assert max(p.t.size for p in parts) <= chunk
    for field in (*FIELDS, "true_q", "true_dq", "leg"):
        ours = getattr(whole, field)
        if ours is not None:
            assert np.array_equal(_joined(parts, field), ours, equal_nan=ours.dtype.kind == "f"), field
    if whole.modes is not None:
        assert [m for p in parts for m in (p.modes or ())] == list(whole.modes)
    last = flight.arrays(flight.next_chunk())  # done: no ticks, the flight's summary
    assert last.t.size == 0
    assert repr(last.summary) == repr(whole.summary)  # NaN-aware, bit for bit
    assert last.sanitized_ticks == whole.sanitized_ticks and last.mission == whole.mission
    # The events gathered chunk by chunk are those of the whole record.
    events = EngineEvents(spec.scenario)
    for p in parts:
        events.add(p)
    at_once = EngineEvents(spec.scenario)
    at_once.add(whole)
    assert events.events() == at_once.events()


@pytest.mark.parametrize("name", list(FLIGHTS))
def test_the_kernels_one_pass_metrics_are_those_of_the_log(name: str) -> None:
    spec = FLIGHTS[name]
    flight = CompiledFlight(spec, 1000)
    parts = [flight.arrays(ticks) for ticks in flight.chunks()]
    log = {
        "t": _joined(parts, "t"),
        **{a: _joined(parts, "q")[:, k] for k, a in enumerate(AXES)},
        **{c: _joined(parts, "target")[:, k] for k, c in enumerate(("x_d", "y_d", "z_d"))},
        "mp_hat": _joined(parts, "estimates")[:, 0],
    }
    ref = compute_metrics(log, t0=spec.scenario.t0)
    got = flight.metrics(THRESHOLDS)
    assert _close(got, ref), (got, ref)


def _close(a: Any, b: Any, tol: float = 1e-9) -> bool:
    """Equal, floats to ``tol`` (relative above 1), NaN equal to NaN."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], tol) for k in a)
    if isinstance(a, float) and isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or abs(a - b) <= tol * max(1.0, abs(b))
    return a == b


def _log(folder: Path) -> tuple[pa.Table, dict[str, Any], pq.FileMetaData]:
    path = folder / "flight.parquet"
    table = pq.read_table(path)
    return table, json.loads(table.schema.metadata[b"swingfree"]), pq.ParquetFile(path).metadata


def _same_logs(ours: Path, theirs: Path) -> None:
    a, meta_a, file_a = _log(ours)
    b, meta_b, file_b = _log(theirs)
    assert a.schema.equals(b.schema, check_metadata=True)  # columns, types and the metadata object
    assert a.num_rows == b.num_rows
    for name in a.column_names:  # NaN equal to NaN (the LQR's estimates)
        ours, theirs = a[name].to_numpy(zero_copy_only=False), b[name].to_numpy(zero_copy_only=False)
        assert np.array_equal(ours, theirs, equal_nan=ours.dtype.kind == "f"), name
    assert meta_a == meta_b
    assert [file_a.row_group(g).num_rows for g in range(file_a.num_row_groups)] == [
        file_b.row_group(g).num_rows for g in range(file_b.num_row_groups)
    ]
    assert file_a.metadata == file_b.metadata  # the footer's key-value metadata (with ARROW:schema)


def test_the_station_log_written_chunk_by_chunk_is_the_whole_flights(tmp_path: Path) -> None:
    # Case 4 (a disturbance) on the station: its start, failsafe and disturbance events and its counters.
    sc = apply_overrides(case(4), {"scenario.duration": 21.0})
    whole = fly_supervised_compiled(sc, "lqr", LiveSettings(), STARTED)
    assert whole is not None
    save_engine_flight(tmp_path / "whole", whole, report=False)
    written = write_supervised_compiled(
        tmp_path / "chunked", sc, "lqr", LiveSettings(), STARTED, report=False, chunk_ticks=4999
    )
    assert written is not None and written.log.rows == 21001
    _same_logs(tmp_path / "chunked", tmp_path / "whole")
    meta = _log(tmp_path / "chunked")[1]
    assert [e["kind"] for e in meta["events"]] == ["start", "failsafe", "disturbance"]
    assert meta["live"]["counters"]["cmd_sent"] == 21001
    # A short log's metrics.json is computed from the log, as ever: the same file either way.
    assert (tmp_path / "chunked" / "metrics.json").read_text() == (
        tmp_path / "whole" / "metrics.json"
    ).read_text()


def test_the_plain_log_written_chunk_by_chunk_is_the_whole_flights(tmp_path: Path) -> None:
    sc = FLIGHTS["case4-paper/lqr"].scenario
    save_engine_flight(tmp_path / "whole", fly_engine(sc, "lqr", STARTED), report=False)
    write_compiled_flight(tmp_path / "chunked", sc, "lqr", started_at=STARTED, report=False, chunk_ticks=3000)
    _same_logs(tmp_path / "chunked", tmp_path / "whole")
    events = _log(tmp_path / "chunked")[1]["events"]
    assert [(e["kind"], e["t"]) for e in events] == [("disturbance", 19.5)]


def test_a_flight_the_supervision_acts_on_leaves_nothing_and_goes_to_the_station(tmp_path: Path) -> None:
    # A 6 rad/s kick at 2 s swings the payload past the swing limit: the chunk where it does says no.
    sc = dataclasses.replace(
        apply_overrides(case(1), {"scenario.duration": 5.0}), disturbance=Disturbance(2.0, 6.0, 0.0)
    )
    folder = tmp_path / "kicked"
    assert write_supervised_compiled(folder, sc, "adaptive", LiveSettings(), chunk_ticks=1000) is None
    assert list(folder.iterdir()) == []  # no log, no temporary file: the station's journal goes here


def test_a_long_log_gets_the_kernels_metrics_and_a_decimated_report(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # "Long" made short: more than 2000 ticks is not read whole; row groups of 1000 ticks.
    monkeypatch.setattr(library, "REPORT_ROWS", 2000)
    monkeypatch.setattr(log_writer, "ROW_GROUP_ROWS", 1000)
    sc = apply_overrides(case(1), {"scenario.duration": 12.0})
    written = write_supervised_compiled(tmp_path / "f", sc, "adaptive", LiveSettings(), chunk_ticks=2500)
    assert written is not None
    on_disk = json.loads((tmp_path / "f" / "metrics.json").read_text())
    log = read_log(tmp_path / "f")
    ref = compute_metrics(log.frame, t0=sc.t0)
    ref.update(controller="adaptive", scenario=sc.name, true_m_p=sc.plant.m_p)
    assert _close(on_disk, ref)
    assert pq.ParquetFile(tmp_path / "f" / "flight.parquet").metadata.num_row_groups > 10
    short = read_log_decimated(tmp_path / "f", 2000)
    assert 1000 < len(short.frame) <= 2000 and short.stride == 7 and short.rows == 12001
    t = short.frame["t"].to_numpy()
    assert t[0] == 0.0 and t[-1] == pytest.approx(12.0) and np.allclose(np.diff(t)[:-1], 0.007)
    page = (tmp_path / "f" / "report.html").read_text()
    assert "every 7th tick" in page and "12001" in page
    # Read whole below the limit.
    assert read_log_decimated(tmp_path / "f", 20_000).stride == 1


def test_fly_without_a_report_writes_none(tmp_path: Path) -> None:
    out = tmp_path / "f"
    assert main(["fly", "--duration", "2", "--no-report", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["flight.parquet", "metrics.json"]


def test_a_flight_the_disk_cannot_hold_is_refused_up_front(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real = log_writer.shutil.disk_usage
    free = 500 * 2**20  # 500 MiB free: a few hours at 1 kHz, not ten

    def usage(path: Any) -> Any:
        total, used, _ = real(path)
        return type(real(path))(total, used, free)

    monkeypatch.setattr(log_writer.shutil, "disk_usage", usage)
    out = tmp_path / "long"
    assert main(["fly", "--case", "1", "--duration", "36000", "--no-report", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "needs about" in err[0] and "0.49 GiB free" in err[0], err
    assert not out.exists()  # refused before anything flew or was written
    assert main(["fly", "--case", "1", "--duration", "1", "--no-report", "--out", str(out)]) == 0


def test_the_log_writer_writes_the_footer_a_writer_that_knew_the_metadata_writes(tmp_path: Path) -> None:
    schema = pa.schema(
        [pa.field("t", pa.float64()), pa.field("mode", pa.string()), pa.field("leg", pa.int16())]
    )
    batch = pa.RecordBatch.from_arrays(
        [pa.array([0.0, 0.001]), pa.array(["track", "hold"]), pa.array([0, 1], type=pa.int16())],
        schema=schema,
    )
    writer = LogWriter(tmp_path / "a.parquet", schema)
    writer.write(batch)
    writer.close({"version": 1}, [], recovered=False)
    meta = {"version": 1, "events": [], "recovered": False, "rows": 2, "t_end": 0.001}
    known = schema.with_metadata({"swingfree": json.dumps(meta)})
    with pq.ParquetWriter(tmp_path / "b.parquet", known, use_dictionary=["mode", "leg"]) as ref:
        ref.write_table(pa.Table.from_batches([batch]))
    a, b = pq.ParquetFile(tmp_path / "a.parquet"), pq.ParquetFile(tmp_path / "b.parquet")
    assert a.metadata.metadata == b.metadata.metadata
    assert a.schema_arrow.equals(b.schema_arrow, check_metadata=True)
    assert pq.read_table(tmp_path / "a.parquet").equals(pq.read_table(tmp_path / "b.parquet"))
    assert not (tmp_path / "a.parquet.tmp").exists()


@pytest.mark.parametrize("name", ["station", "floor-mission", "landed-at-the-end"])
def test_a_long_log_without_the_flights_metrics_is_measured_a_row_group_at_a_time(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str
) -> None:
    # A paced or live flight's long log (no kernel accumulators to hand): "long" made short as above, the
    # metrics from one pass over its row groups equal the whole log's (compute_metrics, leg_metrics).
    monkeypatch.setattr(library, "REPORT_ROWS", 2000)
    monkeypatch.setattr(log_writer, "ROW_GROUP_ROWS", 1000)
    floor = name == "floor-mission"
    sc = apply_overrides(case("floor" if floor else 1), {"scenario.duration": 25.0 if floor else 12.0})
    folder = tmp_path / "f"
    args = ["fly", "--case", "floor" if floor else "1", "--duration", str(sc.duration), "--no-report"]
    assert main([*args, "--out", str(folder)]) == 0
    table = pq.read_table(folder / "flight.parquet")
    meta = json.loads(table.schema.metadata[b"swingfree"])
    if name == "landed-at-the-end":  # a live flight that ended with the station's own landing
        meta["metrics_until"] = 9.25
    table = table.replace_schema_metadata({b"swingfree": json.dumps(meta).encode()})
    pq.write_table(table, folder / "flight.parquet", row_group_size=1000)
    (folder / "metrics.json").unlink()
    flown = {"controller": "adaptive", "scenario": sc.name}

    def whole(*args: Any, **kwargs: Any) -> Any:
        raise AssertionError("the long log was read whole")

    monkeypatch.setattr(library, "read_log", whole)
    got = library.finish_flight(folder, flown, report=False)
    ref = library._log_metrics(read_log(folder), flown)
    assert pq.ParquetFile(folder / "flight.parquet").metadata.num_row_groups > 10
    assert _close(got, ref), (got, ref)
    assert _close(json.loads((folder / "metrics.json").read_text()), ref)
    assert ("legs" in got) == floor and (not floor or len(got["legs"]) >= 1)
    if name == "landed-at-the-end":  # the tail is the last 10 s before the landing, not of the log
        assert (
            got["axes"]["x"]["tail"] != compute_metrics(read_log(folder).frame, t0=sc.t0)["axes"]["x"]["tail"]
        )
