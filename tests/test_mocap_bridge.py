"""``swingfree mocap-bridge``: body mapping, Y-up conversion, the point-cloud payload, and the real CLI with
motioncapture's own ``mock`` backend publishing to a real zenoh subscriber on 127.0.0.1."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
from cli_process import run_cli_in_process

from app.lab.mocap_bridge import BodyMap, frame_message, nearest_marker
from transports.codec import decode_mocap
from transports.mocap_systems import Body, Frame, backend_config, parse_mock_bodies
from transports.zenoh_link import open_session, subscribe_keyed

ROOT = Path(__file__).resolve().parents[1]
SWINGFREE = [sys.executable, "-m", "app.cli"]
S = math.sqrt(0.5)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class MocapListener:
    """A zenoh session in this process that collects ``swingfree/<vehicle>/mocap`` (connects to ``endpoint``)."""

    def __init__(self, endpoint: str, vehicle: str = "quad1") -> None:
        self.messages: list[dict[str, Any]] = []
        self.raw: list[bytes] = []
        self._lock = threading.Lock()
        self.session = open_session(connect=[endpoint])
        self.sub = subscribe_keyed(self.session, f"swingfree/{vehicle}/mocap", self._on)

    def _on(self, arrival: float, key: str, payload: bytes, attachment: bytes | None) -> None:
        with self._lock:
            self.raw.append(payload)
            self.messages.append(json.loads(payload))

    def wait_for(self, predicate: Any, timeout: float = 90.0) -> dict[str, Any] | None:
        """The first message for which ``predicate`` holds, waiting at most ``timeout`` s (a hang guard)."""
        end = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < end:
            with self._lock:
                fresh = self.messages[seen:]
                seen = len(self.messages)
            for m in fresh:
                if predicate(m):
                    return m
            time.sleep(0.02)
        return None

    def close(self) -> None:
        self.sub.undeclare()
        self.session.close()


def spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.pop("SWINGFREE_DEBUG", None)
    return subprocess.Popen(
        [*SWINGFREE, *args], cwd=ROOT, stdout=log.open("wb"), stderr=subprocess.STDOUT, env=env
    )


def stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


# ------------------------------------------------------------------------------------------- pure parts


def test_frame_message_maps_bodies_and_marks_an_untracked_payload_invalid() -> None:
    bodies = BodyMap("quad", "load")
    frame = Frame(
        {"quad": Body((1.0, 2.0, 0.5), (1.0, 0.0, 0.0, 0.0)), "load": Body((1.0, 2.0, -0.6), (1, 0, 0, 0))}
    )
    raw, quad_ok, payload_ok = frame_message(frame, bodies, 12.5, 7)
    msg = json.loads(raw)
    assert (quad_ok, payload_ok) == (True, True)
    assert msg["t"] == 12.5 and msg["seq"] == 7 and msg["stamp"] == "arrival" and msg["frame"] == "z_up"
    sample = decode_mocap(raw)  # what the ground station reads
    assert sample.quad_p == (1.0, 2.0, 0.5) and sample.payload_p == (1.0, 2.0, -0.6)
    raw, quad_ok, payload_ok = frame_message(Frame({"quad": frame.bodies["quad"]}), bodies, 12.6, 8)
    assert (quad_ok, payload_ok) == (True, False)
    sample = decode_mocap(raw)
    assert sample.quad_valid and not sample.payload_valid
    raw, quad_ok, _ = frame_message(Frame({}), bodies, 12.7, 9)
    assert not quad_ok and not decode_mocap(raw).quad_valid


def test_y_up_converts_positions_and_attitudes_to_z_up() -> None:
    # Motive, Y up: world (x, y, z) is Motive (x, z, -y); a 90 deg yaw is a rotation about Motive's y.
    frame = Frame(
        {"quad": Body((1.0, 0.5, -2.0), (S, 0.0, S, 0.0)), "load": Body((1.0, -0.6, -2.0), (1, 0, 0, 0))}
    )
    msg = json.loads(frame_message(frame, BodyMap("quad", "load", up="y"), 1.0, 1)[0])
    assert msg["quad"]["p"] == pytest.approx([1.0, 2.0, 0.5])
    assert msg["payload"]["p"] == pytest.approx([1.0, 2.0, -0.6])
    assert msg["quad"]["q"] == pytest.approx([S, 0.0, 0.0, S])  # yaw about world z


def test_payload_from_the_point_cloud_is_the_marker_one_cable_length_below() -> None:
    quad = (0.0, 0.0, 2.0)
    markers = [(0.0, 0.0, 2.01), (0.5, 0.0, 1.0), (0.05, 0.02, 1.02), (3.0, 3.0, 1.0)]
    assert nearest_marker(markers, quad, 1.0, 0.3) == (0.05, 0.02, 1.02)
    assert nearest_marker([(0.0, 0.0, 2.01), (2.0, 0.0, 1.0)], quad, 1.0, 0.3) is None
    frame = Frame({"quad": Body(quad, (1, 0, 0, 0))}, points=tuple(markers))
    msg = json.loads(frame_message(frame, BodyMap("quad", None, cable_length=1.0), 0.0, 1)[0])
    assert msg["payload"] == {"p": [0.05, 0.02, 1.02], "valid": True}
    no_cloud = json.loads(frame_message(Frame(frame.bodies), BodyMap("quad"), 0.0, 2)[0])
    assert no_cloud["payload"] == {"valid": False}


def test_backend_configs_are_strings_and_mock_bodies_are_checked() -> None:
    assert backend_config("optitrack", "10.0.0.5:1510") == {"hostname": "10.0.0.5", "port_command": "1510"}
    assert backend_config("vicon", "vicon.lab:801") == {"hostname": "vicon.lab:801"}
    assert backend_config("qualisys", "qtm") == {"hostname": "qtm"}
    cfg = backend_config("mock", "", mock_bodies="quad(1,2,0.5,1,0,0,0)", mock_rate=200)
    assert cfg == {"rigid_bodies": "quad(1,2,0.5,1,0,0,0)", "frequency": "200"}
    assert all(isinstance(v, str) for v in cfg.values())
    assert parse_mock_bodies("quad(1,2,0.5,1,0,0,0);payload(1,2,-0.5,1,0,0,0)")["payload"].p == (
        1.0,
        2.0,
        -0.5,
    )
    from core.params import ParameterError

    for bad in ("quad(1,2,3)", "quad 1,2,3,1,0,0,0", "(1,2,3,1,0,0,0)", "quad(1,2,x,1,0,0,0)"):
        with pytest.raises(ParameterError):
            parse_mock_bodies(bad)


# ---------------------------------------------------------------------------------------- through the CLI


@pytest.mark.network
def test_mock_backend_end_to_end_publishes_valid_mocap(tmp_path: Path) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    bridge = spawn(
        ["mocap-bridge", "--system", "mock", "--mock-bodies", "quad(1,2,0.5,1,0,0,0);payload(1,2,-0.585,1,0,0,0)",
         "--mock-rate", "200", "--quad-body", "quad", "--payload-body", "payload", "--vehicle", "lab1",
         "--zenoh-listen", endpoint, "--stats-every", "1"],
        tmp_path / "bridge.log",
    )  # fmt: skip
    listener = MocapListener(endpoint, "lab1")
    try:
        first = listener.wait_for(lambda m: True)
        assert first is not None, (tmp_path / "bridge.log").read_text()
        assert listener.wait_for(lambda m: m["seq"] >= first["seq"] + 50) is not None
    finally:
        listener.close()
        stop(bridge)
    log = (tmp_path / "bridge.log").read_text()
    samples = [decode_mocap(raw) for raw in listener.raw]  # every message is a valid one
    assert all(s.quad_valid and s.payload_valid for s in samples)
    assert samples[-1].quad_p == (1.0, 2.0, 0.5)
    assert samples[-1].payload_p == pytest.approx((1.0, 2.0, -0.585))
    assert samples[-1].quad_q == (1.0, 0.0, 0.0, 0.0)
    seqs = [s.seq for s in samples]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    assert all(json.loads(raw)["stamp"] == "arrival" for raw in listener.raw)
    assert bridge.returncode == 0
    assert "bodies seen: payload, quad; 0 without payload, 0 without quad" in log.strip().splitlines()[-1]


def test_connect_timeout_is_a_one_line_error(tmp_path: Path) -> None:
    closed = free_port(socket.SOCK_DGRAM)  # nothing answers there
    t0 = time.monotonic()
    proc = subprocess.run(
        [*SWINGFREE, "mocap-bridge", "--system", "optitrack", "--host", f"127.0.0.1:{closed}", "--quad-body", "quad",
         "--connect-timeout", "1.5", "--zenoh-listen", f"tcp/127.0.0.1:{free_port()}"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    elapsed = time.monotonic() - t0
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert lines[0] == (
        "swingfree mocap-bridge: error: no answer from optitrack at 127.0.0.1 within 1.5 s (--connect-timeout)"
    )
    assert elapsed >= 1.5  # it waited for the timeout rather than failing on something else


def test_bad_bridge_options_are_one_line_errors(tmp_path: Path) -> None:
    cases = [
        (["--system", "mock", "--quad-body", "quad", "--mock-bodies", "quad(1,2)"], "must look like name("),
        (["--system", "mock", "--mock-bodies", "quad(1,2,0.5,1,0,0,0)"], "--quad-body NAME is required"),
        (["--quad-body", "quad"], "--system is required"),
        (["--system", "optitrack", "--quad-body", "q"], "--host is required for --system optitrack"),
        (["--mocap", "ros2", "--ros2-rigid-bodies", "/rigid_bodies"], "needs --quad-body"),
        (["--mocap", "ros2"], "needs --ros2-quad TOPIC"),
    ]
    for i, (extra, message) in enumerate(cases):
        if i == 0:  # one real process, as a shell would; the rest without an interpreter's start-up
            proc = subprocess.run(
                [*SWINGFREE, "mocap-bridge", *extra], cwd=ROOT, capture_output=True, text=True, timeout=120
            )
        else:
            proc = run_cli_in_process("mocap-bridge", *extra, cwd=ROOT)
        assert proc.returncode == 2, (extra, proc.stderr)
        assert len(proc.stderr.strip().splitlines()) == 1 and message in proc.stderr, (extra, proc.stderr)
