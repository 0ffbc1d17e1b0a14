"""ROS 2 mocap messages <-> CDR bytes with ``rosbags`` (no ROS install); pure, no session.

Read: ``geometry_msgs/msg/PoseStamped`` (vrpn_mocap), ``mocap4r2_msgs/msg/RigidBodies`` (mocap4r2 drivers,
numeric body names) and ``motion_capture_tracking_interfaces/msg/NamedPoseArray`` (motion_capture_tracking).
The two custom types are registered from their ``.msg`` text into a Jazzy typestore. Written (for
``--ros2-publish``): ``geometry_msgs/msg/PoseStamped`` and ``geometry_msgs/msg/Vector3Stamped``.
Positions in m, quaternions returned ``[w, x, y, z]`` (ROS orders them x, y, z, w), stamps in ns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
RIGID_BODIES = "mocap4r2_msgs/msg/RigidBodies"
NAMED_POSE_ARRAY = "motion_capture_tracking_interfaces/msg/NamedPoseArray"
MOCAP_TYPES = (POSE_STAMPED, RIGID_BODIES, NAMED_POSE_ARRAY)

_CUSTOM_MSG = {
    "mocap4r2_msgs/msg/Marker": (
        "int8 USE_NAME=0\nint8 USE_INDEX=1\nint8 USE_BOTH=2\n\n"
        "int8 id_type\nint32 marker_index\nstring marker_name\ngeometry_msgs/Point translation\n"
    ),
    "mocap4r2_msgs/msg/RigidBody": "string rigid_body_name\nMarker[] markers\ngeometry_msgs/Pose pose\n",
    RIGID_BODIES: "std_msgs/Header header\nuint32 frame_number\nmocap4r2_msgs/RigidBody[] rigidbodies\n",
    "motion_capture_tracking_interfaces/msg/NamedPose": "string name\ngeometry_msgs/Pose pose\n",
    NAMED_POSE_ARRAY: "std_msgs/Header header\nNamedPose[] poses\n",
}


def _typestore() -> Any:
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for name, text in _CUSTOM_MSG.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


TYPESTORE = _typestore()


class CdrError(ValueError):
    """A sample that is not a valid CDR message of the expected type (one line)."""


@dataclass(frozen=True, slots=True)
class Pose:
    """One named pose of a ROS 2 message: position ``p`` (m), attitude ``q`` ``[w, x, y, z]``."""

    name: str
    p: tuple[float, float, float]
    q: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class PoseSet:
    """The poses of one message and its header stamp (ns since the epoch of the sender's ROS clock)."""

    stamp_ns: int
    frame_id: str
    poses: tuple[Pose, ...]


def _pose(name: str, pose: Any) -> Pose:
    pos, o = pose.position, pose.orientation
    return Pose(
        name, (float(pos.x), float(pos.y), float(pos.z)), (float(o.w), float(o.x), float(o.y), float(o.z))
    )


def _stamp_ns(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def decode(payload: bytes, msgtype: str, name: str = "") -> PoseSet:
    """The poses of a CDR ``payload`` of ``msgtype`` (one of ``MOCAP_TYPES``); a ``PoseStamped`` is named
    ``name``. ``CdrError`` if the bytes are not such a message or hold a number that is not finite."""
    try:
        msg = TYPESTORE.deserialize_cdr(payload, msgtype)
    except Exception as exc:  # rosbags raises struct, index, unicode and its own errors on bad bytes
        raise CdrError(f"not a CDR {msgtype}: {type(exc).__name__}") from None
    if msgtype == POSE_STAMPED:
        poses: tuple[Pose, ...] = (_pose(name, msg.pose),)
    elif msgtype == RIGID_BODIES:
        poses = tuple(_pose(str(rb.rigid_body_name), rb.pose) for rb in msg.rigidbodies)
    elif msgtype == NAMED_POSE_ARRAY:
        poses = tuple(_pose(str(np_.name), np_.pose) for np_ in msg.poses)
    else:
        raise ValueError(f"unsupported message type {msgtype!r}")
    for pose in poses:
        if not all(map(math.isfinite, (*pose.p, *pose.q))):
            raise CdrError(f"{msgtype} body {pose.name!r} has a number that is not finite")
    return PoseSet(_stamp_ns(msg.header), str(msg.header.frame_id), poses)


def _header(stamp_ns: int, frame_id: str) -> Any:
    t = TYPESTORE.types
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return t["std_msgs/msg/Header"](
        stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
    )


def _ros_pose(p: tuple[float, float, float], q: tuple[float, float, float, float]) -> Any:
    t = TYPESTORE.types
    return t["geometry_msgs/msg/Pose"](
        position=t["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
        orientation=t["geometry_msgs/msg/Quaternion"](x=q[1], y=q[2], z=q[3], w=q[0]),
    )


def encode_pose_stamped(
    stamp_ns: int, frame_id: str, p: tuple[float, float, float], q: tuple[float, float, float, float]
) -> bytes:
    """A ``PoseStamped`` as CDR (little endian): position ``p`` (m), attitude ``q`` ``[w, x, y, z]``."""
    msg = TYPESTORE.types[POSE_STAMPED](header=_header(stamp_ns, frame_id), pose=_ros_pose(p, q))
    return bytes(TYPESTORE.serialize_cdr(msg, POSE_STAMPED))


def encode_vector3_stamped(stamp_ns: int, frame_id: str, v: tuple[float, float, float]) -> bytes:
    """A ``Vector3Stamped`` as CDR (a force in N, for instance)."""
    t = TYPESTORE.types
    vector = t["geometry_msgs/msg/Vector3"](x=v[0], y=v[1], z=v[2])
    msg = t[VECTOR3_STAMPED](header=_header(stamp_ns, frame_id), vector=vector)
    return bytes(TYPESTORE.serialize_cdr(msg, VECTOR3_STAMPED))


def encode_rigid_bodies(stamp_ns: int, frame_number: int, poses: tuple[Pose, ...]) -> bytes:
    """A ``mocap4r2_msgs/msg/RigidBodies`` as CDR (what a mocap4r2 driver publishes; for tests and rehearsal)."""
    t = TYPESTORE.types
    bodies = [
        t["mocap4r2_msgs/msg/RigidBody"](rigid_body_name=b.name, markers=[], pose=_ros_pose(b.p, b.q))
        for b in poses
    ]
    msg = t[RIGID_BODIES](header=_header(stamp_ns, "world"), frame_number=frame_number, rigidbodies=bodies)
    return bytes(TYPESTORE.serialize_cdr(msg, RIGID_BODIES))


def encode_named_pose_array(stamp_ns: int, poses: tuple[Pose, ...]) -> bytes:
    """A ``NamedPoseArray`` as CDR (what motion_capture_tracking publishes; for tests and rehearsal)."""
    t = TYPESTORE.types
    named = [
        t["motion_capture_tracking_interfaces/msg/NamedPose"](name=b.name, pose=_ros_pose(b.p, b.q))
        for b in poses
    ]
    msg = t[NAMED_POSE_ARRAY](header=_header(stamp_ns, "world"), poses=named)
    return bytes(TYPESTORE.serialize_cdr(msg, NAMED_POSE_ARRAY))
