"""Into the lab: the mocap bridge's frame rate with motioncapture's mock backend, and the cost of one ROS 2 sample.

Prints:
- the mock backend's rate (frames/s read through ``MocapSystem.next_frame``) against the rate asked for; the
  mock sleeps ``int(1000 / rate)`` ms per frame, so the ceiling is below the asked rate;
- the bridge's own cost per frame (``frame_message``: body mapping, Y-up conversion, JSON) in microseconds;
- the CDR decode cost (``rosbags``) per ``PoseStamped``, ``RigidBodies`` (two bodies) and ``NamedPoseArray``
  message, and the whole ROS 2 path per sample (decode + swingfree message), against the baseline measured
  in the same run: ``decode_mocap`` of the JSON message the ground station reads anyway.
Usage: .venv/bin/python benchmarks/lab_bridge.py [--rate 200] [--seconds 3] [--n 5000]
"""

from __future__ import annotations

import argparse
import time

from app.lab.mocap_bridge import BodyMap, frame_message
from app.lab.ros2_in import _message
from transports.codec import decode_mocap
from transports.mocap_systems import backend_config, open_system
from transports.ros2_cdr import (
    NAMED_POSE_ARRAY,
    POSE_STAMPED,
    RIGID_BODIES,
    Pose,
    decode,
    encode_named_pose_array,
    encode_pose_stamped,
    encode_rigid_bodies,
)


def per_call_us(fn: object, n: int) -> float:
    call = fn  # type: ignore[assignment]
    for _ in range(200):  # warm up (the quaternion algebra may compile on first use)
        call()  # type: ignore[operator]
    t0 = time.perf_counter()
    for _ in range(n):
        call()  # type: ignore[operator]
    return (time.perf_counter() - t0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--n", type=int, default=5000)
    a = ap.parse_args()

    bodies = "quad(1,2,0.5,1,0,0,0);payload(1,2,-0.585,1,0,0,0)"
    system = open_system("mock", backend_config("mock", "", mock_bodies=bodies, mock_rate=a.rate), 5.0)
    frames, t0 = 0, time.monotonic()
    while time.monotonic() - t0 < a.seconds:
        frame = system.next_frame()
        frames += 1
    rate = frames / (time.monotonic() - t0)
    print(
        f"mock backend: {rate:.1f} frames/s read at --mock-rate {a.rate:g} ({rate / a.rate:.2f} of the asked rate)"
    )
    bmap = BodyMap("quad", "payload", up="y")
    bridge_us = per_call_us(lambda: frame_message(frame, bmap, 1.0, 1), a.n)
    print(f"bridge per frame (map, Y-up, JSON): {bridge_us:.1f} us")

    quad, load = (
        Pose("1", (1.0, 2.0, 0.5), (1.0, 0.0, 0.0, 0.0)),
        Pose("2", (1.0, 2.0, -0.6), (1.0, 0.0, 0.0, 0.0)),
    )
    baseline_msg = _message(1.0, "source", 1, quad, load)
    base_us = per_call_us(lambda: decode_mocap(baseline_msg), a.n)
    print(f"baseline decode_mocap (JSON, {len(baseline_msg)} B): {base_us:.1f} us")
    samples = {
        POSE_STAMPED: encode_pose_stamped(1, "world", quad.p, quad.q),
        RIGID_BODIES: encode_rigid_bodies(1, 1, (quad, load)),
        NAMED_POSE_ARRAY: encode_named_pose_array(1, (quad, load)),
    }
    for msgtype, raw in samples.items():
        us = per_call_us(lambda raw=raw, msgtype=msgtype: decode(raw, msgtype, "quad"), a.n)
        whole = per_call_us(
            lambda raw=raw, msgtype=msgtype: _message(
                1.0, "source", 1, decode(raw, msgtype, "q").poses[0], None
            ),
            a.n,
        )
        print(
            f"CDR {msgtype} ({len(raw)} B): decode {us:.1f} us ({us / base_us:.1f}x the baseline), "
            f"decode + mocap message {whole:.1f} us"
        )


if __name__ == "__main__":
    main()
