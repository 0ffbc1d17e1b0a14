"""Bytes <-> the zenoh messages of docs/interfaces.md section 4 (pure; no session, no clock).

Decoders raise ``DecodeError`` whose ``reason`` is one short word for counting (``size``, ``json``,
``non_finite``, ``shape``, ``frame``) and whose message says what was wrong; nothing they return holds a NaN
or an infinity where a number is needed. Mocap is converted to the world frame here, at the boundary:
``z_up`` (identity), ``y_up`` (OptiTrack: world = ``(x, -z, y)``), ``ned`` (world = ``(x, -y, -z)``); the
body axes of a rigid body change with the same rotation (so an FRD body in ``ned`` becomes FLU).
Positions in m, forces in N, times in s, quaternions ``[w, x, y, z]``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import msgspec

from core.attitude import quat_conjugate, quat_multiply
from core.estimation import MocapSample, Quat, Vec3
from core.log_schema import MODES
from core.params import Gains, as_dict

MAX_MESSAGE_BYTES = 65536
#: Bound on the magnitude of a mocap ``seq`` (exclusive): every integer below it is exact in a float64.
MAX_SEQ = 2**53
FRAMES = ("z_up", "y_up", "ned")
_S = math.sqrt(0.5)
#: Rotation taking each mocap frame to the world frame, as a quaternion ``[w, x, y, z]``.
FRAME_ROTATION: dict[str, Quat] = {
    "z_up": (1.0, 0.0, 0.0, 0.0),
    "y_up": (_S, _S, 0.0, 0.0),  # +90 deg about x
    "ned": (0.0, 1.0, 0.0, 0.0),  # 180 deg about x
}
NAN3: Vec3 = (math.nan, math.nan, math.nan)
# msgspec parses and writes a mocap or cmd message in a fifth of the time json takes (0.5 against 3 us per
# sample, 0.8 against 3.7 per command, on this project's 2-core machine); both run once per mocap sample.
_JSON_DECODER = msgspec.json.Decoder()
_JSON_ENCODER = msgspec.json.Encoder()


class DecodeError(ValueError):
    """A message that is dropped; ``reason`` is a short word for the counters."""

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


def _loads(payload: bytes | bytearray | memoryview | str) -> Any:
    if isinstance(payload, memoryview):
        payload = payload.tobytes()
    if len(payload) > MAX_MESSAGE_BYTES:
        raise DecodeError("size", f"message of {len(payload)} bytes exceeds {MAX_MESSAGE_BYTES}")
    try:
        return _JSON_DECODER.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError, RecursionError):
        pass  # not strict JSON (NaN, Infinity, a number beyond float64) or not JSON: json.loads decides
    try:
        # NaN and Infinity parse (json's default, as Python's json writes them) and are rejected where a
        # number is used, so an untracked body may carry them. No keyword arguments: with any, json.loads
        # builds a new decoder per message (45 us per mocap sample instead of 22 here).
        return json.loads(payload)
    except (ValueError, TypeError, RecursionError) as exc:
        raise DecodeError("json", f"not JSON: {str(exc).splitlines()[0][:80]}") from None


def _number(value: object, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise DecodeError("shape", f"{what} must be a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise DecodeError("non_finite", f"{what} is not finite")
    return v


def _vector(value: object, n: int, what: str) -> tuple[float, ...]:
    if type(value) is not list or len(value) != n:
        raise DecodeError("shape", f"{what} must be a list of {n} numbers")
    ints = False
    for v in value:
        t = type(v)
        if t is not float:
            if t is not int:  # also rejects bool, whose type is bool
                raise DecodeError("shape", f"{what} must be a list of {n} numbers")
            ints = True
    out = tuple(map(float, value)) if ints else tuple(value)
    if not all(map(math.isfinite, out)):
        raise DecodeError("non_finite", f"{what} is not finite")
    return out


def _object(value: object, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise DecodeError("shape", f"{what} must be a JSON object")
    return value


def _integer(value: object, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise DecodeError("shape", f"{what} must be an integer")
    return value


# ------------------------------------------------------------------------------------------- rotations


def to_world(frame: str, p: Vec3) -> Vec3:
    """A position (m) in mocap ``frame`` expressed in the world frame."""
    x, y, z = p
    if frame == "y_up":
        return (x, -z, y)
    if frame == "ned":
        return (x, -y, -z)
    return (x, y, z)


def from_world(frame: str, p: Vec3) -> Vec3:
    """A world position (m) expressed in mocap ``frame`` (the inverse of ``to_world``)."""
    x, y, z = p
    if frame == "y_up":
        return (x, z, -y)
    if frame == "ned":
        return (x, -y, -z)
    return (x, y, z)


def quat_to_world(frame: str, q: Quat) -> Quat:
    """A body-to-mocap-frame attitude as body-to-world, both sets of axes rotated by the frame change."""
    if frame == "z_up":  # the world's own axes: the rotation is the identity (two products per sample saved)
        return q
    r = FRAME_ROTATION[frame]
    return quat_multiply(quat_multiply(r, q), quat_conjugate(r))


def quat_from_world(frame: str, q: Quat) -> Quat:
    """The inverse of ``quat_to_world``."""
    if frame == "z_up":
        return q
    r = FRAME_ROTATION[frame]
    return quat_multiply(quat_multiply(quat_conjugate(r), q), r)


# ----------------------------------------------------------------------------------------------- mocap


def _body(msg: Mapping[str, Any], key: str, frame: str, required: bool) -> tuple[Vec3, bool, Quat | None]:
    if key not in msg:
        if required:
            raise DecodeError("shape", f"mocap has no {key!r} body")
        return NAN3, False, None
    body = _object(msg[key], key)
    valid = body.get("valid", True)
    if not isinstance(valid, bool):
        raise DecodeError("shape", f"{key}.valid must be true or false")
    if not valid:
        return NAN3, False, None  # not tracked: whatever else it carries is ignored
    if "p" not in body:
        raise DecodeError("shape", f"{key}.p is missing")
    p = _vector(body["p"], 3, f"{key}.p")
    qv = _vector(body["q"], 4, f"{key}.q") if body.get("q") is not None else None
    p_world, q = _world_body(key, frame, p, qv)
    return p_world, True, q


def _world_body(
    key: str, frame: str, p: tuple[float, ...], qv: tuple[float, ...] | None
) -> tuple[Vec3, Quat | None]:
    """A tracked body's position and attitude (if any) in the world frame; the attitude normalised."""
    p_world = to_world(frame, (p[0], p[1], p[2]))
    if qv is None:
        return p_world, None
    n = math.sqrt(sum(v * v for v in qv))
    if not 0.5 < n < 1.5:
        raise DecodeError("shape", f"{key}.q is not a unit quaternion (norm {n:.3g})")
    return p_world, quat_to_world(frame, (qv[0] / n, qv[1] / n, qv[2] / n, qv[3] / n))


class _BodyMessage(msgspec.Struct):
    """A body of a ``mocap`` message as msgspec checks it (``_decode_mocap_typed``)."""

    p: tuple[float, float, float] | msgspec.UnsetType = msgspec.UNSET
    valid: bool = True
    q: tuple[float, float, float, float] | None = None


class _MocapMessage(msgspec.Struct):
    """A ``mocap`` message as msgspec checks it: unknown keys ignored, as ``decode_mocap`` does."""

    t: float
    seq: int
    quad: _BodyMessage
    payload: _BodyMessage | msgspec.UnsetType = msgspec.UNSET
    frame: str = "z_up"


_MOCAP_DECODER = msgspec.json.Decoder(_MocapMessage)


def _typed_body(
    key: str, body: _BodyMessage | msgspec.UnsetType, frame: str
) -> tuple[Vec3, bool, Quat | None] | None:
    if isinstance(body, msgspec.UnsetType) or not body.valid:
        return NAN3, False, None
    if isinstance(body.p, msgspec.UnsetType):
        return None
    p_world, q = _world_body(key, frame, body.p, body.q)
    return p_world, True, q


def _decode_mocap_typed(payload: bytes | bytearray | memoryview | str) -> MocapSample | None:
    """``decode_mocap`` of a well-formed message, checked by msgspec in C (a third of the time); None for
    anything else (a malformed message, a NaN, an untracked body with odd fields): ``decode_mocap`` decides."""
    if len(payload) > MAX_MESSAGE_BYTES:
        return None
    try:
        msg = _MOCAP_DECODER.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError, RecursionError):
        return None
    frame = msg.frame
    if not -MAX_SEQ < msg.seq < MAX_SEQ or frame not in FRAMES:
        return None
    quad = _typed_body("quad", msg.quad, frame)  # the quadrotor first: its errors come first, as there
    if quad is None:
        return None
    body = _typed_body("payload", msg.payload, frame)
    if body is None:
        return None
    return MocapSample(msg.t, msg.seq, quad[0], quad[1], body[0], body[1], quad[2])


def decode_mocap(payload: bytes | bytearray | memoryview | str) -> MocapSample:
    """A ``mocap`` message as a world-frame ``MocapSample``; ``DecodeError`` if it is not a valid one.

    ``frame`` defaults to ``z_up``, ``valid`` to true, ``quad.q`` and ``payload`` may be omitted (an omitted
    payload is untracked). A body with ``valid: false`` needs no position.
    """
    if isinstance(payload, memoryview):
        payload = payload.tobytes()
    sample = _decode_mocap_typed(payload)
    return sample if sample is not None else decode_mocap_checked(payload)


def decode_mocap_checked(payload: bytes | bytearray | memoryview | str) -> MocapSample:
    """``decode_mocap`` by json and Python checks alone: its reference, and the path of every message msgspec's
    typed decoding does not take (its errors name what was wrong)."""
    msg = _object(_loads(payload), "mocap")
    t = _number(msg.get("t"), "t")
    seq = _integer(msg.get("seq"), "seq")
    if not -MAX_SEQ < seq < MAX_SEQ:  # the gate keeps seq in a float64; beyond 2**53 it would round
        raise DecodeError("shape", f"seq must be an integer of magnitude below 2**53, got {seq}")
    frame = msg.get("frame", "z_up")
    if frame not in FRAMES:
        raise DecodeError("frame", f"frame must be one of {', '.join(FRAMES)}, got {frame!r}")
    quad_p, quad_valid, quad_q = _body(msg, "quad", frame, required=True)
    payload_p, payload_valid, _ = _body(msg, "payload", frame, required=False)
    return MocapSample(
        t=t,
        seq=seq,
        quad_p=quad_p,
        quad_valid=quad_valid,
        payload_p=payload_p,
        payload_valid=payload_valid,
        quad_q=quad_q,
    )


def _jsonable3(v: Vec3) -> list[float] | None:
    return [v[0], v[1], v[2]] if all(math.isfinite(x) for x in v) else None


def encode_mocap(sample: MocapSample, frame: str = "z_up") -> bytes:
    """A world-frame sample as a ``mocap`` message in ``frame``."""
    quad: dict[str, Any] = {"valid": sample.quad_valid}
    if sample.quad_valid:
        quad["p"] = list(from_world(frame, sample.quad_p))
        if sample.quad_q is not None:
            quad["q"] = list(quat_from_world(frame, sample.quad_q))
    payload: dict[str, Any] = {"valid": sample.payload_valid}
    if sample.payload_valid:
        payload["p"] = list(from_world(frame, sample.payload_p))
    msg = {"t": sample.t, "seq": sample.seq, "frame": frame, "quad": quad, "payload": payload}
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()


# ------------------------------------------------------------------------------------------------- cmd


@dataclass(frozen=True, slots=True)
class Command:
    """A ``cmd`` message: ground-station time ``t`` (s), its ``seq``, the ``mocap_seq`` it answers (or None),
    the mode, the world force (N), the attitude setpoint ``q`` and the normalised thrust (0-1)."""

    t: float
    seq: int
    mocap_seq: int | None
    mode: str
    force: Vec3
    q: Quat
    thrust: float


def encode_cmd(cmd: Command) -> bytes:
    """``cmd`` as JSON; ``ValueError`` if a number is not finite (the loop never produces one)."""
    return encode_cmd_values(cmd.t, cmd.seq, cmd.mocap_seq, cmd.mode, cmd.force, cmd.q, cmd.thrust)


def encode_cmd_values(
    t: float, seq: int, mocap_seq: int | None, mode: str, force: Vec3, q: Quat, thrust: float
) -> bytes:
    """The ``cmd`` of these values (those of ``Command``) as JSON, without building a ``Command`` first (the
    station's steady tick sends it before it builds any value); ``ValueError`` as ``encode_cmd``."""
    f = force
    if not all(map(math.isfinite, (t, *f, *q, thrust))) or mode not in MODES:
        raise ValueError(f"cmd with a non-finite number or an unknown mode: {(t, seq, mode, f, q, thrust)}")
    return _JSON_ENCODER.encode(
        {
            "t": float(t),
            "seq": int(seq),
            "mocap_seq": None if mocap_seq is None else int(mocap_seq),
            "mode": mode,
            "force": (float(f[0]), float(f[1]), float(f[2])),
            "q": (float(q[0]), float(q[1]), float(q[2]), float(q[3])),
            "thrust": float(thrust),
        }
    )


def decode_cmd(payload: bytes | bytearray | memoryview | str) -> Command:
    """A ``cmd`` message; ``DecodeError`` if it is not a valid one."""
    msg = _object(_loads(payload), "cmd")
    mode = msg.get("mode")
    if mode not in MODES:
        raise DecodeError("shape", f"mode must be one of {', '.join(MODES)}")
    mseq = msg.get("mocap_seq")
    f = _vector(msg.get("force"), 3, "force")
    q = _vector(msg.get("q"), 4, "q")
    thrust = _number(msg.get("thrust"), "thrust")
    if not 0.0 <= thrust <= 1.0:
        raise DecodeError("shape", "thrust must lie in [0, 1]")
    return Command(
        t=_number(msg.get("t"), "t"),
        seq=_integer(msg.get("seq"), "seq"),
        mocap_seq=None if mseq is None else _integer(mseq, "mocap_seq"),
        mode=str(mode),
        force=(f[0], f[1], f[2]),
        q=(q[0], q[1], q[2], q[3]),
        thrust=thrust,
    )


# ----------------------------------------------------------------------------------------------- state


def _clean(value: Any) -> Any:
    """Non-finite floats as null, tuples as lists, recursively (JSON has no NaN)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def encode_state(state: Mapping[str, Any]) -> bytes:
    """A ``state`` message from a mapping of plain values (non-finite numbers become null)."""
    return json.dumps(_clean(dict(state)), separators=(",", ":"), allow_nan=False).encode()


def decode_json_object(payload: bytes | bytearray | memoryview | str, what: str) -> dict[str, Any]:
    """Any of our JSON-object messages (``state``, ``gains``) parsed but not interpreted."""
    return _object(_loads(payload), what)


# ----------------------------------------------------------------------------------------------- gains


def encode_gains(gains: Gains) -> bytes:
    """The ``gains`` queryable's answer: ``{name: value}`` of every gain."""
    return json.dumps(as_dict(gains), separators=(",", ":"), allow_nan=False).encode()


def decode_gains_set(payload: bytes | bytearray | memoryview | str) -> dict[str, object]:
    """A ``gains/set`` message: a non-empty partial ``{name: value}`` object.

    Only the shape is checked here; names and values are validated by ``core.params.with_values``, the
    same check the dashboard sliders use.
    """
    msg = _object(_loads(payload), "gains/set")
    if not msg:
        raise DecodeError("shape", "gains/set must name at least one gain")
    return dict(msg)


# -------------------------------------------------------------------------------------------- operator

OPERATOR_ACTIONS = ("kill", "confirm", "land")


def decode_operator(payload: bytes | bytearray | memoryview | str) -> str:
    """An ``operator`` message ``{"action": "kill" | "confirm" | "land"}`` (a swingfree extension of section 4)."""
    msg = _object(_loads(payload), "operator")
    action = msg.get("action")
    if action not in OPERATOR_ACTIONS:
        raise DecodeError("shape", f"operator action must be one of {', '.join(OPERATOR_ACTIONS)}")
    return str(action)


def encode_operator(action: str) -> bytes:
    """An ``operator`` message."""
    if action not in OPERATOR_ACTIONS:
        raise ValueError(f"unknown operator action {action!r}")
    return json.dumps({"action": action}).encode()
