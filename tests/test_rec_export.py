"""``swingfree export``: CSV with every column, and MCAP whose JSON channels an MCAP reader can walk."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from cli_process import run_cli, run_cli_in_process
from mcap.reader import make_reader

from app.commands.fly import start_recorder, write_flight
from app.recording.flight_result import flight_metadata
from app.recording.logfile import read_log
from app.sim.headless import fly_sim
from core.log_schema import GAIN_COLUMNS
from core.scenarios import case


@pytest.fixture(scope="module")
def lqr_flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A case-4 LQR flight at 200 Hz: NaN estimates (no adaptation) and one disturbance event."""
    folder = tmp_path_factory.mktemp("exp") / "c4"
    sc = dataclasses.replace(case(4), duration=21.0, control_rate=200.0, physics_rate=200.0)
    result = fly_sim(sc, "lqr", start_recorder(folder, flight_metadata(sc, "lqr", "sim")))
    write_flight(folder, result, "lqr", report=False)
    return folder


def test_csv_has_every_column_and_value(lqr_flight: Path, tmp_path: Path) -> None:
    r = run_cli("export", str(lqr_flight), "--format", "csv", "--out", str(tmp_path / "f.csv"), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    csv = pd.read_csv(tmp_path / "f.csv")
    log = read_log(lqr_flight).frame
    assert list(csv.columns) == list(log.columns)
    for col in log.columns:
        if col == "mode":
            assert (csv[col] == log[col]).all()
        else:
            assert np.allclose(csv[col], log[col], equal_nan=True, rtol=1e-12, atol=0), col


def test_mcap_has_json_channels_with_every_tick(lqr_flight: Path, tmp_path: Path) -> None:
    # In this process: export's real process is the CSV test's.
    r = run_cli_in_process("export", str(lqr_flight / "flight.parquet"), "--format", "mcap", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = lqr_flight / "flight.mcap"
    log = read_log(lqr_flight)
    frame = log.frame
    started = dt.datetime.fromisoformat(log.metadata["started_at"]).timestamp()
    with out.open("rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        json_topics = {"/swingfree/tick", "/swingfree/gains", "/swingfree/events", "/swingfree/flight"}
        foxglove = {"/swingfree/quad1/scene", "/tf", "/swingfree/quad1/events", "/swingfree/quad1/state"}
        assert set(topics) == json_topics | foxglove  # the Foxglove channels: tests/test_foxglove_export.py
        assert all(topics[t].message_encoding == "json" for t in json_topics)
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in topics.values()}
        assert schemas["/tf"] == "foxglove.FrameTransforms" and topics["/tf"].message_encoding == "protobuf"
        tf_count = summary.statistics.channel_message_counts[topics["/tf"].id]
        by_topic: dict[str, list] = {t: [] for t in json_topics}
        for _schema, channel, message in reader.iter_messages(
            topics=sorted(json_topics), log_time_order=True
        ):
            by_topic[channel.topic].append((message.log_time, json.loads(message.data)))
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    ticks = by_topic["/swingfree/tick"]
    assert len(ticks) == len(frame)
    assert [m["t"] for _, m in ticks] == frame["t"].tolist()
    assert ticks[100][1]["x"] == frame["x"].iloc[100] and ticks[100][1]["mode"] == "track"
    assert ticks[0][1]["mp_hat"] is None  # NaN (LQR) is null: strict JSON
    assert not any(g in ticks[0][1] for g in GAIN_COLUMNS)
    assert abs(ticks[0][0] / 1e9 - started) < 1e-3
    assert abs((ticks[-1][0] - ticks[0][0]) / 1e9 - frame["t"].iloc[-1]) < 1e-6
    assert [m["kind"] for _, m in by_topic["/swingfree/events"]] == ["disturbance"]
    assert by_topic["/swingfree/events"][0][1]["t"] == pytest.approx(19.5)
    gains = by_topic["/swingfree/gains"]
    assert len(gains) == 1 and gains[0][1]["gains"]["k_px"] == 4.9
    assert by_topic["/swingfree/flight"][0][1]["scenario"] == "case4"
    assert json.loads(metadata["swingfree"]["controller"]) == "lqr"
    assert tf_count == len(range(0, len(frame), 4))  # 50 Hz of a 200 Hz log, one message of two frames each
