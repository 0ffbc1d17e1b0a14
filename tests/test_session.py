"""The ground station's control loop thread (app/station/sim_session.py): flights, live gains, refusals, pacing, saving."""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from app.recording.flight_result import FlightResult
from app.recording.library import flight_folder
from app.recording.recorder import FlightRecorder
from app.recording.writing import write_flight
from app.sim.headless import fly_sim
from app.station.session_requests import KICK, SPEEDS
from app.station.settings import LiveSettings
from app.station.sim_port import fly_station
from app.station.sim_session import Session
from app.station.views import Snapshot
from core.params import Gains
from core.scenarios import case


def _write(folder: Path, result: FlightResult, controller: str) -> dict[str, Any]:
    return write_flight(folder, result, controller, report=False)


@pytest.fixture
def session(tmp_path: Path) -> Iterator[Session]:
    s = Session(tmp_path, _write, flight_folder, speed="as fast as possible")
    s.run_in_thread()
    yield s
    s.close()


def wait_for(pred: Callable[[Snapshot], bool], s: Session, timeout: float = 120.0) -> Snapshot:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        snap = s.snapshot()
        if pred(snap):
            return snap
        time.sleep(0.01)
    raise AssertionError(
        f"timed out; last snapshot: phase={s.snapshot().phase} message={s.snapshot().message!r}"
    )


def saved(n: int) -> Callable[[Snapshot], bool]:
    return lambda v: v.last is not None and v.last.flight == n and v.saving == 0


def read_log(folder: Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    path = folder / "flight.parquet"
    meta = json.loads(pq.read_schema(path).metadata[b"swingfree"])
    return pd.read_parquet(path), meta


def test_a_session_flight_is_the_reference_flight(session: Session) -> None:
    """The loop thread flies the same ticks as the headless flights: the station on the simulated plant
    (mocap and estimator as live) for a supervised flight, ``fly_sim`` for the paper's model."""
    sc = dataclasses.replace(case(1), duration=2.0)
    paper = dataclasses.replace(sc, limits="paper")
    for n, flown in enumerate((sc, paper), start=1):
        session.prepare(flown, "adaptive")
        session.start_flight()
        snap = wait_for(saved(n), session)
        assert snap.phase == "finished" and snap.last is not None and snap.last.metrics is not None
        df, meta = read_log(snap.last.folder)
        if flown.limits == "vehicle":
            rec = FlightRecorder(with_truth=True)
            fly_station(flown, "adaptive", LiveSettings(), rec, mocap=True)
            ref = rec.frame()
            assert meta["live"]["settings"]["max_tilt_rad"] == LiveSettings().supervision.max_tilt_rad
        else:
            ref = fly_sim(flown, "adaptive").recorder.frame()
        assert len(df) == len(ref) == 2001
        cols = ("x", "y", "z", "gamma_x", "gamma_y", "f_x", "f_z", "mp_hat", "true_m_p", "true_x", "tension")
        for col in cols:
            np.testing.assert_allclose(df[col].to_numpy(), ref[col].to_numpy(), rtol=0, atol=1e-12)
        assert np.all(np.isfinite(df["tension"])), flown.limits  # the cable's state is recorded in both
        assert list(df["mode"]) == list(ref["mode"]) and list(df["slack"]) == list(ref["slack"])
        assert meta["ended"] == "complete" and meta["source"] == "sim" and meta["scenario"] == "case1"
        assert snap.last.metrics["scenario"] == "case1"


def test_live_gain_change_reaches_the_next_tick_and_the_log(session: Session) -> None:
    session.prepare(dataclasses.replace(case(1), duration=600.0), "adaptive")
    session.start_flight()
    wait_for(lambda v: v.t > 0.5, session)
    session.set_gains({"k_px": 6.25})
    snap = wait_for(lambda v: v.gains.k_px == 6.25, session)
    t_applied = snap.t
    session.stop_flight()
    snap = wait_for(saved(1), session)
    assert snap.last is not None
    df, meta = read_log(snap.last.folder)
    k = df["gain_k_px"].to_numpy()
    switch = int(np.argmax(k == 6.25))
    assert k[0] == 4.9 and np.all(k[:switch] == 4.9) and np.all(k[switch:] == 6.25)
    assert 0.5 < df["t"].iloc[switch] <= t_applied + 1e-9
    changes = [e for e in meta["events"] if e["kind"] == "gain_change"]
    assert changes and changes[0]["details"]["changed"]["k_px"] == [4.9, 6.25]
    assert meta["ended"] == "operator stop"


def test_out_of_range_and_barrier_breaking_gains_are_refused(session: Session) -> None:
    session.set_gains({"k_px": 0.0})
    snap = wait_for(lambda v: v.message.startswith("refused"), session)
    assert "k_px=0 is outside its safe range (0, 100] N/m" in snap.message
    assert snap.gains == Gains()
    session.prepare(dataclasses.replace(case(1), duration=600.0), "adaptive")
    session.start_flight()
    wait_for(lambda v: v.phase == "flying" and v.t > 0.1, session)
    seq = session.snapshot().message_seq
    session.set_gains({"eps_y": 0.5})  # |e_y| is about 2.5 m early in case 1
    snap = wait_for(lambda v: v.message_seq > seq and v.message.startswith("refused"), session)
    assert "eps_y=0.5 m would put the vehicle outside its barrier" in snap.message
    assert snap.gains.eps_y == Gains().eps_y
    session.stop_flight()


def test_revert_to_last_good_and_paper_defaults(session: Session) -> None:
    session.set_gains({"k_py": 7.0})
    wait_for(lambda v: v.gains.k_py == 7.0, session)
    session.prepare(dataclasses.replace(case(1), duration=600.0), "adaptive")
    session.start_flight()
    wait_for(lambda v: v.phase == "flying", session)
    session.set_gains({"k_py": 9.0})
    wait_for(lambda v: v.gains.k_py == 9.0, session)
    session.revert_gains()
    snap = wait_for(lambda v: v.gains.k_py == 7.0, session)
    assert snap.start_gains.k_py == 7.0
    session.default_gains()
    wait_for(lambda v: v.gains == Gains(), session)
    session.stop_flight()
    snap = wait_for(saved(1), session)
    assert snap.last is not None
    df, meta = read_log(snap.last.folder)
    assert set(df["gain_k_py"].unique()) == {7.0, 9.0, 4.9}
    actions = [e["details"]["action"] for e in meta["events"] if e["kind"] == "operator"]
    assert actions == ["revert to last good", "paper defaults"]


def test_kick_and_plant_change_are_applied_and_recorded(session: Session) -> None:
    session.prepare(dataclasses.replace(case(1), duration=600.0), "adaptive")
    session.start_flight()
    wait_for(lambda v: v.t > 1.0, session)
    session.kick()
    session.set_plant({"m_p": 0.25})
    wait_for(lambda v: v.plant is not None and v.plant.m_p == 0.25, session)
    session.stop_flight()
    snap = wait_for(saved(1), session)
    assert snap.last is not None
    df, meta = read_log(snap.last.folder)
    kick = next(e for e in meta["events"] if e["kind"] == "disturbance")
    assert kick["details"] == {"dgamma_x": KICK[0], "dgamma_y": KICK[1], "source": "operator"}
    i = int(np.searchsorted(df["t"].to_numpy(), kick["t"]))
    jump = (
        df["true_dgamma_x"].iloc[i] - df["true_dgamma_x"].iloc[i - 1]
    )  # the estimate follows in a few ticks
    assert jump == pytest.approx(KICK[0], abs=0.05)
    assert df["true_m_p"].iloc[0] == pytest.approx(0.0761) and df["true_m_p"].iloc[-1] == 0.25
    assert any(e["kind"] == "plant_change" for e in meta["events"])


def test_previous_flight_metrics_are_kept(session: Session) -> None:
    session.prepare(dataclasses.replace(case(1), duration=2.0), "adaptive")
    session.start_flight()
    wait_for(saved(1), session)
    session.prepare(dataclasses.replace(case(1), duration=2.0), "lqr")
    session.start_flight()
    snap = wait_for(saved(2), session)
    assert snap.previous is not None and snap.previous.flight == 1
    assert snap.last is not None and snap.last.metrics is not None
    assert snap.last.metrics["controller"] == "lqr" and snap.previous.folder != snap.last.folder


def test_prepare_is_refused_in_flight_and_reset_returns_to_start(session: Session) -> None:
    session.prepare(dataclasses.replace(case(1), duration=600.0), "adaptive")
    session.start_flight()
    wait_for(lambda v: v.t > 0.5, session)
    session.prepare(case(2), "adaptive")
    snap = wait_for(lambda v: v.message.startswith("refused"), session)
    assert "stop the flight" in snap.message and snap.scenario == "case1"
    session.reset()
    snap = wait_for(lambda v: v.phase == "ready" and v.saving == 0, session)
    assert snap.q[:3] == case(1).q0[:3]
    session.prepare(case(2), "adaptive")
    snap = wait_for(lambda v: v.plant is not None and v.plant.m_p == 0.1789, session)
    assert snap.scenario == "case2"


def test_real_time_pacing_never_runs_ahead_of_the_wall_clock(tmp_path: Path) -> None:
    """Paced flights never fly faster than the chosen speed (upper bounds only: a busy machine may be
    slower, and then counts overruns, but a pacer that lets the flight run ahead is broken)."""
    with Session(tmp_path, _write, flight_folder, speed="real time") as s:
        s.prepare(dataclasses.replace(case(1), duration=600.0), "adaptive")
        s.start_flight()
        wait_for(lambda v: v.phase == "flying" and v.t > 0.0, s)
        for speed, factor in (("real time", 1.0), ("2x", 2.0)):
            s.set_speed(speed)
            wait_for(lambda v, speed=speed: v.speed == speed, s)
            wall0, t0 = time.monotonic(), s.snapshot().t
            time.sleep(1.0)
            snap = s.snapshot()
            ratio = (snap.t - t0) / (time.monotonic() - wall0)
            assert 0.0 < ratio <= factor * 1.05 + 0.05, (speed, ratio)
        s.stop_flight()
    assert set(SPEEDS) == {"real time", "2x", "as fast as possible"} and math.isinf(
        SPEEDS["as fast as possible"]
    )


def test_samples_follow_the_flight(session: Session) -> None:
    session.prepare(dataclasses.replace(case(3), duration=2.0), "adaptive")
    session.start_flight()
    wait_for(saved(1), session)
    samples = session.drain_samples()
    assert len(samples) == 101  # 50 per simulated second, both ends included
    assert samples[0].t == 0.0 and samples[-1].t == pytest.approx(2.0)
    assert samples[0].gamma_x == pytest.approx(math.radians(22.1))
    assert session.drain_samples() == []


def test_injected_mocap_loss_and_operator_land_act_on_the_simulated_flight(session: Session) -> None:
    session.prepare(dataclasses.replace(case(1), duration=600.0), "adaptive")
    session.start_flight()
    wait_for(lambda v: v.t > 1.0, session)
    session.inject_fault("mocap_loss", 1.5)
    said = wait_for(lambda v: v.message.startswith("fault injected"), session).message
    t_fault = float(said.split("from t = ")[1].split()[0])  # "... for 1.5 s from t = 1.50 s"
    # The hold and the land last 0.5 s of flight between them: as fast as possible, that can fall between
    # two snapshots (published every 20 ms of wall time), so they are judged on the log below. Here only
    # what lasts: after the 1.5 s without mocap (and the 0.2 s of the automatic resume), tracking again.
    wait_for(lambda v: v.t > t_fault + 1.7 and v.mode == "track", session)
    session.land()
    t_land = wait_for(lambda v: v.mode == "land", session).t  # the operator's land holds until confirmed
    wait_for(lambda v: v.t > t_land + 1.0, session)
    assert session.snapshot().mode == "land"
    session.stop_flight()
    snap = wait_for(saved(1), session)
    assert snap.last is not None
    df, meta = read_log(snap.last.folder)
    fault = next(e for e in meta["events"] if e["kind"] == "fault")
    modes = df.loc[df["t"] > fault["t"], "mode"]
    t_hold = df.loc[(df["t"] > fault["t"]) & (df["mode"] == "hold"), "t"].min()
    assert fault["details"] == {"kind": "mocap_loss", "value": 1.5}
    t_stale_land = df.loc[(df["t"] > fault["t"]) & (df["mode"] == "land"), "t"].min()
    t_back = df.loc[(df["t"] > t_stale_land) & (df["mode"] == "track"), "t"].min()
    # (The last sample came up to a mocap period before the loss began, hence the 10 ms below 1 s.)
    assert 0.0 < t_hold - fault["t"] <= 0.15 and 0.99 < t_stale_land - fault["t"] <= 1.2
    # Mocap back after 1.5 s; the automatic resume waits 0.2 s of clear inputs (swing inside its clear
    # limit too: after the open-loop land that took 1.7 s more in one run), never less.
    assert t_back - fault["t"] >= 1.5 + 0.2 - 0.01, (fault["t"], t_back)
    assert {"hold", "land", "track"} <= set(modes)
    reasons = [e["details"]["reason"] for e in meta["events"] if e["kind"] == "failsafe"]
    assert "operator land" in reasons
    session.inject_fault("mocap_noise", 0.01)  # no flight in the air: refused, one line
    assert wait_for(lambda v: v.message.startswith("refused"), session)
