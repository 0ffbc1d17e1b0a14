"""``fly --mocap ros2``: the ground station flies on ROS 2 mocap (mocap4r2 RigidBodies under rmw_zenoh keys)
published from this process's zenoh session on 127.0.0.1, answering with ``cmd``; the flight is recorded."""

from __future__ import annotations

import threading
from pathlib import Path

import pytest
from test_mocap_bridge import free_port, spawn, stop

from app.recording.logfile import read_log
from transports.ros2_cdr import RIGID_BODIES, TYPESTORE, Pose, encode_rigid_bodies
from transports.ros2_keys import topic_key
from transports.zenoh_link import open_session, rmw_attachment, subscribe_keyed

pytestmark = pytest.mark.network
T0 = 1_765_000_000_000_000_000  # ns


def test_fly_on_ros2_rigid_bodies(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    folder = tmp_path / "flight"
    cfg = tmp_path / "live.toml"
    cfg.write_text("[live]\nwait_for_mocap_s = 60.0\n")  # a hang guard only: a busy machine starts slowly
    fly = spawn(
        ["fly", "--mocap", "ros2", "--ros2-rigid-bodies", "/rigid_bodies", "--ros2-keys", "rmw",
         "--quad-body", "1", "--payload-body", "2", "--zenoh-listen", endpoint, "--duration", "2", "--config", str(cfg),
         "--out", str(folder), "--no-report", "--flights", str(tmp_path / "library"),
         "--set", "scenario.x0=0.2", "--set", "scenario.y0=-0.7", "--set", "scenario.z0=-1.65"],
        tmp_path / "fly.log",
    )  # fmt: skip
    session = open_session(connect=[endpoint])
    cmds: list[bytes] = []
    sub = subscribe_keyed(session, "swingfree/quad1/cmd", lambda a, k, p, att: cmds.append(p))
    key = topic_key("/rigid_bodies", RIGID_BODIES, "rmw", type_hash=TYPESTORE.hash_rihs01(RIGID_BODIES))
    done = threading.Event()

    def vehicle() -> None:
        """A vehicle on its stand, seen by a mocap4r2 driver at 100 Hz (one sample lost every 50)."""
        seq = 0
        while not done.wait(0.01):
            seq += 2 if seq % 50 == 49 else 1
            stamp = T0 + seq * 10_000_000
            bodies = (
                Pose("1", (0.2, -0.7, -1.65), (1, 0, 0, 0)),
                Pose("2", (0.2, -0.7, -2.735), (1, 0, 0, 0)),
            )
            session.put(key, encode_rigid_bodies(stamp, seq, bodies), attachment=rmw_attachment(seq, stamp))

    pub = threading.Thread(target=vehicle, daemon=True)
    pub.start()
    try:
        fly.wait(180)
    finally:
        done.set()
        pub.join(2.0)
        sub.undeclare()
        session.close()
        stop(fly)
    log = (tmp_path / "fly.log").read_text()
    assert fly.returncode == 0, log
    flown = read_log(folder)
    assert flown.metadata["source"] == "zenoh"
    assert len(flown.frame) > 0  # (how long depends on the failsafes a loaded machine may trigger)
    assert flown.metadata["q0"][:3] == pytest.approx([0.2, -0.7, -1.65], abs=1e-6)  # the ROS 2 pose
    assert cmds  # the ground station answered on swingfree/quad1/cmd
    assert "ros2:" in log and "missing" in log  # the ROS 2 counters are reported


def test_serve_live_station_shows_the_vehicle_from_ros2_pose_stamped(tmp_path: Path) -> None:
    """``serve --mocap ros2`` wiring, without a browser: the live station's mailbox holds the latest mocap,
    converted from the two vrpn_mocap PoseStamped topics (bridge keys), before anyone presses Start."""
    import argparse
    import json
    import time

    from app.ground.dashboard import start_live_station
    from app.lab.ros2_in import mocap_source_from_args
    from app.station.settings import LiveSettings
    from core.scenarios import case
    from transports.ros2_cdr import encode_pose_stamped

    args = argparse.Namespace(
        mocap="ros2", ros2_quad="/vrpn_mocap/quad/pose", ros2_payload="/vrpn_mocap/load/pose",
        ros2_rigid_bodies=None, ros2_rigid_bodies_type=RIGID_BODIES, ros2_keys="bridge", ros2_namespace="",
        ros2_domain=0, command="serve",
    )  # fmt: skip
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ground = start_live_station(
        "127.0.0.1", free_port(), tmp_path / "library", case(1), "adaptive", LiveSettings(), vehicle="quad1",
        listen=[endpoint], mocap_source=mocap_source_from_args(args),
    )  # fmt: skip
    ros = open_session(connect=[endpoint])
    try:
        mailbox = ground.session.mailbox  # type: ignore[union-attr]
        deadline = time.monotonic() + 60
        stamp = T0
        while time.monotonic() < deadline and mailbox.latest is None:
            stamp += 10_000_000
            ros.put(
                "vrpn_mocap/load/pose", encode_pose_stamped(stamp, "world", (0.3, -0.5, -2.7), (1, 0, 0, 0))
            )
            ros.put(
                "vrpn_mocap/quad/pose", encode_pose_stamped(stamp, "world", (0.3, -0.5, -1.6), (1, 0, 0, 0))
            )
            time.sleep(0.02)
        assert mailbox.latest is not None
        msg = json.loads(mailbox.latest[1])
        assert msg["quad"]["p"] == [0.3, -0.5, -1.6] and msg["payload"]["p"] == [0.3, -0.5, -2.7]
    finally:
        ros.close()
        ground.close()
