"""The mocap bridge: rigid-body frames from a mocap system in, swingfree's ``mocap`` messages out.

Each frame becomes one message (docs/interfaces.md section 4) in the world frame (z up): the quadrotor is the
body named ``quad_body``; the payload is the body named ``payload_body`` or, without one, the marker of the
point cloud nearest to one cable length below the quadrotor (where the backend gives a point cloud). A body
absent from the frame was not tracked: it is sent with ``valid: false``. With ``up = "y"`` (Motive's default)
positions convert as ``(x, y, z) -> (x, -z, y)`` and attitudes with the same rotation. The backends give no
timestamp, so ``t`` is the bridge's monotonic clock at arrival (s) and the message says so
(``"stamp": "arrival"``). Positions in m, quaternions ``[w, x, y, z]``.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

from transports.codec import quat_to_world, to_world
from transports.mocap_systems import Body, Frame

Vec3 = tuple[float, float, float]
UP_FRAME = {"z": "z_up", "y": "y_up"}


@dataclass(frozen=True, slots=True)
class BodyMap:
    """Which rigid bodies are the quadrotor and the payload, and how the system's axes stand.

    ``cable_length`` (m) places the expected payload for the point-cloud search; ``max_marker_offset`` (m) is
    how far from that spot a marker may be and still be taken for the payload.
    """

    quad_body: str
    payload_body: str | None = None
    up: str = "z"
    cable_length: float = 1.0
    max_marker_offset: float = 0.3

    def __post_init__(self) -> None:
        if self.up not in UP_FRAME:
            raise ValueError(f"--up must be z or y, got {self.up!r}")


def nearest_marker(
    points: Sequence[Vec3], quad_p: Vec3, cable_length: float, max_offset: float
) -> Vec3 | None:
    """The marker nearest to ``cable_length`` below ``quad_p`` (world frame, z up, m), or None if none lies
    within ``max_offset`` of that spot. Markers within 5 cm of the quadrotor (its own) are never taken."""
    target = (quad_p[0], quad_p[1], quad_p[2] - cable_length)
    best: Vec3 | None = None
    best_d = max_offset
    for m in points:
        if math.dist(m, quad_p) < 0.05:
            continue
        d = math.dist(m, target)
        if d <= best_d:
            best, best_d = m, d
    return best


def _world_body(body: Body, frame: str) -> tuple[Vec3, tuple[float, float, float, float]]:
    return to_world(frame, body.p), quat_to_world(frame, body.q)


def frame_message(frame: Frame, bodies: BodyMap, t: float, seq: int) -> tuple[bytes, bool, bool]:
    """The ``mocap`` message of one frame, stamped ``t`` (s, arrival), and whether quad and payload were seen."""
    mframe = UP_FRAME[bodies.up]
    quad: dict[str, object] = {"valid": False}
    payload: dict[str, object] = {"valid": False}
    quad_p: Vec3 | None = None
    qb = frame.bodies.get(bodies.quad_body)
    if qb is not None:
        quad_p, q = _world_body(qb, mframe)
        quad = {"p": list(quad_p), "q": list(q), "valid": True}
    if bodies.payload_body is not None:
        pb = frame.bodies.get(bodies.payload_body)
        if pb is not None:
            payload = {"p": list(to_world(mframe, pb.p)), "valid": True}
    elif frame.points is not None and quad_p is not None:
        world_points = [to_world(mframe, m) for m in frame.points]
        m = nearest_marker(world_points, quad_p, bodies.cable_length, bodies.max_marker_offset)
        if m is not None:
            payload = {"p": list(m), "valid": True}
    msg = {"t": t, "seq": seq, "frame": "z_up", "stamp": "arrival", "quad": quad, "payload": payload}
    return json.dumps(msg, separators=(",", ":")).encode(), bool(quad["valid"]), bool(payload["valid"])


@dataclass
class BridgeStats:
    """Counters of a bridge run; ``snapshot`` gives the figures the statistics line prints."""

    frames: int = 0
    without_quad: int = 0
    without_payload: int = 0
    last_frame_at: float | None = None
    bodies_seen: set[str] = field(default_factory=set)

    def line(self, now: float, since: float, frames_since: int) -> str:
        """One statistics line: frame rate (Hz) since the last line, bodies seen, frames without payload,
        and the age of the last frame (s)."""
        rate = frames_since / (now - since) if now > since else 0.0
        age = "none yet" if self.last_frame_at is None else f"{now - self.last_frame_at:.3f} s"
        seen = ", ".join(sorted(self.bodies_seen)) or "none"
        return (
            f"mocap-bridge: {rate:.1f} Hz, {self.frames} frames, bodies seen: {seen}; "
            f"{self.without_payload} without payload, {self.without_quad} without quad; last frame {age} ago"
        )


class FrameSource(Protocol):
    def next_frame(self) -> Frame: ...


def run_bridge(
    source: FrameSource,
    bodies: BodyMap,
    publish: Callable[[bytes], None],
    stop: threading.Event,
    *,
    report: Callable[[str], None],
    stats_every: float = 5.0,
    duration: float | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> BridgeStats:
    """Read frames in a daemon thread and publish one message per frame until ``stop`` is set (or
    ``duration`` s of wall time pass); ``report`` gets a statistics line every ``stats_every`` s and at
    the end. A frame source that stops answering leaves the statistics to show the age of the last frame."""
    stats = BridgeStats()
    failure: list[BaseException] = []
    lock = threading.Lock()

    def reader() -> None:
        seq = 0
        try:
            while not stop.is_set():
                frame = source.next_frame()
                now = clock()
                seq += 1
                payload, quad_ok, payload_ok = frame_message(frame, bodies, now, seq)
                publish(payload)
                with lock:
                    stats.frames += 1
                    stats.without_quad += not quad_ok
                    stats.without_payload += not payload_ok
                    stats.last_frame_at = now
                    stats.bodies_seen.update(frame.bodies)
        except BaseException as exc:  # handed to the main thread, which reports it as one line
            failure.append(exc)
            stop.set()

    thread = threading.Thread(target=reader, name="mocap-reader", daemon=True)
    thread.start()
    started = last = clock()
    frames_at_last = 0
    end = None if duration is None else started + duration
    while not stop.is_set():
        wait = stats_every if end is None else min(stats_every, max(0.0, end - clock()))
        stop.wait(wait)
        now = clock()
        with lock:
            frames = stats.frames
            report(stats.line(now, last, frames - frames_at_last))
        last, frames_at_last = now, frames
        if end is not None and now >= end:
            stop.set()
    thread.join(1.0)
    if failure:
        raise failure[0]
    return stats
