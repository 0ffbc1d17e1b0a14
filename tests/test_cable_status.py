"""The cable's state on the dashboard: a live station reads a short measured quad-payload distance as slack,
and the simulated ``slack`` case shows its slack cable during the thrust cut, as the engine's log has it.

Both run in simulated time: the live station is stepped sample by sample on an injected clock, the session's
loop thread is paced by a fake clock whose ``sleep`` only advances it (and records the snapshot in force).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.recording.flight_result import FlightResult
from app.recording.library import flight_folder
from app.recording.writing import write_flight
from app.sim.headless import fly_sim
from app.station.live_station import LiveStation
from app.station.mailbox import GatedMailbox
from app.station.settings import LiveSettings
from app.station.sim_session import Session
from app.station.station import Station
from app.station.views import Snapshot
from core.cable import LIVE_SLACK_FRACTION
from core.estimation import MocapSample
from core.model import payload_position
from core.scenarios import case
from transports.codec import encode_mocap
from web.flight_panel import status_html

#: Mocap period of the stepped live station, s.
MOCAP_DT = 0.01


def _unused(*args: Any) -> Any:
    raise AssertionError("no flight is recorded in this test")


class SteppedLive:
    """A ``LiveStation`` over a real ``Station`` whose clock is the time of the last sample offered."""

    def __init__(self) -> None:
        self.scenario = case(1)
        self.now = 0.0
        self.seq = 0
        mailbox = GatedMailbox()
        self.station = Station(
            self.scenario,
            "adaptive",
            LiveSettings(),
            mailbox=mailbox,
            publish_cmd=None,
            clock=lambda: self.now,
        )
        self.live = LiveStation(
            self.station, mailbox, settings=LiveSettings(), source="zenoh", open_gate=True,
            flights_root=Path("unused"), write_flight=_unused, choose_folder=_unused,
        )  # fmt: skip
        self.station.on_tick = self.live.on_tick

    def hang(self, distance: float, samples: int) -> Snapshot:
        """``samples`` mocap frames with the payload ``distance`` m straight below the quadrotor; the
        dashboard's snapshot after them."""
        for _ in range(samples):
            self.seq += 1
            self.now += MOCAP_DT
            quad = (0.2, -0.1, 1.5)
            sample = MocapSample(
                t=self.now, seq=self.seq, quad_p=quad, quad_valid=True,
                payload_p=(quad[0], quad[1], quad[2] - distance), payload_valid=True,
            )  # fmt: skip
            self.station.offer_sample(self.now, sample, self.now)
            self.station.step(self.now)
        return self.live.snapshot()


def test_a_live_station_shows_a_short_measured_cable_as_slack() -> None:
    rig = SteppedLive()
    l = rig.scenario.plant.l
    taut = rig.hang(l, 30)
    assert taut.mode == "track" and not taut.cable_slack and np.isnan(taut.cable_tension)
    assert "cable SLACK" not in status_html(taut) and 'data-slack="0"' in status_html(taut)
    # Just inside the 5 % band: still taut.
    assert not rig.hang((1.0 - 0.8 * LIVE_SLACK_FRACTION) * l, 5).cable_slack
    slack = rig.hang(0.9 * l, 1)  # one sample 10 % short is enough (sample by sample)
    assert slack.cable_slack and np.isnan(slack.cable_tension)
    page = status_html(slack)
    assert "cable SLACK" in page and 'data-slack="1"' in page
    back = rig.hang(l, 1)
    assert not back.cable_slack and "cable SLACK" not in status_html(back)


def test_with_the_gate_closed_the_view_shows_where_mocap_sees_the_vehicle_and_no_slack() -> None:
    """Before Start the loop sees no mocap (``idle``): the snapshot places the vehicle from the latest raw
    sample of the gated mailbox, swing angles included; a short cable there is not read as slack."""
    rig = SteppedLive()
    l = rig.scenario.plant.l
    quad = (0.2, -0.1, 0.3)
    rig.station.step(0.01)
    payload = (quad[0] + 0.3 * l, quad[1], quad[2] - 0.7 * l)  # 0.76 l away: short
    sample = MocapSample(t=0.01, seq=1, quad_p=quad, quad_valid=True, payload_p=payload, payload_valid=True)
    rig.live.mailbox.put_mocap(0.01, encode_mocap(sample))
    v = rig.live.snapshot()
    assert v.mode == "idle" and v.phase == "ready" and not rig.live.mailbox.gate.is_set()
    assert v.q[:3] == quad and v.payload == payload
    gx, gy = v.q[3], v.q[4]
    # The swing angles are the ones that put the payload where mocap saw it, at the measured distance.
    along = np.subtract(payload, quad) / np.linalg.norm(np.subtract(payload, quad))
    unit = np.subtract(payload_position((0.0, 0.0, 0.0, gx, gy), rig.scenario.plant), 0.0) / l
    assert np.allclose(unit, along, atol=1e-9) and gy == 0.0
    assert not v.cable_slack and "cable" not in status_html(v)
    rig.live.mailbox.put_mocap(0.02, b"not json")
    assert rig.live.snapshot().q == (0.0, 0.0, 0.0, 0.0, 0.0)  # an undecodable sample places nothing


class FakeClock:
    """The session's clock and sleep: ``sleep`` advances the clock and keeps each new snapshot."""

    def __init__(self) -> None:
        self.now = 0.0
        self.session: Session | None = None
        self.snapshots: list[Snapshot] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds
        if self.session is not None:
            snap = self.session.snapshot()
            if not self.snapshots or self.snapshots[-1] is not snap:
                self.snapshots.append(snap)


def _write(folder: Path, result: FlightResult, controller: str) -> dict[str, Any]:
    return write_flight(folder, result, controller, report=False)


def test_the_simulated_slack_case_shows_its_slack_cable_during_the_thrust_cut(tmp_path: Path) -> None:
    sc = case("slack")
    fake = FakeClock()
    session = Session(
        tmp_path, _write, flight_folder, scenario=sc, speed="real time",
        clock=fake.clock, sleep=fake.sleep,
    )  # fmt: skip
    fake.session = session
    with session:
        session.start_flight()
        end = time.monotonic() + 300.0  # a hang guard only
        while time.monotonic() < end:
            v = session.snapshot()
            if v.last is not None and v.saving == 0:
                break
            time.sleep(0.05)
    flying = [v for v in fake.snapshots if v.phase == "flying" and np.isfinite(v.cable_tension)]
    assert len(flying) > 500  # 60 snapshots per simulated second over 10 s
    # The engine's flight of the same case: its log's slack column and tension, per control tick.
    ref = fly_sim(sc, "adaptive").recorder.frame()
    t_log, slack_log, tension_log = (ref[c].to_numpy() for c in ("t", "slack", "tension"))
    cut_start, cut_length = sc.thrust_cut or (0.0, 0.0)
    slack_times = [v.t for v in flying if v.cable_slack]
    assert len(slack_times) >= 10  # the slack lasts about 0.3 s: many snapshots show it
    assert min(slack_times) >= cut_start and max(slack_times) <= t_log[slack_log].max() + 1e-9
    for v in flying:
        # A snapshot at flight time t is taken after the plant moved to t under the previous tick's force.
        i = round(v.t * sc.control_rate)
        assert v.cable_slack in (bool(slack_log[i]), bool(slack_log[i - 1])), v.t
        if not v.cable_slack and v.t < cut_start:
            assert v.cable_tension > 0.0
            assert v.cable_tension == pytest.approx(tension_log[i - 1], rel=2e-3)
        if v.cable_slack:
            assert v.cable_tension == 0.0
            assert "cable SLACK" in status_html(v)
    taut = next(v for v in flying if v.t > cut_start + cut_length + 1.0)
    assert not taut.cable_slack and "taut" in status_html(taut) and "cable SLACK" not in status_html(taut)
    # On the ground after the flight: no slack shown, no tension.
    final = session.snapshot()
    assert final.phase == "finished" and not final.cable_slack and np.isnan(final.cable_tension)
