"""The OptiTrack path: ``mocap-bridge --system optitrack`` (motioncapture's NatNet client) against a small fake
NatNet 3.1 server on 127.0.0.1, written here from the packet layout the client parses.

The server answers the client's NAT_CONNECT (server info: NatNet 3.1, unicast, its data port) and
NAT_REQUEST_MODELDEF (two rigid bodies, ``quad`` id 1 and ``payload`` id 2), and streams FRAME OF MOCAP DATA
packets to 127.0.0.1:<data port>. Its positions are Motive's: Y up. The test switches the payload's
tracking flag off and sees ``valid: false``; with ``--up y`` the bridge publishes z-up positions and attitudes.
"""

from __future__ import annotations

import math
import re
import socket
import struct
import threading
from pathlib import Path

import pytest
from test_mocap_bridge import MocapListener, free_port, spawn, stop

from transports.codec import decode_mocap, from_world, quat_from_world

pytestmark = pytest.mark.network

NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST_MODELDEF, NAT_MODELDEF, NAT_FRAMEOFDATA = 0, 1, 4, 5, 7
S = math.sqrt(0.5)


class FakeNatNet:
    """A NatNet 3.1 server: command socket on ``command_port``, frames sent to ``data_port`` at ``rate`` Hz."""

    version = (3, 1, 0, 0)

    def __init__(self, bodies: dict[int, str], rate: float = 120.0) -> None:
        self.bodies = bodies
        self.rate = rate
        self.poses: dict[int, tuple[tuple[float, float, float], tuple[float, float, float, float]]] = {}
        self.tracked: dict[int, bool] = dict.fromkeys(bodies, True)
        self.lock = threading.Lock()
        self.cmd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.cmd.bind(("127.0.0.1", 0))
        self.cmd.settimeout(0.1)
        self.command_port = self.cmd.getsockname()[1]
        self.data_port = free_port(socket.SOCK_DGRAM)
        self.data = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.frame_number = 0
        self.requests: list[int] = []
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._serve, self._stream)]

    def __enter__(self) -> FakeNatNet:
        for t in self._threads:
            t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(2.0)
        self.cmd.close()
        self.data.close()

    # the two replies on the command socket
    def server_info(self) -> bytes:
        body = struct.pack(
            "<256s4s4sQH?4s", b"Motive", bytes((3, 1, 0, 0)), bytes(self.version), 1_000_000, self.data_port,
            False, bytes(4),
        )  # fmt: skip
        return struct.pack("<HH", NAT_SERVERINFO, len(body)) + body

    def model_def(self) -> bytes:
        out = struct.pack("<i", len(self.bodies))
        for body_id, name in self.bodies.items():
            out += struct.pack("<i", 1) + name.encode() + b"\0"  # dataset type 1: rigid body
            out += struct.pack("<iifffi", body_id, -1, 0.0, 0.0, 0.0, 0)  # id, parent, offsets, no markers
        return struct.pack("<HH", NAT_MODELDEF, len(out)) + out

    def frame(self) -> bytes:
        with self.lock:
            self.frame_number += 1
            out = struct.pack("<iii", self.frame_number, 0, 0)  # frame, no marker sets, no other markers
            out += struct.pack("<i", len(self.poses))
            for body_id, (p, q) in self.poses.items():
                params = 0x01 if self.tracked[body_id] else 0x00
                out += struct.pack("<i3f4ffh", body_id, *p, q[1], q[2], q[3], q[0], 0.0001, params)
        out += struct.pack("<iiii", 0, 0, 0, 0)  # skeletons, labeled markers, force plates, devices
        out += struct.pack("<IIdQQQhi", 0, 0, self.frame_number / self.rate, 0, 0, 0, 0, 0)
        return struct.pack("<HH", NAT_FRAMEOFDATA, len(out)) + out

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                packet, client = self.cmd.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            message = struct.unpack_from("<H", packet)[0]
            self.requests.append(message)
            if message == NAT_CONNECT:
                self.cmd.sendto(self.server_info(), client)
            elif message == NAT_REQUEST_MODELDEF:
                self.cmd.sendto(self.model_def(), client)

    def _stream(self) -> None:
        while not self._stop.wait(1.0 / self.rate):
            if self.poses:
                self.data.sendto(self.frame(), ("127.0.0.1", self.data_port))


def test_natnet_31_y_up_stream_and_an_untracked_payload(tmp_path: Path) -> None:
    quad_world, payload_world = (1.0, 2.0, 0.5), (1.2, 2.1, -0.5)
    yaw90 = (S, 0.0, 0.0, S)  # world z-up attitude of the quadrotor: 90 deg yaw
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    with FakeNatNet({1: "quad", 2: "payload"}) as server:
        server.poses = {
            1: (from_world("y_up", quad_world), quat_from_world("y_up", yaw90)),
            2: (from_world("y_up", payload_world), (1.0, 0.0, 0.0, 0.0)),
        }
        bridge = spawn(
            ["mocap-bridge", "--system", "optitrack", "--host", f"127.0.0.1:{server.command_port}",
             "--quad-body", "quad", "--payload-body", "payload", "--up", "y", "--zenoh-listen", endpoint,
             "--stats-every", "1"],
            tmp_path / "bridge.log",
        )  # fmt: skip
        listener = MocapListener(endpoint)
        try:
            tracked = listener.wait_for(lambda m: m["payload"]["valid"])
            assert tracked is not None, (tmp_path / "bridge.log").read_text()
            with server.lock:
                server.tracked[2] = False  # the payload marker is occluded from now on
            untracked = listener.wait_for(lambda m: not m["payload"]["valid"])
            assert untracked is not None, (tmp_path / "bridge.log").read_text()
        finally:
            listener.close()
            stop(bridge)
    # the client connected twice (the timeout probe, then for real) and asked for the model each time
    assert server.requests.count(NAT_CONNECT) >= 2 and NAT_REQUEST_MODELDEF in server.requests
    sample = decode_mocap(json_bytes(tracked))
    assert sample.quad_p == pytest.approx(quad_world, abs=1e-6)
    assert sample.payload_p == pytest.approx(payload_world, abs=1e-6)
    assert sample.quad_q == pytest.approx(yaw90, abs=1e-6)
    gone = decode_mocap(json_bytes(untracked))
    assert gone.quad_valid and gone.quad_p == pytest.approx(quad_world, abs=1e-6)
    assert not gone.payload_valid
    assert bridge.returncode == 0  # SIGTERM ends it cleanly, with a last statistics line
    last = (tmp_path / "bridge.log").read_text().strip().splitlines()[-1]
    assert re.search(r"bodies seen: payload, quad; [1-9][0-9]* without payload, 0 without quad", last), last


def json_bytes(msg: dict[str, object]) -> bytes:
    import json

    return json.dumps(msg).encode()
