"""ROS 2 mocap topics over zenoh in, swingfree's ``mocap`` messages out (no ROS install needed).

Either two ``geometry_msgs/msg/PoseStamped`` topics (quadrotor and payload, as vrpn_mocap publishes them),
or one topic of all rigid bodies (``mocap4r2_msgs/msg/RigidBodies`` or
``motion_capture_tracking_interfaces/msg/NamedPoseArray``) in which the bodies are found by name. Each quadrotor
pose becomes one ``mocap`` message (docs/interfaces.md section 4) handed to ``on_mocap(arrival, payload)``,
the same sink the zenoh mocap subscription feeds. ``t`` is the ROS header stamp (s, the sender's clock;
``"stamp": "source"``), or the arrival time when a driver leaves the stamp at zero. With two topics the
payload is the latest payload pose if it is at most ``payload_max_age`` s older than the quadrotor pose.

Counted per topic, and dropped like a bad zenoh message: samples that do not decode (``bad``), stamps that
do not increase (``stale``); counted, not dropped: sequence gaps in rmw_zenoh's attachment (``seq_gaps``,
the number of samples missing).
"""

from __future__ import annotations

import contextlib
import json
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from core.params import ParameterError
from transports.ros2_cdr import NAMED_POSE_ARRAY, POSE_STAMPED, RIGID_BODIES, CdrError, Pose, PoseSet, decode
from transports.ros2_keys import dds_type, topic_key
from transports.zenoh_link import Sink, rmw_sequence_number, subscribe_keyed


@dataclass(frozen=True, slots=True)
class Ros2Topics:
    """Where the mocap comes from: ``quad``/``payload`` PoseStamped topics, or one ``rigid_bodies`` topic of
    ``rigid_bodies_type`` whose bodies ``quad_body``/``payload_body`` are. ``keys``: ``bridge`` or ``rmw``."""

    quad: str | None = None
    payload: str | None = None
    rigid_bodies: str | None = None
    rigid_bodies_type: str = RIGID_BODIES
    quad_body: str | None = None
    payload_body: str | None = None
    keys: str = "bridge"
    namespace: str = ""
    domain: int = 0
    payload_max_age: float = 0.1

    def __post_init__(self) -> None:
        if (self.rigid_bodies is None) == (self.quad is None):
            raise ValueError(
                "--mocap ros2 needs --ros2-quad TOPIC (and --ros2-payload) or --ros2-rigid-bodies TOPIC"
            )
        if self.rigid_bodies is not None and not self.quad_body:
            raise ValueError("--ros2-rigid-bodies needs --quad-body NAME (and --payload-body NAME)")
        if self.rigid_bodies_type not in (RIGID_BODIES, NAMED_POSE_ARRAY):
            raise ValueError(f"unsupported rigid-bodies type {self.rigid_bodies_type!r}")


@dataclass
class TopicCounters:
    """What arrived on one topic."""

    received: int = 0
    bad: int = 0
    stale: int = 0
    seq_gaps: int = 0
    last_stamp_ns: int | None = None
    last_seq: int | None = None


@dataclass
class Ros2Counters:
    """Counters of every topic and of the messages handed on."""

    topics: dict[str, TopicCounters] = field(default_factory=dict)
    published: int = 0
    without_payload: int = 0

    def line(self) -> str:
        parts = [
            f"{name}: {c.received} received, {c.bad} bad, {c.stale} stale, {c.seq_gaps} missing"
            for name, c in sorted(self.topics.items())
        ]
        return (
            f"ros2: {self.published} mocap published ({self.without_payload} without payload); "
            + "; ".join(parts)
        )


def _stamp_s(ps: PoseSet, arrival: float) -> tuple[float, str]:
    return (ps.stamp_ns * 1e-9, "source") if ps.stamp_ns else (arrival, "arrival")


def _message(t: float, stamp: str, seq: int, quad: Pose | None, payload: Pose | None) -> bytes:
    q = {"p": list(quad.p), "q": list(quad.q), "valid": True} if quad else {"valid": False}
    p = {"p": list(payload.p), "valid": True} if payload else {"valid": False}
    msg = {"t": t, "seq": seq, "frame": "z_up", "stamp": stamp, "quad": q, "payload": p}
    return json.dumps(msg, separators=(",", ":")).encode()


def _msgtype_from_key(key: str, default: str) -> str:
    for msgtype in (RIGID_BODIES, NAMED_POSE_ARRAY, POSE_STAMPED):
        if f"/{dds_type(msgtype)}/" in key:
            return msgtype
    return default


class Ros2MocapIn:
    """Subscribes to the ROS 2 topics on ``session`` and feeds ``on_mocap``; ``close()`` undeclares them.

    The handlers run on zenoh's threads; one lock orders them (two topics share the latest payload).
    """

    def __init__(
        self,
        session: Any,
        topics: Ros2Topics,
        on_mocap: Sink,
        clock: Callable[[], float] = time.monotonic,
        on_close: Callable[[str], None] | None = None,
    ) -> None:
        self.topics = topics
        self._on_close = on_close
        self.counters = Ros2Counters()
        self._on_mocap = on_mocap
        self._lock = threading.Lock()
        self._seq = 0
        self._latest_payload: tuple[int, Pose] | None = None
        self._subs: list[Any] = []
        wanted: list[tuple[str, str, str]] = []  # (topic, msgtype, role)
        if topics.rigid_bodies is not None:
            wanted.append((topics.rigid_bodies, topics.rigid_bodies_type, "bodies"))
        else:
            assert topics.quad is not None
            wanted.append((topics.quad, POSE_STAMPED, "quad"))
            if topics.payload is not None:
                wanted.append((topics.payload, POSE_STAMPED, "payload"))
        for topic, msgtype, role in wanted:
            self.counters.topics[topic] = TopicCounters()
            # under rmw the type chunk also takes a wildcard for the rigid-bodies topic: the key names the type
            key_type = "*" if role == "bodies" else None
            key = topic_key(topic, msgtype, topics.keys, namespace=topics.namespace, domain=topics.domain)
            if key_type and topics.keys == "rmw":
                key = key.rsplit("/", 2)[0] + "/*/*"
            self._subs.append(subscribe_keyed(session, key, self._handler(topic, msgtype, role), clock))

    def _handler(
        self, topic: str, msgtype: str, role: str
    ) -> Callable[[float, str, bytes, bytes | None], None]:
        def handle(arrival: float, key: str, payload: bytes, attachment: bytes | None) -> None:
            mt = _msgtype_from_key(key, msgtype) if role == "bodies" else msgtype
            with self._lock:
                self._receive(topic, mt, role, arrival, payload, attachment)

        return handle

    def _receive(
        self, topic: str, msgtype: str, role: str, arrival: float, payload: bytes, attachment: bytes | None
    ) -> None:
        c = self.counters.topics[topic]
        c.received += 1
        seq = rmw_sequence_number(attachment)
        if seq is not None:
            if c.last_seq is not None and seq > c.last_seq + 1:
                c.seq_gaps += seq - c.last_seq - 1
            c.last_seq = seq if c.last_seq is None else max(seq, c.last_seq)
        try:
            ps = decode(payload, msgtype, name=role)
        except CdrError:
            c.bad += 1
            return
        if ps.stamp_ns and c.last_stamp_ns is not None and ps.stamp_ns <= c.last_stamp_ns:
            c.stale += 1
            return
        c.last_stamp_ns = ps.stamp_ns or c.last_stamp_ns
        if role == "payload":
            self._latest_payload = (ps.stamp_ns, ps.poses[0])
            return
        if role == "quad":
            quad: Pose | None = ps.poses[0]
            load = None
            if self._latest_payload is not None:
                stamp, pose = self._latest_payload
                if ps.stamp_ns - stamp <= self.topics.payload_max_age * 1e9:
                    load = pose
        else:
            named = {p.name: p for p in ps.poses}
            quad = named.get(self.topics.quad_body or "")
            load = named.get(self.topics.payload_body or "") if self.topics.payload_body else None
        t, stamp_kind = _stamp_s(ps, arrival)
        self._seq += 1
        self.counters.published += 1
        self.counters.without_payload += load is None
        self._on_mocap(arrival, _message(t, stamp_kind, self._seq, quad, load))

    def close(self) -> None:
        """Undeclare the subscriptions; ``on_close`` gets the counters line once."""
        if self._subs and self._on_close is not None:
            self._on_close(self.counters.line())
        while self._subs:
            sub = self._subs.pop()
            with contextlib.suppress(Exception):  # the session may already be closed
                sub.undeclare()


def topics_from_args(args: Any) -> Ros2Topics:
    """The ``Ros2Topics`` of the ``--ros2-*`` options; ``ParameterError`` when they do not fit together."""
    try:
        return Ros2Topics(
            quad=args.ros2_quad,
            payload=args.ros2_payload,
            rigid_bodies=args.ros2_rigid_bodies,
            rigid_bodies_type=args.ros2_rigid_bodies_type,
            quad_body=getattr(args, "quad_body", None),
            payload_body=getattr(args, "payload_body", None),
            keys=args.ros2_keys,
            namespace=args.ros2_namespace,
            domain=args.ros2_domain,
        )
    except ValueError as exc:
        raise ParameterError(str(exc)) from None


MocapSource = Callable[[Any, Sink], Ros2MocapIn]


def mocap_source_from_args(args: Any) -> MocapSource | None:
    """For ``fly``/``serve``: None unless ``--mocap ros2``; else ``start(session, sink)`` that subscribes to
    the ROS 2 topics on the ground station's session and feeds its mocap sink (``put_mocap``). The topics
    are checked here, before any session opens."""
    if getattr(args, "mocap", None) != "ros2":
        return None
    if getattr(args, "mavlink", None):
        raise ParameterError(
            "--mocap ros2 does not combine with --mavlink: run mocap-bridge --mocap ros2 beside it"
        )
    topics = topics_from_args(args)

    def report(line: str) -> None:
        print(f"swingfree {getattr(args, 'command', '')}: {line}", file=sys.stderr, flush=True)

    return lambda session, sink: Ros2MocapIn(session, topics, sink, on_close=report)
