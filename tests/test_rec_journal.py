"""The flight recorder's journal: flushing, crash recovery (a real ``kill -9``), and the finished log."""

from __future__ import annotations

import datetime as dt
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from cli_process import run_cli

from app.errors import LogError
from app.recording.journal import (
    EVENTS_FILE,
    FLUSH_INTERVAL,
    JOURNAL_FILE,
    LOCK_FILE,
    JournalState,
    iter_batches,
    journal_state,
    read_header,
    recover,
)
from app.recording.logfile import read_log
from app.recording.recorder import FlightRecorder
from core.controllers.base import ControlOutput, Estimates, Measurement
from core.log_schema import CABLE_COLUMNS, LEG_COLUMN, NUMERIC_COLUMNS, TRUE_COLUMNS
from core.params import Gains

RATE = 240.0
KILL_AT = 2.6  # s of flight time (wall clock since started_at) when the kill -9 is sent
RECORDED_BEFORE_KILL = 2.0  # s of flight time on disk before the kill -9 may be sent
META = {"scenario": "synthetic", "controller": "adaptive", "source": "sim", "t0": 0.0, "started_at": "x"}


def tick(rec: FlightRecorder, i: int, gains: Gains, mode: str = "track") -> float:
    """Append tick ``i`` (at ``RATE`` Hz) whose values encode ``i``, so every row can be checked."""
    t = i / RATE
    q = (0.001 * i, -0.001 * i, -1.7, 0.01 * math.sin(t), 0.0)
    meas = Measurement(q, (0.1, 0.2, 0.3, 0.4, 0.5))
    out = ControlOutput((1.0, 2.0, float(i)), Estimates(0.07, 0.1, 0.2, 0.3))
    rec.append(t, meas, (0.5, -1.0, -1.7), out, mode, gains, None, 0.0761)
    return t


def journal_t(folder: Path) -> np.ndarray:
    """``t`` of every tick a separate reader finds in the journal right now."""
    batches = list(iter_batches(folder))
    if not batches:
        return np.array([])
    return np.concatenate([b.column(0).to_numpy() for b in batches])


def test_journal_holds_every_tick_older_than_the_flush_interval(tmp_path: Path) -> None:
    rec = FlightRecorder(with_truth=True, journal=tmp_path, metadata=META)
    gains = Gains()
    assert journal_state(tmp_path) is JournalState.LIVE
    assert read_header(tmp_path).metadata["scenario"] == "synthetic"  # on disk before the first tick
    for i in range(int(3.0 * RATE)):
        t = tick(rec, i, gains)
        if i % 37 == 0:
            on_disk = journal_t(tmp_path)
            # Every tick older than one flush interval (plus the tick in hand) is already on disk.
            must = int(np.count_nonzero(np.arange(i + 1) / RATE <= t - FLUSH_INTERVAL - 1.0 / RATE))
            assert on_disk.size >= must
            assert np.array_equal(on_disk, np.arange(on_disk.size) / RATE)
    rec.abort()


def test_a_stalled_loop_is_flushed_by_the_wall_clock(tmp_path: Path) -> None:
    rec = FlightRecorder(with_truth=False, journal=tmp_path, metadata=META, flush_interval=0.05)
    gains = Gains()
    tick(rec, 0, gains)
    tick(rec, 1, gains)
    time.sleep(0.08)  # the loop stalls: flight time hardly moves, but wall-clock time does
    tick(rec, 2, gains)
    assert journal_t(tmp_path).size == 3
    rec.abort()


def test_save_writes_every_tick_with_events_and_removes_the_journal(tmp_path: Path) -> None:
    rec = FlightRecorder(with_truth=True, journal=tmp_path, metadata=META)
    g0 = Gains()
    g1 = Gains(k_px=5.2)
    n = int(2.5 * RATE)
    for i in range(n):
        tick(rec, i, g0 if i < 200 else g1, "track" if i < 300 else "hold")
        if i == 100:
            rec.event(i / RATE, "disturbance", {"dgamma_x": 1.723, "note": math.nan})
    written = rec.save(tmp_path / "flight.parquet")
    assert written.rows == n and written.t_end == pytest.approx((n - 1) / RATE)
    assert not (tmp_path / JOURNAL_FILE).exists() and not (tmp_path / LOCK_FILE).exists()
    log = read_log(tmp_path)
    df = log.frame
    assert list(df.columns) == [*NUMERIC_COLUMNS, "mode", *TRUE_COLUMNS, *CABLE_COLUMNS, LEG_COLUMN]
    assert (df[LEG_COLUMN] == 0).all()  # no mission: no leg
    assert np.array_equal(df["t"].to_numpy(), np.arange(n) / RATE)
    assert np.array_equal(df["f_z"].to_numpy(), np.arange(n, dtype=float))
    assert (df["gain_k_px"].iloc[:200] == 4.9).all() and (df["gain_k_px"].iloc[200:] == 5.2).all()
    assert (df["true_x"] == df["x"]).all()  # no separate truth: the measurement is the truth
    meta = log.metadata
    assert meta["recovered"] is False and meta["rows"] == n and meta["scenario"] == "synthetic"
    kinds = [(e["kind"], e["t"]) for e in meta["events"]]
    assert kinds == [("disturbance", 100 / RATE), ("gain_change", 200 / RATE), ("mode_change", 300 / RATE)]
    assert meta["events"][0]["details"] == {"dgamma_x": 1.723, "note": None}  # strict JSON
    assert meta["events"][1]["details"] == {"changed": {"k_px": [4.9, 5.2]}}
    assert meta["events"][2]["details"] == {"from": "track", "to": "hold"}
    # The in-memory recorder gives the same table.
    mem = FlightRecorder(with_truth=True)
    for i in range(n):
        tick(mem, i, g0 if i < 200 else g1, "track" if i < 300 else "hold")
    assert mem.frame().equals(rec.frame())
    mem.save(tmp_path / "memory.parquet", META)
    assert read_log(tmp_path / "memory.parquet").frame.equals(df)
    assert pq.ParquetFile(tmp_path / "flight.parquet").metadata.num_row_groups == 1


def test_recover_keeps_every_complete_batch_of_a_cut_journal(tmp_path: Path) -> None:
    source = tmp_path / "source"
    rec = FlightRecorder(with_truth=True, journal=source, metadata=META)
    gains = Gains()
    for i in range(int(2.0 * RATE)):
        tick(rec, i, gains)
        if i == 50:
            rec.event(i / RATE, "operator", {"action": "hold"})
    rec.abort()
    assert journal_state(source) is JournalState.STALE
    data = (source / JOURNAL_FILE).read_bytes()
    events = (source / EVENTS_FILE).read_bytes()
    complete = journal_t(source)
    sizes = [b.num_rows for b in iter_batches(source)]
    assert len(sizes) >= 7
    for k, cut in enumerate((len(data), len(data) - 8 - 5, len(data) * 2 // 3, len(data) // 3)):
        folder = tmp_path / f"cut{k}"
        folder.mkdir()
        (folder / JOURNAL_FILE).write_bytes(data[:cut])
        (folder / EVENTS_FILE).write_bytes(events + b'{"t": 1.0, "kind": "cut in ha')  # a torn last line
        kept = journal_t(folder)
        assert np.array_equal(kept, complete[: kept.size])  # a prefix, no garbage
        result = recover(folder)
        assert result.action == "recovered" and result.rows == kept.size
        log = read_log(folder)
        assert log.metadata["recovered"] is True
        assert np.array_equal(log.frame["t"].to_numpy(), kept)
        assert [e["kind"] for e in log.metadata["events"]] == ["operator"]
        assert not (folder / JOURNAL_FILE).exists()
    # Cutting into the last batch (before the 8-byte end-of-stream marker) loses only that batch.
    assert read_log(tmp_path / "cut1").frame.shape[0] == sum(sizes[:-1])


def test_a_live_journal_is_left_alone(tmp_path: Path) -> None:
    rec = FlightRecorder(with_truth=False, journal=tmp_path, metadata=META)
    tick(rec, 0, Gains())
    rec.flush()
    with pytest.raises(LogError, match="still being recorded"):
        recover(tmp_path)
    with pytest.raises(LogError, match="being recorded"):
        FlightRecorder(with_truth=False, journal=tmp_path, metadata=META)
    rec.abort()
    with pytest.raises(LogError, match="interrupted flight"):
        FlightRecorder(with_truth=False, journal=tmp_path, metadata=META)
    assert recover(tmp_path).action == "recovered"


def test_a_journal_killed_before_its_first_tick_is_removed(tmp_path: Path) -> None:
    (tmp_path / JOURNAL_FILE).write_bytes(b"")
    assert recover(tmp_path).action == "empty"
    assert not (tmp_path / JOURNAL_FILE).exists() and not (tmp_path / "flight.parquet").exists()
    rec = FlightRecorder(with_truth=False, journal=tmp_path, metadata=META)  # schema only, no tick
    rec.abort()
    assert recover(tmp_path).action == "empty"


def recorded_until(folder: Path) -> float:
    """The last tick's ``t`` (s) in the intact batches of a live journal; -inf before the first batch."""
    last = -math.inf
    for batch in iter_batches(folder):
        last = float(batch.column("t")[-1].as_py())
    return last


@pytest.mark.parametrize("how", ["recover-command", "next-start"])
def test_kill_9_mid_flight_loses_at_most_one_second(tmp_path: Path, how: str) -> None:
    """A real ``swingfree fly --realtime`` killed with SIGKILL; the flight time it had reached is bounded above
    by the wall time between the log's ``started_at`` (t = 0) and the moment the process was dead."""
    # Outside the library (./flights) the start-up check does not see it: only 'swingfree recover' does.
    folder = tmp_path / ("flights" if how == "next-start" else "elsewhere") / "f1"
    child = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.cli",
            "fly",
            "--case",
            "1",
            "--duration",
            "30",
            "--realtime",
            "--out",
            str(folder),
        ],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        # Wait for the journal's header (t = 0 is its started_at), then kill at a flight time chosen by the
        # wall clock, not by what reached the disk (that would aim the kill just after a flush).
        deadline = time.monotonic() + 30
        while not (folder / JOURNAL_FILE).exists() or (folder / JOURNAL_FILE).stat().st_size == 0:
            assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
            assert time.monotonic() < deadline, "no journal within 30 s"
            time.sleep(0.02)
        started = dt.datetime.fromisoformat(read_header(folder).metadata["started_at"]).timestamp()
        # A loaded machine can pace the flight behind the wall clock: first wait until the journal on disk
        # has reached RECORDED_BEFORE_KILL of flight time (an event, not a race with the clock), then aim.
        while recorded_until(folder) < RECORDED_BEFORE_KILL:
            assert child.poll() is None, child.stderr.read().decode() if child.stderr else ""
            assert time.monotonic() < deadline + 60, "the journal did not reach 2 s of flight in 90 s"
            time.sleep(0.02)
        time.sleep(max(0.0, started + KILL_AT - time.time()))
        assert child.poll() is None
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
        dead_at = time.time()  # the child was dead by now: an upper bound on when it stopped flying
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    assert not (folder / "flight.parquet").exists()

    if how == "recover-command":
        r = run_cli("recover", str(folder), "--no-report", cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        assert "recovered" in r.stdout
    else:
        r = run_cli("flights", "--json", cwd=tmp_path)  # any command: the start-up check recovers it
        assert r.returncode == 0, r.stderr
        assert "recovered" in r.stderr
        listed = json.loads(r.stdout)
        assert [(f["folder"], f["status"], f["recovered"]) for f in listed] == [("f1", "recovered", True)]
        assert (folder / "metrics.json").exists() and (folder / "report.html").exists()

    log = read_log(folder)
    assert log.metadata["recovered"] is True and log.metadata["scenario"] == "case1"
    t = log.frame["t"].to_numpy()
    # Pacing holds a tick until 2 ms before its time; started_at is truncated to the millisecond.
    reached = dead_at - started + 0.003
    lost = reached - t[-1]
    print(
        f"\nkill -9 at flight time <= {reached:.3f} s; last recorded tick t = {t[-1]:.3f} s; lost <= {lost:.3f} s"
    )
    assert t[-1] >= RECORDED_BEFORE_KILL and t[-1] < 29.0  # killed mid-flight
    assert lost >= 0.0  # the bound is honest: nothing recorded after the kill
    assert lost <= 1.0
    assert np.allclose(np.diff(t), 1e-3)  # every tick up to the last one is there, no gap
    assert not (folder / JOURNAL_FILE).exists()
