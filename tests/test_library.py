"""The flight library: folders named by time, scenario and controller; ``swingfree flights`` lists them."""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path

import pytest
from cli_process import run_cli, run_cli_in_process

from app.errors import ConfigError
from app.recording.journal import JOURNAL_FILE
from app.recording.library import flight_folder, flights_root, list_flights, recover_on_start
from app.recording.recorder import FlightRecorder
from core.metrics import AXES


def test_folder_names_are_utc_time_scenario_controller_and_unique(tmp_path: Path) -> None:
    now = dt.datetime(2026, 3, 4, 5, 6, 7, tzinfo=dt.UTC)
    first = flight_folder(tmp_path, "case1", "lqr", now)
    assert first.name == "20260304T050607Z_case1_lqr"
    first.mkdir()
    second = flight_folder(tmp_path, "case1", "lqr", now)
    assert second.name == "20260304T050607Z_case1_lqr-2"


def test_root_is_the_option_then_the_config_key_then_flights(tmp_path: Path) -> None:
    cfg = tmp_path / "sf.toml"
    cfg.write_text('flights = "/data/lab-flights"\n')
    assert flights_root(argparse.Namespace(flights="/x", config=str(cfg))) == Path("/x")
    assert flights_root(argparse.Namespace(flights=None, config=str(cfg))) == Path("/data/lab-flights")
    assert flights_root(argparse.Namespace(flights=None, config=None)) == Path("flights")
    cfg.write_text("flights = 3\n")
    with pytest.raises(ConfigError, match="flights"):
        flights_root(argparse.Namespace(flights=None, config=str(cfg)))


def test_flights_lists_what_was_flown(tmp_path: Path) -> None:
    cfg = tmp_path / "sf.toml"
    cfg.write_text('flights = "lab"\n')
    for controller in ("adaptive", "lqr"):
        run = run_cli if controller == "adaptive" else run_cli_in_process  # one real process is enough
        r = run(
            "fly",
            "--controller",
            controller,
            "--duration",
            "8",
            "--config",
            str(cfg),
            "--no-report",
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
    folders = sorted((tmp_path / "lab").iterdir())
    assert [f.name.split("_", 1)[1] for f in folders] == ["case1_adaptive", "case1_lqr"]
    r = run_cli("flights", "--json", "--config", str(cfg), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    listed = json.loads(r.stdout)
    assert [(f["scenario"], f["controller"], f["source"], f["status"]) for f in listed] == [
        ("case1", "adaptive", "sim", "ok"),
        ("case1", "lqr", "sim", "ok"),
    ]
    for entry, folder in zip(listed, folders, strict=True):
        metrics = json.loads((folder / "metrics.json").read_text())
        assert entry["folder"] == folder.name
        assert entry["duration"] == pytest.approx(8.0)
        assert entry["T_a"] == {a: metrics["axes"][a]["T_a"] for a in AXES}
        assert entry["started_at"].startswith(folder.name[:4])
    assert listed[0]["started_at"] <= listed[1]["started_at"]
    # The plain table says the same, with "not settled" where T_a is null.
    r = run_cli_in_process("flights", "--flights", str(tmp_path / "lab"), cwd=tmp_path)
    assert r.returncode == 0 and "2 flight(s)" in r.stdout
    rows = r.stdout.splitlines()[2:]
    assert len(rows) == 2 and "case1" in rows[0] and "adaptive" in rows[0] and "lqr" in rows[1]
    if any(v is None for v in listed[0]["T_a"].values()):
        assert "not settled" in rows[0]
    r = run_cli_in_process("flights", "--flights", str(tmp_path / "empty"), cwd=tmp_path)
    assert r.returncode == 0 and "no flights" in r.stdout


def test_a_broken_flight_is_listed_not_fatal(tmp_path: Path) -> None:
    bad = tmp_path / "20260101T000000Z_case1_lqr"
    bad.mkdir()
    (bad / "flight.parquet").write_bytes(b"PAR1 garbage")
    listed = list_flights(tmp_path)
    assert len(listed) == 1 and listed[0].status.startswith("unreadable")


def test_start_up_recovers_interrupted_flights_but_not_live_ones(tmp_path: Path) -> None:
    from core.controllers.base import ControlOutput, Estimates, Measurement
    from core.params import Gains

    def journal(folder: Path) -> FlightRecorder:
        rec = FlightRecorder(
            with_truth=False, journal=folder, metadata={"scenario": "case1", "controller": "lqr", "t0": 0.0}
        )
        for i in range(800):
            rec.append(
                i / 250,
                Measurement((0, 0, 0, 0, 0), (0, 0, 0, 0, 0)),
                (0, 0, 0),
                ControlOutput((0, 0, 10), Estimates(0, 0, 0, 0)),
                "track",
                Gains(),
            )
        rec.flush()
        return rec

    live = journal(tmp_path / "live")
    dead = journal(tmp_path / "dead")
    dead.abort()
    args = argparse.Namespace(flights=str(tmp_path), config=None)
    lines = recover_on_start(args)
    assert len(lines) == 1 and "dead" in lines[0] and "recovered 800 control ticks" in lines[0]
    assert (tmp_path / "dead" / "flight.parquet").exists() and not (tmp_path / "dead" / JOURNAL_FILE).exists()
    assert (tmp_path / "live" / JOURNAL_FILE).exists() and not (tmp_path / "live" / "flight.parquet").exists()
    status = {s.folder: s.status for s in list_flights(tmp_path)}
    assert status == {"dead": "recovered", "live": "recording"}
    assert recover_on_start(args) == []  # nothing left to do: one directory listing
    live.abort()
