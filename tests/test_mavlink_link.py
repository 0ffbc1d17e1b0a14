"""The MAVLink link against a real MAVLink peer on 127.0.0.1 (the pymavlink autopilot emulator).

Every test picks its own free UDP ports, so these tests run in parallel with others. The closed-loop test flies
``swingfree fly --mavlink`` against the emulator (attitude-lag plant inside) and checks that it converges; one
test routes the link through MAVProxy.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from app.recording.logfile import read_log
from core.attitude import (
    quat_from_euler,
    quat_world_to_ned,
    vector_world_to_ned,
)
from core.autopilot import (
    BodyPairing,
    BodySample,
    link_ok,
    measurement_from_bodies,
    pair_payload,
    pair_quad,
)
from core.model import payload_position, payload_velocity
from core.params import PlantParams
from transports.mavlink_link import MavlinkLink
from transports.mavlink_protocol import MavlinkLinkError
from transports.mavlink_signing import load_signing_key

sys.path.insert(0, str(Path(__file__).parent))
import itertools

from mavlink_emulator import AutopilotEmulator

pytestmark = pytest.mark.network
ROOT = Path(__file__).resolve().parents[1]
MAVPROXY = ROOT / ".venv" / "bin" / "mavproxy.py"
KEY = bytes(range(32))


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def wait_for(cond: Callable[[], bool], timeout: float, step: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(step)
    return cond()


@contextlib.contextmanager
def pair(
    autopilot: str = "px4", gs_key: bytes | None = None, emu_key: bytes | None = None, **emu_kw: object
) -> Iterator[tuple[MavlinkLink, AutopilotEmulator]]:
    port = free_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}", signing_key=gs_key).start()
    emu = AutopilotEmulator(
        f"udpout:127.0.0.1:{port}", autopilot=autopilot, signing_key=emu_key, **emu_kw
    ).start()  # type: ignore[arg-type]
    try:
        yield link, emu
    finally:
        emu.stop()
        link.close()


def stream(link: MavlinkLink, seconds: float, q=(1.0, 0.0, 0.0, 0.0), thrust: float = 0.5) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        link.send_attitude_target(q, thrust)
        time.sleep(0.01)


# ------------------------------------------------------------------------------------------- pure parts


def test_measurement_from_bodies_inverts_the_model() -> None:
    p = PlantParams()
    q = (0.3, -0.2, -1.6, math.radians(20.0), math.radians(-35.0))
    dq = (0.4, -0.1, 0.2, 0.7, -1.1)
    meas = measurement_from_bodies(
        q[:3], dq[:3], tuple(payload_position(q, p)), tuple(payload_velocity(q, dq, p))
    )
    assert meas is not None
    assert meas.q == pytest.approx(q, abs=1e-12)
    assert meas.dq == pytest.approx(dq, abs=1e-12)
    nan = (math.nan, 0.0, 0.0)
    assert measurement_from_bodies(nan, dq[:3], q[:3], dq[:3]) is None
    assert measurement_from_bodies(q[:3], dq[:3], q[:3], dq[:3]) is None  # no cable


def test_pairing_of_quad_and_payload_samples() -> None:
    b = BodySample(t=10.0, p=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0))
    st, out = pair_quad(BodyPairing(), 1.00, b)
    assert out == (1.00, b, None)  # no payload tracked yet: emitted alone
    st, out = pair_payload(st, 1.001, b)
    assert out is None and st.payload_seen == 10.0
    st, out = pair_quad(st, 1.01, b)
    assert out is None  # held back for its payload
    st, out = pair_payload(st, 1.011, b)
    assert out == (1.01, b, b) and st.pending is None
    st, _ = pair_quad(st, 1.02, b)
    st, out = pair_quad(st, 1.03, b)  # the payload of 1.02 never came
    assert out == (1.02, b, None)
    assert link_ok(9.0, 10.5) and not link_ok(7.9, 10.0) and not link_ok(None, 1.0)


def test_signing_key_formats(tmp_path: Path) -> None:
    (tmp_path / "hex").write_text(KEY.hex() + "\n")
    (tmp_path / "raw").write_bytes(KEY)
    (tmp_path / "pass").write_text("correct horse battery staple\n")
    assert load_signing_key(tmp_path / "hex") == KEY
    assert load_signing_key(tmp_path / "raw") == KEY
    import hashlib

    assert load_signing_key(tmp_path / "pass") == hashlib.sha256(b"correct horse battery staple").digest()
    (tmp_path / "empty").write_text("  \n")
    with pytest.raises(MavlinkLinkError):
        load_signing_key(tmp_path / "empty")
    with pytest.raises(MavlinkLinkError):
        load_signing_key(tmp_path / "missing")


# ------------------------------------------------------------------------------------------------ link


def test_heartbeats_status_and_timesync() -> None:
    with pair() as (link, emu):
        assert link.wait_heartbeat(3.0)
        assert wait_for(lambda: link.status().battery_voltage is not None, 2.0)
        time.sleep(2.2)
        st = link.status()
        assert st.connected and st.link_ok and st.autopilot == "px4" and st.system_id == 1
        assert st.mode == "POSCTL" and not st.armed and not st.offboard
        assert st.attitude is not None and st.attitude == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6)
        hb = emu.stats.gcs_heartbeats
        assert len(hb) >= 2
        gaps = [b - a for a, b in itertools.pairwise(hb)]
        assert all(0.8 < g < 1.3 for g in gaps)  # 1 Hz
        assert emu.stats.timesync_replies >= 1
        quad, payload = link.bodies()
        assert quad is not None and quad.p == pytest.approx((-0.5, 1.5, -1.6), abs=1e-6)
        assert payload is not None and payload.p[2] == pytest.approx(-1.6 - 1.085, abs=1e-6)


def test_attitude_target_is_ned_frd_type_mask_7() -> None:
    q_world = quat_from_euler(0.1, -0.2, 0.3)
    with pair() as (link, emu):
        assert link.wait_heartbeat(3.0)
        assert not link.send_attitude_target((math.nan, 0.0, 0.0, 1.0), 0.5)  # never a NaN out
        assert not link.send_attitude_target(q_world, math.inf)
        stream(link, 0.5, q_world, 0.61)
        assert wait_for(lambda: len(emu.stats.attitude_targets) >= 40, 1.0)
        _, _, thrust, q_decoded = emu.stats.attitude_targets[-1]
        assert thrust == pytest.approx(0.61, abs=1e-6)
        assert q_decoded == pytest.approx(q_world, abs=1e-6)
        assert emu.stats.bad_type_mask == 0
        assert link.status().commanded_q == pytest.approx(q_world)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mocap_forwarded_in_ned_and_rate_limited(autopilot: str) -> None:
    p, q = (1.0, 2.0, -0.5), quat_from_euler(0.05, 0.1, 0.7)
    with pair(autopilot) as (link, emu):
        assert link.wait_heartbeat(3.0)
        assert not link.send_mocap((math.nan, 0.0, 0.0), q)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 1.0:
            link.send_mocap(p, q)
            time.sleep(0.004)  # 250 Hz offered
        assert wait_for(lambda: len(emu.stats.mocap) > 10, 1.0)
        time.sleep(0.1)
        got = emu.stats.mocap
        assert 35 <= len(got) <= 55  # at most 50 Hz
        kind, values = got[-1][1], got[-1][2]
        assert kind == ("VISION_POSITION_ESTIMATE" if autopilot == "px4" else "ATT_POS_MOCAP")
        assert values[:3] == pytest.approx(vector_world_to_ned(p), abs=1e-5)
        if autopilot == "ardupilot":
            assert values[3:] == pytest.approx(quat_world_to_ned(q), abs=1e-6)
        assert link.counters()["mocap_dropped"] > 100


def test_arm_mode_switch_and_kill_px4() -> None:
    with pair("px4") as (link, emu):
        assert link.wait_heartbeat(3.0)
        t = link.set_mode("offboard")  # no setpoint stream yet: PX4 refuses
        assert t is not None
        assert wait_for(lambda: link.ack_since(176, t) is not None, 1.0)
        assert link.ack_since(176, t) == 1  # MAV_RESULT_TEMPORARILY_REJECTED
        stream(link, 1.2)
        t = link.set_mode("offboard")
        assert t is not None
        assert wait_for(lambda: link.ack_since(176, t) == 0, 1.0)
        t = link.arm()
        assert t is not None
        assert wait_for(lambda: link.ack_since(400, t) == 0, 1.0)
        assert wait_for(lambda: link.status().armed and link.status().offboard, 2.5)
        assert link.status().mode == "OFFBOARD"
        link.kill()
        assert wait_for(lambda: not emu.armed, 1.0)
        assert wait_for(lambda: not link.status().armed, 2.5)


def test_arm_and_guided_nogps_ardupilot() -> None:
    with pair("ardupilot") as (link, emu):
        assert link.wait_heartbeat(3.0)
        assert link.status().autopilot == "ardupilot"
        t = link.set_mode("offboard")
        assert t is not None
        assert wait_for(lambda: link.ack_since(176, t) == 0, 1.0)
        link.arm()
        assert wait_for(lambda: link.status().offboard and link.status().armed, 2.5)
        assert link.status().mode == "GUIDED_NOGPS"
        link.disarm()
        assert wait_for(lambda: not emu.armed, 1.0)


def test_link_loss_and_recovery() -> None:
    with pair() as (link, emu):
        assert link.wait_heartbeat(3.0)
        time.sleep(0.3)
        assert link.status().link_ok
        emu.go_silent(3.2)
        t_silent = time.monotonic()
        assert wait_for(lambda: not link.status().link_ok, 3.5)
        lost_after = time.monotonic() - t_silent
        assert 1.0 < lost_after < 3.2  # 2 s after the last heartbeat (which came up to 1 s before)
        assert not link.status().link_ok
        assert wait_for(lambda: link.status().link_ok, 2.5)  # heartbeats return: recovered
        link.send_attitude_target((1.0, 0.0, 0.0, 0.0), 0.5)
        n = len(emu.stats.attitude_targets)
        stream(link, 0.2)
        assert len(emu.stats.attitude_targets) > n


def test_signing_accepted() -> None:
    with pair(gs_key=KEY, emu_key=KEY) as (link, emu):
        assert link.wait_heartbeat(3.0)
        stream(link, 0.3)
        assert wait_for(lambda: len(emu.stats.attitude_targets) > 10, 1.0)
        st = link.status()
        assert st.signing and st.rejected == 0
        assert link.bodies()[1] is not None  # the payload tracker's messages are signed too


def test_signing_rejects_unsigned_and_wrong_key() -> None:
    # The ground station signs; the autopilot does not: everything it sends is rejected.
    with pair(gs_key=KEY, emu_key=None) as (link, emu):
        assert not link.wait_heartbeat(1.5)
        assert link.status().rejected > 10
        assert link.bodies() == (None, None)
    # The autopilot signs with another key: both ends reject the other.
    other = bytes(reversed(KEY))
    with pair(gs_key=KEY, emu_key=other) as (link, emu):
        assert not link.wait_heartbeat(1.5)
        assert link.status().rejected > 10
        assert emu.stats.gcs_heartbeats == []
    # The autopilot signs, the ground station does not: its commands are rejected.
    with pair(gs_key=None, emu_key=KEY) as (link, emu):
        assert link.wait_heartbeat(3.0)
        stream(link, 0.3)
        time.sleep(0.1)
        assert emu.stats.attitude_targets == [] and emu.stats.gcs_heartbeats == []


def test_garbage_and_bad_values_are_dropped() -> None:
    port = free_port()
    with MavlinkLink(f"udpin:127.0.0.1:{port}") as link:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for i in range(50):
                s.sendto(bytes([0xFD, 9, 0, 0, i]) + os.urandom(20), ("127.0.0.1", port))
        emu = AutopilotEmulator(f"udpout:127.0.0.1:{port}").start()
        try:
            assert link.wait_heartbeat(3.0)
            assert wait_for(lambda: link.bodies()[0] is not None, 1.0)
            bad = dataclasses.replace(emu.state.payload, q=(math.nan, 0.0, -1.6, 0.0, 0.0))
            emu.state = dataclasses.replace(emu.state, payload=bad)  # the autopilot now reports NaN
            time.sleep(0.05)
            t_last = link.bodies()[0].t  # type: ignore[union-attr]
            time.sleep(0.3)
            quad, _payload = link.bodies()
            assert quad is not None and quad.t == t_last and all(math.isfinite(c) for c in quad.p)
            assert link.status().link_ok
            assert link.counters()["bad_messages"] > 0
        finally:
            emu.stop()


# -------------------------------------------------------------------------------- the loop, closed


def _fly(url: str, out: Path, duration: float, *extra: str) -> int:
    from app.cli import main

    return main(
        [
            "fly",
            "--mavlink",
            url,
            "--duration",
            str(duration),
            "--out",
            str(out),
            "--no-report",
            "--set",
            "mavlink.arm=true",
            "--set",
            "mavlink.wait_s=10",
            *extra,
        ]
    )


def test_fly_through_mavlink_converges(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``swingfree fly --mavlink`` flies the emulator (attitude-lag plant) to the target through MAVLink."""
    port = free_port()
    # The vehicle hovers at 0.47 throttle; the ground station assumes 0.5 ([live] hover_thrust default).
    emu = AutopilotEmulator(
        f"udpout:127.0.0.1:{port}", q0=(0.0, 0.0, -1.6, 0.0, 0.0), hover_throttle=0.47
    ).start()
    try:
        rc = _fly(
            f"udpin:127.0.0.1:{port}",
            tmp_path / "f",
            9.0,
            "--set",
            "scenario.x_d=0.4",
            "--set",
            "scenario.y_d=-0.4",
        )
    finally:
        emu.stop()
    assert rc == 0
    printed = capsys.readouterr().out
    assert "through MAVLink (px4)" in printed
    implied = float(printed.split("hover throttle implied by this flight: ")[1].split()[0])
    assert implied == pytest.approx(0.47, abs=0.01)
    log = read_log(tmp_path / "f")
    df = log.measured  # up to the flight's end; then the station's own landing (mavlink.on_end = station)
    tail = df[df["t"] > df["t"].iloc[-1] - 1.0]
    assert abs(tail["x"].mean() - 0.4) < 0.05 and abs(tail["y"].mean() + 0.4) < 0.05
    assert abs(tail["z"].mean() + 1.7) < 0.05
    landing = log.frame[log.frame["t"] >= log.metadata["metrics_until"]]
    assert set(landing["mode"]) == {"land"} and landing["z"].iloc[-1] < tail["z"].mean() - 0.1
    rate = len(emu.stats.attitude_targets) / (
        emu.stats.attitude_targets[-1][0] - emu.stats.attitude_targets[0][0]
    )
    assert rate >= 50.0
    assert not emu.armed  # on_end = station: the station landed it, then disarmed it


def test_through_mavproxy(tmp_path: Path) -> None:
    """Emulator -> MAVProxy (headless) -> ground station, and the commands back the same way."""
    a, b = free_port(), free_port()
    emu = AutopilotEmulator(f"udpout:127.0.0.1:{a}").start()
    proxy = subprocess.Popen(
        [
            str(ROOT / ".venv" / "bin" / "python"),
            str(MAVPROXY),
            f"--master=udpin:127.0.0.1:{a}",
            f"--out=udpout:127.0.0.1:{b}",
            "--daemon",
            "--non-interactive",
            "--default-modules=",
            f"--state-basedir={tmp_path}",
            f"--logfile={tmp_path / 'mav.tlog'}",
        ],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        cwd=tmp_path,
    )
    try:
        with MavlinkLink(f"udpin:127.0.0.1:{b}") as link:
            assert link.wait_heartbeat(15.0), "no heartbeat through MAVProxy"
            assert link.status().autopilot == "px4"
            assert wait_for(lambda: link.bodies()[1] is not None, 2.0)  # the payload component too
            for _ in range(100):  # a fixed count, not a time window: a loaded machine sends fewer per second
                link.send_attitude_target((1.0, 0.0, 0.0, 0.0), 0.5)
                time.sleep(0.01)
            # The commands cross MAVProxy back to the autopilot (most of them: UDP may drop a few).
            assert wait_for(lambda: len(emu.stats.attitude_targets) > 60, 10.0), len(
                emu.stats.attitude_targets
            )
            t = link.set_mode("offboard")
            assert t is not None
            assert wait_for(lambda: link.ack_since(176, t) == 0, 2.0)
    finally:
        proxy.terminate()
        try:
            proxy.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proxy.kill()
        emu.stop()


# ------------------------------------------------------------------------------------ app wiring


def test_mavlink_settings_from_config_and_set() -> None:
    from app.errors import ConfigError
    from app.station.mavlink_settings import MavlinkSettings, settings_from, split_mavlink_assignments

    rest, mav = split_mavlink_assignments(["gains.k_px=5", "mavlink.arm=true", "mavlink.wait_s=3"])
    assert rest == ["gains.k_px=5"] and mav == {"arm": "true", "wait_s": "3"}
    s = settings_from({"mavlink": {"autopilot": "ardupilot", "arm": False}}, mav)
    assert s == MavlinkSettings(autopilot="ardupilot", arm=True, wait_s=3.0)
    for bad in (
        {"arm": "maybe"},
        {"wait_s": "-1"},
        {"autopilot": "inav"},
        {"color": "red"},
        {"on_end": "crash"},
    ):
        with pytest.raises(ConfigError):
            MavlinkSettings.from_table(bad)


def test_cli_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    port = free_port()
    rc = _fly(f"udpin:127.0.0.1:{port}", tmp_path / "a", 5.0, "--set", "mavlink.wait_s=0.5")
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "no autopilot heartbeat" in err[-1]
    rc = main(["fly", "--mavlink", "udpin:127.0.0.1:1", "--set", "mavlink.colour=red"])
    assert rc == 2 and "unknown key 'colour'" in capsys.readouterr().err
    rc = main(["fly", "--mavlink", "udpin:999.1.1.1:1"])
    assert rc == 2 and "cannot open MAVLink connection" in capsys.readouterr().err


def test_not_armed_in_time_is_a_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    port = free_port()
    with AutopilotEmulator(f"udpout:127.0.0.1:{port}"):
        rc = main(
            [
                "fly",
                "--mavlink",
                f"udpin:127.0.0.1:{port}",
                "--out",
                str(tmp_path / "b"),
                "--set",
                "mavlink.wait_s=1.5",
            ]
        )
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2 and "not armed in offboard" in err and "POSCTL" in err


def test_zenoh_mocap_is_forwarded_to_the_autopilot() -> None:
    from app.station.mailbox import GatedMailbox
    from app.station.mavlink_mocap import MocapForwarder
    from core.estimation import MocapSample
    from transports.codec import encode_mocap

    q = quat_from_euler(0.0, 0.0, 0.4)
    with pair("px4") as (link, emu):
        assert link.wait_heartbeat(3.0)
        box = GatedMailbox()
        fwd = MocapForwarder(box, link).start()
        try:
            for i in range(60):  # 120 Hz of mocap; the gate is closed: the loop gets none, the autopilot does
                p = (0.01 * i, 1.0, -1.5)
                box.put_mocap(time.monotonic(), encode_mocap(MocapSample(i * 0.008, i, p, True, quad_q=q)))
                time.sleep(1 / 120)
            box.put_mocap(time.monotonic(), b"not json")
            assert wait_for(lambda: len(emu.stats.mocap) >= 20, 1.0)
        finally:
            fwd.stop()
        assert box.get(0.0) is None  # gated
        _, kind, v = emu.stats.mocap[-1]
        assert kind == "VISION_POSITION_ESTIMATE"
        assert v[1:3] == pytest.approx((-1.0, 1.5), abs=1e-6) and v[5] == pytest.approx(-0.4, abs=1e-6)
        assert fwd.forwarded >= 20 and len(emu.stats.mocap) <= 40


def test_link_loss_during_a_flight_holds_lands_and_recovers(tmp_path: Path) -> None:
    import threading

    from app.recording.recorder import FlightRecorder
    from app.station.mavlink_flight import fly_mavlink
    from app.station.mavlink_settings import MavlinkSettings, live_settings_for_mavlink
    from core.scenarios import apply_overrides, case

    port = free_port()
    emu = AutopilotEmulator(
        f"udpout:127.0.0.1:{port}", q0=(0.0, 0.0, -1.6, 0.0, 0.0), setpoint_timeout=10.0
    ).start()
    sc = apply_overrides(case(1), {"scenario.duration": 9.0, "scenario.x_d": 0.3, "scenario.y_d": -0.3})
    settings = MavlinkSettings(arm=True, wait_s=10.0)

    def dropout() -> None:  # 2.5 s into the flight, a radio dropout of 2.6 s
        if wait_for(lambda: emu.armed and emu.offboard, 10.0):
            time.sleep(2.5)
            emu.go_silent(2.6)

    timer = threading.Thread(target=dropout, daemon=True)
    timer.start()
    try:
        flight = fly_mavlink(
            sc,
            "adaptive",
            f"udpin:127.0.0.1:{port}",
            settings,
            live_settings_for_mavlink({}, settings),
            make_recorder=lambda _first: FlightRecorder(with_truth=False),
        )
    finally:
        timer.join(timeout=10.0)
        emu.stop()
    rec = flight.recorder
    assert rec is not None
    df = rec.frame()
    modes = set(df["mode"])
    assert {"track", "hold", "land"} <= modes
    links = [e for e in flight.bridge.events if e[1] == "autopilot_link"]
    assert [e[2]["ok"] for e in links] == [False, True]  # lost, then back
    ended = flight.loop.ended_at  # then the station's own landing (mavlink.on_end = station)
    assert ended is not None and df[df["t"] < ended]["mode"].iloc[-1] == "track"
    assert set(df[df["t"] >= ended]["mode"]) == {"land"}
    tail = df[df["t"] > df["t"].iloc[-1] - 0.5]
    assert abs(tail["x"].mean() - 0.3) < 0.1 and abs(tail["y"].mean() + 0.3) < 0.1
