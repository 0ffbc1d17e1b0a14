"""ROS 2 mocap topics over zenoh: real CDR samples (rosbags) published from a second zenoh session on 127.0.0.1
under the zenoh-bridge-ros2dds and rmw_zenoh key layouts, read by ``Ros2MocapIn`` and by
``mocap-bridge --mocap ros2`` (which republishes them as swingfree mocap), and ``--ros2-publish``."""

from __future__ import annotations

import json
import re
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import zenoh
from test_mocap_bridge import MocapListener, free_port, spawn, stop

from app.lab.ros2_in import Ros2MocapIn, Ros2Topics
from transports.codec import decode_mocap, encode_cmd
from transports.ros2_cdr import (
    NAMED_POSE_ARRAY,
    POSE_STAMPED,
    RIGID_BODIES,
    TYPESTORE,
    VECTOR3_STAMPED,
    CdrError,
    Pose,
    decode,
    encode_named_pose_array,
    encode_pose_stamped,
    encode_rigid_bodies,
)
from transports.ros2_keys import HUMBLE_TYPE_HASH, topic_key
from transports.zenoh_link import open_session, rmw_attachment, subscribe_keyed

T0 = 1_765_000_000_000_000_000  # a ROS stamp (ns)
MS = 1_000_000
JAZZY_POSE_HASH = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8"


def wait_for(predicate: Any, timeout: float = 60.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.02)
    return bool(predicate())


# ------------------------------------------------------------------------------------------ keys and CDR


def test_key_layouts_of_both_bridges_and_both_distributions() -> None:
    assert topic_key("/vrpn_mocap/quad/pose", POSE_STAMPED, "bridge") == "vrpn_mocap/quad/pose"
    assert topic_key("/rigid_bodies", RIGID_BODIES, "bridge", namespace="/lab1") == "lab1/rigid_bodies"
    sub = topic_key("/vrpn_mocap/quad/pose", POSE_STAMPED, "rmw")
    assert sub == "0/vrpn_mocap/quad/pose/geometry_msgs::msg::dds_::PoseStamped_/*"
    jazzy = topic_key("/vrpn_mocap/quad/pose", POSE_STAMPED, "rmw", type_hash=JAZZY_POSE_HASH)
    humble = topic_key("/vrpn_mocap/quad/pose", POSE_STAMPED, "rmw", type_hash=HUMBLE_TYPE_HASH)
    for published in (jazzy, humble):
        assert zenoh.KeyExpr(sub).intersects(zenoh.KeyExpr(published))
    assert TYPESTORE.hash_rihs01(POSE_STAMPED) == JAZZY_POSE_HASH  # what a Jazzy node puts in its keys
    assert topic_key("/poses", NAMED_POSE_ARRAY, "rmw", domain=7).startswith(
        "7/poses/motion_capture_tracking_interfaces::msg::dds_::NamedPoseArray_/"
    )


def test_cdr_round_trips_of_the_three_mocap_types() -> None:
    quad = Pose("1", (1.0, 2.0, 0.5), (0.5, 0.5, 0.5, 0.5))
    load = Pose("2", (1.0, 2.0, -0.6), (1.0, 0.0, 0.0, 0.0))
    ps = decode(encode_pose_stamped(T0, "world", quad.p, quad.q), POSE_STAMPED, "quad")
    assert ps.stamp_ns == T0 and ps.poses == (Pose("quad", quad.p, quad.q),)
    assert decode(encode_rigid_bodies(T0, 3, (quad, load)), RIGID_BODIES).poses == (quad, load)
    assert decode(encode_named_pose_array(T0, (quad,)), NAMED_POSE_ARRAY).poses == (quad,)
    raw = encode_pose_stamped(T0, "world", quad.p, quad.q)
    assert raw[:4] == b"\x00\x01\x00\x00"  # CDR little-endian encapsulation, as ROS 2 sends it
    with pytest.raises(CdrError):
        decode(raw[:20], POSE_STAMPED)
    with pytest.raises(CdrError):
        decode(encode_pose_stamped(T0, "world", (float("nan"), 0.0, 0.0), quad.q), POSE_STAMPED)


# ------------------------------------------------------------------------------------ in process, live


class Pair:
    """Two zenoh sessions on loopback: ``ros`` (the ROS 2 side) and ``ground`` (where Ros2MocapIn runs)."""

    def __init__(self) -> None:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.ground = open_session(listen=[endpoint])
        self.ros = open_session(connect=[endpoint])
        self.got: list[bytes] = []
        self.lock = threading.Lock()

    def sink(self, arrival: float, payload: bytes) -> None:
        with self.lock:
            self.got.append(payload)

    def close(self) -> None:
        self.ros.close()
        self.ground.close()


def _ready(pair: Pair, put: Any) -> None:
    """Publish warm-up samples until the first one arrives (the subscription has propagated)."""
    assert wait_for(lambda: (put(), bool(pair.got))[1], 60.0)


def test_bridge_layout_pose_stamped_quad_and_payload() -> None:
    pair = Pair()
    topics = Ros2Topics(quad="/vrpn_mocap/quad/pose", payload="/vrpn_mocap/load/pose", keys="bridge")
    source = Ros2MocapIn(pair.ground, topics, pair.sink)
    stamp = [T0]

    def put(quad_p: tuple[float, float, float] = (1.0, 2.0, 0.5), dt_ns: int = 10 * MS) -> None:
        stamp[0] += dt_ns
        pair.ros.put(
            "vrpn_mocap/load/pose", encode_pose_stamped(stamp[0], "world", (1.0, 2.0, -0.6), (1, 0, 0, 0))
        )
        pair.ros.put("vrpn_mocap/quad/pose", encode_pose_stamped(stamp[0], "world", quad_p, (1, 0, 0, 0)))

    try:
        _ready(pair, put)
        n = len(pair.got)
        put((1.5, 2.0, 0.5))
        # Warm-up samples still in flight may land after ``n`` was read: wait for this frame itself.
        assert wait_for(lambda: any(decode_mocap(raw).quad_p == (1.5, 2.0, 0.5) for raw in pair.got[n:]))
        raw = next(raw for raw in pair.got[n:] if decode_mocap(raw).quad_p == (1.5, 2.0, 0.5))
        sample = decode_mocap(raw)
        assert sample.payload_valid and sample.payload_p == (1.0, 2.0, -0.6)
        assert sample.t == pytest.approx(stamp[0] * 1e-9)  # the ROS stamp, not the arrival
        assert json.loads(raw)["stamp"] == "source"
        # a stale quad stamp (older than the last) is dropped and counted; garbage is counted as bad
        n = len(pair.got)
        pair.ros.put(
            "vrpn_mocap/quad/pose", encode_pose_stamped(stamp[0] - 50 * MS, "world", (9, 9, 9), (1, 0, 0, 0))
        )
        pair.ros.put("vrpn_mocap/quad/pose", b"\x00\x01\x00\x00not a pose")
        put((1.6, 2.0, 0.5))
        assert wait_for(lambda: len(pair.got) > n)
        c = source.counters.topics["/vrpn_mocap/quad/pose"]
        assert wait_for(lambda: c.stale == 1 and c.bad == 1)
        assert all(decode_mocap(raw).quad_p != (9.0, 9.0, 9.0) for raw in pair.got)
        # payload topic silent for longer than payload_max_age: the payload is untracked
        stamp[0] += 500 * MS
        n = len(pair.got)
        pair.ros.put(
            "vrpn_mocap/quad/pose", encode_pose_stamped(stamp[0], "world", (1.7, 2.0, 0.5), (1, 0, 0, 0))
        )
        assert wait_for(lambda: any(decode_mocap(raw).quad_p == (1.7, 2.0, 0.5) for raw in pair.got[n:]))
        late = next(decode_mocap(raw) for raw in pair.got[n:] if decode_mocap(raw).quad_p == (1.7, 2.0, 0.5))
        assert not late.payload_valid
    finally:
        source.close()
        pair.close()


@pytest.mark.parametrize(
    ("msgtype", "type_hash"), [(RIGID_BODIES, "jazzy"), (NAMED_POSE_ARRAY, HUMBLE_TYPE_HASH)]
)
def test_rmw_layout_rigid_bodies_with_sequence_gaps(msgtype: str, type_hash: str) -> None:
    pair = Pair()
    topic = "/rigid_bodies" if msgtype == RIGID_BODIES else "/poses"
    topics = Ros2Topics(rigid_bodies=topic, quad_body="1", payload_body="2", keys="rmw")  # type from the key
    source = Ros2MocapIn(pair.ground, topics, pair.sink)
    hash_chunk = TYPESTORE.hash_rihs01(msgtype) if type_hash == "jazzy" else type_hash
    key = topic_key(topic, msgtype, "rmw", type_hash=hash_chunk)
    seq = [0]

    def put(skip: int = 0, with_payload: bool = True) -> None:
        seq[0] += 1 + skip
        stamp = T0 + seq[0] * 5 * MS
        bodies = [Pose("1", (0.5, -1.0, 1.2), (1.0, 0.0, 0.0, 0.0))]
        if with_payload:
            bodies.append(Pose("2", (0.5, -1.0, 0.1), (1.0, 0.0, 0.0, 0.0)))
        cdr = (
            encode_rigid_bodies(stamp, seq[0], tuple(bodies))
            if msgtype == RIGID_BODIES
            else encode_named_pose_array(stamp, tuple(bodies))
        )
        pair.ros.put(key, cdr, attachment=rmw_attachment(seq[0], stamp))

    try:
        _ready(pair, put)
        n = len(pair.got)
        put(skip=3)  # three samples lost on the way
        put(with_payload=False)  # the payload is not tracked in this frame
        # Warm-up samples still in flight may land after ``n`` was read: wait for the last frame sent (one
        # publisher on one key arrives in order), not for a count.
        assert wait_for(lambda: len(pair.got) >= n + 2 and not decode_mocap(pair.got[-1]).payload_valid)
        c = source.counters.topics[topic]
        assert c.seq_gaps == 3 and c.bad == 0
        tracked, untracked = decode_mocap(pair.got[-2]), decode_mocap(pair.got[-1])
        assert tracked.quad_p == (0.5, -1.0, 1.2) and tracked.payload_p == (0.5, -1.0, 0.1)
        assert untracked.quad_valid and not untracked.payload_valid
        assert "3 missing" in source.counters.line()
    finally:
        source.close()
        pair.close()


# ------------------------------------------------------------------------------------- through the CLI


@pytest.mark.network
def test_mocap_bridge_republishes_ros2_rigid_bodies_and_publishes_the_force(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bridge = spawn(
        ["mocap-bridge", "--mocap", "ros2", "--ros2-rigid-bodies", "/rigid_bodies", "--ros2-keys", "rmw",
         "--quad-body", "1", "--payload-body", "2", "--ros2-publish", "--zenoh-listen", endpoint,
         "--stats-every", "1"],
        tmp_path / "bridge.log",
    )  # fmt: skip
    listener = MocapListener(endpoint)
    forces: list[Any] = []
    key = topic_key("/rigid_bodies", RIGID_BODIES, "rmw", type_hash=TYPESTORE.hash_rihs01(RIGID_BODIES))
    force_key = topic_key("/swingfree/quad1/force", VECTOR3_STAMPED, "rmw")
    sub = subscribe_keyed(
        listener.session,
        force_key,
        lambda a, k, p, att: forces.append(TYPESTORE.deserialize_cdr(p, VECTOR3_STAMPED)),
    )
    seq = [0]

    def put(skip: int = 0) -> None:
        seq[0] += 1 + skip
        stamp = T0 + seq[0] * 5 * MS
        bodies = (Pose("1", (0.2, -0.7, 1.65), (1, 0, 0, 0)), Pose("2", (0.2, -0.7, 0.6), (1, 0, 0, 0)))
        listener.session.put(
            key, encode_rigid_bodies(stamp, seq[0], bodies), attachment=rmw_attachment(seq[0], stamp)
        )

    try:
        assert wait_for(lambda: (put(), bool(listener.messages))[1], 90.0), (
            tmp_path / "bridge.log"
        ).read_text()
        put(skip=2)
        assert listener.wait_for(lambda m: m["seq"] >= 2) is not None
        sample = decode_mocap(listener.raw[-1])
        assert sample.quad_p == (0.2, -0.7, 1.65) and sample.payload_p == (0.2, -0.7, 0.6)
        from transports.codec import Command

        cmd = Command(
            t=1.0, seq=1, mocap_seq=1, mode="track", force=(0.1, -0.2, 10.5), q=(1, 0, 0, 0), thrust=0.5
        )
        assert wait_for(
            lambda: (listener.session.put("swingfree/quad1/cmd", encode_cmd(cmd)), bool(forces))[1]
        )
        v = forces[-1].vector
        assert (v.x, v.y, v.z) == (0.1, -0.2, 10.5) and forces[-1].header.frame_id == "world"
    finally:
        sub.undeclare()
        listener.close()
        stop(bridge)
    last = (tmp_path / "bridge.log").read_text().strip().splitlines()[-1]
    assert re.search(r"/rigid_bodies: \d+ received, 0 bad, 0 stale, 2 missing", last), last
