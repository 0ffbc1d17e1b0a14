"""Floor to floor, live: ``mocap-sim --case floor`` (the vehicle on the floor, the payload lying beside it) and
``fly --mocap zenoh --mission FILE`` over real zenoh sessions on 127.0.0.1. The station takes off, lifts the
payload, flies the legs, sets the payload down, lands beside it and keeps commanding until ``ground``; judged
on its log and on the mocap the vehicle published (where the quadrotor and the payload really ended up)."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import pytest
from test_zenoh_live import endpoint, free_port, spawn, wait_for

from app.recording.logfile import read_log
from transports.codec import decode_mocap
from transports.zenoh_link import open_session

pytestmark = pytest.mark.network

MISSION = """
[takeoff]
hover = [-0.5, 1.5, -1.6]
at_s = 1.0
[[leg]]
target = [0.0, 1.0, -1.65]
hold_s = 5
[[leg]]
target = [0.5, 1.0, -1.65]
hold_s = 4
[setdown]
point = [1.0, 1.5]
"""
ORDER = ["ground", "takeoff", "lift", "track", "setdown", "offset", "landing", "ground"]


def _runs(modes: list[str]) -> list[str]:
    out: list[str] = []
    for m in modes:
        if not out or m != out[-1]:
            out.append(m)
    return out


def test_a_live_floor_mission_takes_off_flies_its_legs_sets_down_and_lands(tmp_path: Path) -> None:
    (tmp_path / "mission.toml").write_text(MISSION)
    port = free_port()
    sim = spawn(
        ["mocap-sim", "--case", "floor", "--listen", endpoint(port), "--vehicle", "floorquad"],
        tmp_path / "sim.log",
    )
    last: dict[str, object] = {}
    session = open_session(connect=[endpoint(port)])
    subs = [
        session.declare_subscriber(
            "swingfree/floorquad/mocap", lambda s: last.update(mocap=s.payload.to_bytes())
        )
    ]
    fly = None
    try:
        assert wait_for(lambda: "mocap" in last, 30.0), (tmp_path / "sim.log").read_text()
        fly = spawn(
            ["fly", "--mocap", "zenoh", "--mission", str(tmp_path / "mission.toml"), "--vehicle", "floorquad",
             "--zenoh-connect", endpoint(port), "--set", "scenario.ground_z=-3.2", "--out", str(tmp_path / "f"),
             "--no-report", "--flights", str(tmp_path / "lib")],
            tmp_path / "fly.log",
        )  # fmt: skip
        rc = fly.wait(240)
        text = (tmp_path / "fly.log").read_text(errors="replace")
        assert rc == 0 and "Traceback" not in text, text
        time.sleep(0.3)  # the last mocap after the station went quiet
    finally:
        if fly is not None and fly.poll() is None:
            fly.kill()
        for sub in subs:
            sub.undeclare()
        session.close()
        sim.terminate()
        sim.wait(10)
    log = read_log(tmp_path / "f")
    df, meta = log.frame, log.metadata
    # Three paced processes share two cores here: should the scheduler hold the mocap back past
    # stale_hold_s, the only departure allowed is the failsafe's own brief hold (as in test_zenoh_live),
    # after which the phases go on where they were.
    failsafes = [e for e in meta["events"] if e["kind"] == "failsafe" and e["details"]["from"] != "idle"]
    holds = [e for e in failsafes if e["details"]["to"] == "hold"]
    assert all("mocap stale" in e["details"]["reason"] for e in holds), failsafes
    assert all(e["details"]["to"] in ("hold",) or "again" in e["details"]["reason"] for e in failsafes), (
        failsafes
    )
    assert (df["mode"] == "hold").mean() < 0.05
    assert _runs([m for m in df["mode"] if m != "hold"]) == ORDER
    assert sorted(set(df["leg"].tolist())) == [0, 1, 2]
    phases = [e["details"]["reason"] for e in meta["events"] if e["kind"] == "phase"]
    assert any(r.startswith("lift-off") for r in phases) and any(r.startswith("touchdown") for r in phases)
    # the station commanded until the vehicle was on the ground: its last ticks are ground, zero force
    assert (df["mode"].iloc[-100:] == "ground").all() and (
        df[["f_x", "f_y", "f_z"]].iloc[-100:] == 0.0
    ).all().all()
    sample = decode_mocap(last["mocap"])  # type: ignore[arg-type]
    quad, payload = sample.quad_p, sample.payload_p
    assert quad[2] == pytest.approx(-3.2, abs=0.01) and payload[2] == pytest.approx(-3.2, abs=0.01)
    assert math.hypot(payload[0] - 1.0, payload[1] - 1.5) < 0.15  # set down where the mission said
    assert math.hypot(quad[0] - payload[0], quad[1] - payload[1]) >= 0.4  # landed beside it
    metrics_legs = json.loads((tmp_path / "f" / "metrics.json").read_text())["legs"]
    assert [leg["leg"] for leg in metrics_legs] == [1, 2]
