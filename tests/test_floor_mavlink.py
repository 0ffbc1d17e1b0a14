"""Floor to floor through MAVLink: the autopilot emulator with the floor plant (the vehicle on its legs, the
payload lying beside it), ``fly --mavlink URL --mission FILE --set mavlink.arm=true``: the station arms the
vehicle, flies the take-off, the legs, the set-down and the landing itself, then disarms it
(``mavlink.on_end = station``); judged on the log and on the emulator's true state."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from mavlink_emulator import AutopilotEmulator
from test_floor_live import MISSION, ORDER, _runs
from test_mavlink_link import free_port

from app.cli import main
from app.recording.logfile import read_log
from core.scenarios import case

pytestmark = pytest.mark.network


def test_a_floor_mission_through_mavlink_arms_flies_sets_down_lands_and_disarms(tmp_path: Path) -> None:
    (tmp_path / "mission.toml").write_text(MISSION)
    sc = case("floor")
    port = free_port()
    emu = AutopilotEmulator(f"udpout:127.0.0.1:{port}", floor=sc, q0=sc.q0).start()
    try:
        rc = main(
            ["fly", "--mavlink", f"udpin:127.0.0.1:{port}", "--mission", str(tmp_path / "mission.toml"),
             "--set", "scenario.ground_z=-3.2", "--set", "mavlink.arm=true", "--set", "mavlink.wait_s=10",
             "--out", str(tmp_path / "f"), "--no-report", "--flights", str(tmp_path / "lib")]
        )  # fmt: skip
        quad, _, payload, _ = emu.bodies()
        armed = emu.armed
    finally:
        emu.stop()
    assert rc == 0
    log = read_log(tmp_path / "f")
    events = log.metadata["events"]
    # A busy machine may hold the measurements back past stale_hold_s: the failsafe's brief hold is the only
    # departure allowed (as in tests/test_floor_live.py), and the phases go on where they were.
    failsafes = [e for e in events if e["kind"] == "failsafe" and e["details"]["from"] != "idle"]
    assert all(
        ("mocap stale" in e["details"]["reason"] and e["details"]["to"] == "hold")
        or "again" in e["details"]["reason"]
        for e in failsafes
    ), failsafes
    assert (log.frame["mode"] == "hold").mean() < 0.05
    assert _runs([m for m in log.frame["mode"] if m != "hold"]) == ORDER
    assert sorted(set(log.frame["leg"].tolist())) == [0, 1, 2]
    assert not armed  # disarmed on the ground by the station
    assert quad[2] == pytest.approx(-3.2, abs=1e-6) and payload[2] == pytest.approx(-3.2, abs=1e-6)
    assert math.hypot(payload[0] - 1.0, payload[1] - 1.5) < 0.15
    assert math.hypot(quad[0] - payload[0], quad[1] - payload[1]) >= 0.4
