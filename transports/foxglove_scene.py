"""The Foxglove scene of a flight: one builder for the live server and the recorded MCAP (issue 26).

Pure except for the construction of ``foxglove-sdk`` messages: no I/O, threads or clock. The live server
(``transports/foxglove_link.py``) and the MCAP export (``app/recording/foxglove_export.py``) both call it, so
a live flight and its recording carry the same channels with the same schemas:

``/swingfree/<vehicle>/scene`` (``scene_topic``)
    ``foxglove.SceneUpdate`` of one ``SceneFrame``: entities ``quad`` (a flat body, two arms and four rotors,
    the front pair red, oriented by the attitude), ``cable`` (a line quadrotor to payload; dashed and
    orange when slack), ``payload`` (a sphere), ``target`` (a translucent green sphere), ``trail`` (a line
    strip of recent quadrotor positions, at most ``MAX_TRAIL_POINTS``), ``force`` (an arrow from the
    quadrotor along the commanded world force, ``FORCE_SCALE`` m per N) and ``floor`` (a thin
    ``FLOOR_SIZE`` square slab whose top is ``ground_z``). Every entity is in frame ``world`` (z up, m); an
    entity that cannot be drawn (payload unknown, no floor, no force) is deleted by the same update.
``/tf`` (``TF_TOPIC``)
    ``foxglove.FrameTransforms``: ``world`` to ``quad`` (position and attitude) and to ``payload``
    (position, no rotation).
``/swingfree/<vehicle>/state`` (``state_topic``)
    JSON (``STATE_SCHEMA``) of ``state_message``: errors, swing (deg), forces, estimates, mode and leg.
``/swingfree/<vehicle>/events`` (``events_topic``)
    ``foxglove.Log`` of ``log_message``: one per event of the flight.

Message timestamps are ``SceneFrame.t_ns`` (ns since the Unix epoch: recorded ``started_at + t``, live the
wall clock). ``topic_schemas`` gives each channel's encoding and schema; ``transports.foxglove_layout`` the
layout of ``docs/foxglove-layout.json``. Only this module and ``transports/foxglove_link.py`` import
``foxglove`` (tests/test_architecture.py).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from foxglove.messages import (
    ArrowPrimitive,
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneEntityDeletion,
    SceneEntityDeletionType,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

from core.params import ParameterError

Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]
Quat = tuple[float, float, float, float]

WORLD_FRAME = "world"
QUAD_FRAME = "quad"
PAYLOAD_FRAME = "payload"
TF_TOPIC = "/tf"
#: The entity ids of ``scene_update``.
ENTITY_IDS = ("quad", "cable", "payload", "target", "trail", "force", "floor")
FORCE_SCALE = 0.05  # m of arrow per N of commanded force (a hover of ~10.6 N: ~0.53 m)
FLOOR_SIZE = 12.0  # m, side of the floor slab, centred on the world origin
FLOOR_THICKNESS = 0.01  # m
PAYLOAD_DIAMETER = 0.1  # m
TARGET_DIAMETER = 0.12  # m
CABLE_THICKNESS = 0.01  # m
TRAIL_THICKNESS = 0.008  # m
#: A longer trail is thinned to at most this many points (each point costs ~0.4 us to build).
MAX_TRAIL_POINTS = 50
_ARM_SPAN = 0.45  # m, rotor centre to rotor centre across the diagonal
_ROTOR = 0.18  # m, rotor disc diameter
_DASH = 0.08  # m, dash length of a slack cable
_FORBIDDEN_IN_NAME = set("/*$?#@ \t\r\n")

_GREY = Color(r=0.25, g=0.25, b=0.28, a=1.0)
_ARM = Color(r=0.15, g=0.15, b=0.15, a=1.0)
_ROTOR_FRONT = Color(r=0.85, g=0.2, b=0.2, a=0.8)
_ROTOR_BACK = Color(r=0.3, g=0.3, b=0.35, a=0.8)
_CABLE_TAUT = Color(r=0.1, g=0.1, b=0.1, a=1.0)
_CABLE_SLACK = Color(r=1.0, g=0.55, b=0.0, a=1.0)
_PAYLOAD = Color(r=0.15, g=0.45, b=0.95, a=1.0)
_TARGET = Color(r=0.1, g=0.8, b=0.3, a=0.45)
_TRAIL = Color(r=0.55, g=0.3, b=0.85, a=0.8)
_FORCE = Color(r=0.95, g=0.75, b=0.1, a=0.9)
_FLOOR = Color(r=0.6, g=0.6, b=0.58, a=0.6)
_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_BODY_SIZE = Vector3(x=0.14, y=0.14, z=0.05)
_ARM_SIZE = Vector3(x=_ARM_SPAN, y=0.025, z=0.02)
_ROTOR_SIZE = Vector3(x=_ROTOR, y=_ROTOR, z=0.01)
_PAYLOAD_SIZE = Vector3(x=PAYLOAD_DIAMETER, y=PAYLOAD_DIAMETER, z=PAYLOAD_DIAMETER)
_TARGET_SIZE = Vector3(x=TARGET_DIAMETER, y=TARGET_DIAMETER, z=TARGET_DIAMETER)
_FLOOR_SLAB = Vector3(x=FLOOR_SIZE, y=FLOOR_SIZE, z=FLOOR_THICKNESS)
_S45 = math.sin(math.pi / 8.0)
_C45 = math.cos(math.pi / 8.0)
_D = _ARM_SPAN / (2.0 * math.sqrt(2.0))  # rotor offset along body x and y, m
_ROTOR_HEIGHT = 0.03  # m, rotor discs above the body centre (body z)
_ROTOR_SIGNS = (
    (1.0, 1.0),
    (1.0, -1.0),
    (-1.0, 1.0),
    (-1.0, -1.0),
)  # rotors at (sx _D, sy _D) in FLU; front first


@dataclass(frozen=True, slots=True)
class SceneFrame:
    """One moment of a flight, world frame z up, SI units."""

    t_ns: int  # the message's log time, ns (recorded: started_at + t; live: wall clock ns)
    vehicle: str
    quad: Vec3  # m (NaN: not known: no quadrotor, cable, trail or force drawn)
    attitude: Quat | None  # [w, x, y, z], body FLU to world; None: level
    payload: Vec3  # m (NaN: not known: no payload drawn)
    slack: bool  # the cable is slack
    target: Vec3  # m
    force: Vec3  # N, world
    trail: tuple[Vec3, ...]  # recent quadrotor positions, oldest first (m)
    ground_z: float | None  # m, the floor; None: no floor drawn


def check_vehicle(vehicle: str) -> str:
    """``vehicle`` if it can be one segment of a topic; ``ParameterError`` (one line) otherwise."""
    if not isinstance(vehicle, str) or not vehicle or _FORBIDDEN_IN_NAME & set(vehicle):
        raise ParameterError(
            f"vehicle name {vehicle!r} must be non-empty without '/', '*', '$', '?', '#', '@' or spaces"
        )
    return vehicle


def scene_topic(vehicle: str) -> str:
    """``/swingfree/<vehicle>/scene``: ``foxglove.SceneUpdate``."""
    return f"/swingfree/{check_vehicle(vehicle)}/scene"


def state_topic(vehicle: str) -> str:
    """``/swingfree/<vehicle>/state``: JSON of ``state_message`` (``STATE_SCHEMA``)."""
    return f"/swingfree/{check_vehicle(vehicle)}/state"


def events_topic(vehicle: str) -> str:
    """``/swingfree/<vehicle>/events``: ``foxglove.Log``."""
    return f"/swingfree/{check_vehicle(vehicle)}/events"


def timestamp(t_ns: int) -> Timestamp:
    """A Foxglove timestamp of ``t_ns`` ns since the Unix epoch (negative values clamp to 0)."""
    t_ns = max(0, int(t_ns))
    return Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _finite3(v: Vec3) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


def _unit_quat(q: Quat | None) -> Quat:
    """``q`` normalised, or the identity for None, a non-finite or a zero quaternion."""
    if q is None:
        return (1.0, 0.0, 0.0, 0.0)
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(n) and n > 1e-9):
        return (1.0, 0.0, 0.0, 0.0)
    return (w / n, x / n, y / n, z / n)


def _fox_quat(q: Quat) -> Quaternion:
    return Quaternion(x=q[1], y=q[2], z=q[3], w=q[0])


def _pose(p: Vec3, q: Quaternion = _IDENTITY) -> Pose:
    return Pose(position=Vector3(x=p[0], y=p[1], z=p[2]), orientation=q)


def _quad_entity(stamp: Timestamp, p: Vec3, q: Quat) -> SceneEntity:
    w, x, y, z = q  # the arms: the attitude turned by +-45 deg about body z
    arm_a = Quaternion(
        x=_C45 * x + _S45 * y, y=_C45 * y - _S45 * x, z=_C45 * z + _S45 * w, w=_C45 * w - _S45 * z
    )
    arm_b = Quaternion(
        x=_C45 * x - _S45 * y, y=_C45 * y + _S45 * x, z=_C45 * z - _S45 * w, w=_C45 * w + _S45 * z
    )
    body_q = _fox_quat(q)
    # the body axes in the world (columns of the rotation matrix), scaled to the rotor offsets
    d, h = _D, _ROTOR_HEIGHT
    bx = (d * (1 - 2 * (y * y + z * z)), d * 2 * (x * y + w * z), d * 2 * (x * z - w * y))
    by = (d * 2 * (x * y - w * z), d * (1 - 2 * (x * x + z * z)), d * 2 * (y * z + w * x))
    bz = (h * 2 * (x * z + w * y), h * 2 * (y * z - w * x), h * (1 - 2 * (x * x + y * y)))
    rotors = [
        CylinderPrimitive(
            pose=Pose(
                position=Vector3(
                    x=p[0] + sx * bx[0] + sy * by[0] + bz[0],
                    y=p[1] + sx * bx[1] + sy * by[1] + bz[1],
                    z=p[2] + sx * bx[2] + sy * by[2] + bz[2],
                ),
                orientation=body_q,
            ),
            size=_ROTOR_SIZE,
            bottom_scale=1.0,
            top_scale=1.0,
            color=_ROTOR_FRONT if sx > 0 else _ROTOR_BACK,
        )
        for sx, sy in _ROTOR_SIGNS
    ]
    centre = Vector3(x=p[0], y=p[1], z=p[2])
    return SceneEntity(
        timestamp=stamp,
        frame_id=WORLD_FRAME,
        id="quad",
        cubes=[
            CubePrimitive(pose=Pose(position=centre, orientation=body_q), size=_BODY_SIZE, color=_GREY),
            CubePrimitive(pose=Pose(position=centre, orientation=arm_a), size=_ARM_SIZE, color=_ARM),
            CubePrimitive(pose=Pose(position=centre, orientation=arm_b), size=_ARM_SIZE, color=_ARM),
        ],
        cylinders=rotors,
    )


def _cable_points(a: Vec3, b: Vec3, slack: bool) -> tuple[list[Point3], LinePrimitiveLineType]:
    if not slack:
        return [
            Point3(x=a[0], y=a[1], z=a[2]),
            Point3(x=b[0], y=b[1], z=b[2]),
        ], LinePrimitiveLineType.LineStrip
    d = (b[0] - a[0], b[1] - a[1], b[2] - a[2])
    n = max(1, min(200, int(math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]) / _DASH)))
    pts = [Point3(x=a[0] + d[0] * k / n, y=a[1] + d[1] * k / n, z=a[2] + d[2] * k / n) for k in range(n + 1)]
    if len(pts) % 2:  # a line list needs pairs: the dashes are every other segment
        pts.append(pts[-1])
    return pts, LinePrimitiveLineType.LineList


def _arrow_orientation(u: Vec3) -> Quaternion:
    """The rotation taking +x onto the unit vector ``u``."""
    w = 1.0 + u[0]
    if w < 1e-9:
        return Quaternion(x=0.0, y=0.0, z=1.0, w=0.0)
    n = math.sqrt(w * w + u[2] * u[2] + u[1] * u[1])
    return Quaternion(x=0.0, y=-u[2] / n, z=u[1] / n, w=w / n)


# Memoised primitives (values only, no state that changes a result): a trail point enters ~40 updates in a row,
# the target and the floor change seldom; building a Point3 costs ~0.4 us, finding it ~0.15 us.
@lru_cache(maxsize=2048)
def _trail_point(p: Vec3) -> Point3 | None:
    return Point3(x=p[0], y=p[1], z=p[2]) if _finite3(p) else None


@lru_cache(maxsize=64)
def _target_sphere(p: Vec3) -> SpherePrimitive:
    return SpherePrimitive(pose=_pose(p), size=_TARGET_SIZE, color=_TARGET)


@lru_cache(maxsize=16)
def _floor_slab(ground_z: float) -> CubePrimitive:
    return CubePrimitive(
        pose=_pose((0.0, 0.0, ground_z - 0.5 * FLOOR_THICKNESS)), size=_FLOOR_SLAB, color=_FLOOR
    )


def scene_update(frame: SceneFrame) -> SceneUpdate:
    """The ``foxglove.SceneUpdate`` of ``frame`` (entities of the module docstring, frame ``world``)."""
    stamp = timestamp(frame.t_ns)
    entities: list[SceneEntity] = []
    gone: list[str] = []
    quad_known = _finite3(frame.quad)
    payload_known = _finite3(frame.payload)
    if quad_known:
        entities.append(_quad_entity(stamp, frame.quad, _unit_quat(frame.attitude)))
    else:
        gone.append("quad")
    if quad_known and payload_known:
        points, kind = _cable_points(frame.quad, frame.payload, frame.slack)
        line = LinePrimitive(
            type=kind,
            thickness=CABLE_THICKNESS,
            points=points,
            color=_CABLE_SLACK if frame.slack else _CABLE_TAUT,
        )
        entities.append(SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="cable", lines=[line]))
    else:
        gone.append("cable")
    if payload_known:
        ball = SpherePrimitive(
            pose=_pose(frame.payload),
            size=_PAYLOAD_SIZE,
            color=_PAYLOAD,
        )
        entities.append(SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="payload", spheres=[ball]))
    else:
        gone.append("payload")
    if _finite3(frame.target):
        mark = _target_sphere(tuple(frame.target))
        entities.append(SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="target", spheres=[mark]))
    else:
        gone.append("target")
    recent = frame.trail
    if len(recent) > MAX_TRAIL_POINTS:  # every k-th position, ending with the newest
        recent = recent[len(recent) - 1 :: -math.ceil(len(recent) / MAX_TRAIL_POINTS)][::-1]
    trail = [q for q in map(_trail_point, recent) if q is not None]
    if len(trail) >= 2:
        line = LinePrimitive(thickness=TRAIL_THICKNESS, points=trail, color=_TRAIL)
        entities.append(SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="trail", lines=[line]))
    else:
        gone.append("trail")
    f = frame.force
    norm = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) if _finite3(f) else 0.0
    length = norm * FORCE_SCALE
    if quad_known and length > 0.02:
        head = min(0.08, 0.4 * length)
        arrow = ArrowPrimitive(
            pose=_pose(frame.quad, _arrow_orientation((f[0] / norm, f[1] / norm, f[2] / norm))),
            shaft_length=length - head,
            shaft_diameter=0.015,
            head_length=head,
            head_diameter=0.045,
            color=_FORCE,
        )
        entities.append(SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="force", arrows=[arrow]))
    else:
        gone.append("force")
    gz = frame.ground_z
    if gz is not None and math.isfinite(gz):
        slab = _floor_slab(float(gz))
        entities.append(SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="floor", cubes=[slab]))
    else:
        gone.append("floor")
    deletions = [
        SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.MatchingId, id=i) for i in gone
    ]
    return SceneUpdate(deletions=deletions, entities=entities)


def frame_transforms(frame: SceneFrame) -> FrameTransforms:
    """``world`` to ``quad`` (position, attitude) and to ``payload`` (position), each only when known."""
    stamp = timestamp(frame.t_ns)
    out: list[FrameTransform] = []
    if _finite3(frame.quad):
        p = frame.quad
        out.append(
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD_FRAME,
                child_frame_id=QUAD_FRAME,
                translation=Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=_fox_quat(_unit_quat(frame.attitude)),
            )
        )
    if _finite3(frame.payload):
        p = frame.payload
        out.append(
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD_FRAME,
                child_frame_id=PAYLOAD_FRAME,
                translation=Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=_IDENTITY,
            )
        )
    return FrameTransforms(transforms=out)


def _num(v: float) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


#: The numeric fields of ``state_message`` and their units, in order (JSON numbers, null when not finite).
STATE_FIELDS: dict[str, str] = {
    "t": "s", "x": "m", "y": "m", "z": "m", "dx": "m/s", "dy": "m/s", "dz": "m/s", "x_d": "m", "y_d": "m",
    "z_d": "m", "e_x": "m", "e_y": "m", "e_z": "m", "e_norm": "m", "gamma_x": "deg", "gamma_y": "deg",
    "dgamma_x": "deg/s", "dgamma_y": "deg/s", "swing": "deg", "f_x": "N", "f_y": "N", "f_z": "N", "mp_hat": "kg",
}  # fmt: skip

STATE_SCHEMA: dict[str, Any] = {
    "title": "swingfree.State",
    "description": "One control tick for Foxglove's Plot panel: world frame z up; e = position - target; "
    "swing = the cable's angle from the vertical; extra keys are numbers, booleans or strings.",
    "type": "object",
    "properties": {
        **{name: {"type": ["number", "null"], "description": unit} for name, unit in STATE_FIELDS.items()},
        "mode": {"type": "string"},
        "leg": {"type": "integer"},
    },
    "required": [*STATE_FIELDS, "mode", "leg"],
}


def state_message(
    t: float,
    q: Vec5,
    dq: Vec5,
    target: Vec3,
    force: Vec3,
    mp_hat: float,
    mode: str,
    leg: int,
    **extra: float | bool | str | None,
) -> dict[str, Any]:
    """The JSON-ready state of one tick (``STATE_FIELDS``; angles in degrees, the rest SI, world frame).

    ``q = (x, y, z, gamma_x, gamma_y)`` (m, rad), ``dq`` their rates (m/s, rad/s), ``target`` (m), ``force``
    (N), ``mp_hat`` (kg). ``extra`` keys are added as given (floats: None when not finite), e.g.
    ``cx_hat``, ``tension`` (N) or ``slack``. Non-finite numbers become None (strict JSON).
    """
    x, y, z, gx, gy = (float(v) for v in q)
    ex, ey, ez = x - float(target[0]), y - float(target[1]), z - float(target[2])
    c = math.cos(gx) * math.cos(gy)  # the cable's angle from the vertical
    swing = math.degrees(math.acos(min(1.0, max(-1.0, c)))) if math.isfinite(c) else math.nan
    values = (
        *(t, x, y, z, dq[0], dq[1], dq[2], target[0], target[1], target[2], ex, ey, ez),
        math.sqrt(ex * ex + ey * ey + ez * ez),
        *(math.degrees(gx), math.degrees(gy), math.degrees(float(dq[3])), math.degrees(float(dq[4])), swing),
        *(force[0], force[1], force[2], mp_hat),
    )
    out: dict[str, Any] = {k: _num(v) for k, v in zip(STATE_FIELDS, values, strict=True)}
    out["mode"] = str(mode)
    out["leg"] = int(leg)
    for key, value in extra.items():
        out[key] = _num(value) if isinstance(value, float | int) and not isinstance(value, bool) else value
    return out


#: Event kinds logged as warnings; every other kind is ``Info``, and any event into ``kill`` an error.
WARNING_KINDS = frozenset(
    {"failsafe", "gain_refused", "gain_revert", "gains_rejected", "legs_refused", "autopilot_link"}
)


def _clean(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, Mapping):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    return v


def log_message(t_ns: int, kind: str, details: Mapping[str, Any]) -> Log:
    """A ``foxglove.Log`` of one event at ``t_ns`` ns: name ``swingfree``, message ``kind`` then the details as
    compact JSON; level Error for an event whose ``to`` is ``kill``, Warning for ``WARNING_KINDS``, else Info."""
    if details.get("to") == "kill" or kind == "kill":
        level = LogLevel.Error
    else:
        level = LogLevel.Warning if kind in WARNING_KINDS else LogLevel.Info
    text = json.dumps(_clean(dict(details)), separators=(",", ":"), allow_nan=False, default=str)
    return Log(
        timestamp=timestamp(t_ns),
        level=level,
        message=f"{kind} {text}" if details else str(kind),
        name="swingfree",
    )


@dataclass(frozen=True, slots=True)
class TopicSchema:
    """A channel of the scene: its topic, message encoding and schema (as an MCAP writer registers them)."""

    topic: str
    message_encoding: str  # "protobuf" or "json"
    schema_name: str  # e.g. "foxglove.SceneUpdate"
    schema_encoding: str  # "protobuf" (a FileDescriptorSet) or "jsonschema"
    schema_data: bytes


def topic_schemas(vehicle: str) -> tuple[TopicSchema, ...]:
    """The scene, ``/tf``, events and state channels of ``vehicle``, in that order."""
    out = []
    for topic, kind in (
        (scene_topic(vehicle), SceneUpdate),
        (TF_TOPIC, FrameTransforms),
        (events_topic(vehicle), Log),
    ):
        schema = kind.get_schema()
        out.append(TopicSchema(topic, "protobuf", schema.name, schema.encoding, bytes(schema.data)))
    state = json.dumps(STATE_SCHEMA, separators=(",", ":")).encode()
    out.append(TopicSchema(state_topic(vehicle), "json", "swingfree.State", "jsonschema", state))
    return tuple(out)
