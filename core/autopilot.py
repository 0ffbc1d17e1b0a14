"""What the ground station knows of an autopilot, and how autopilot data become the controller's measurement.

Pure values and functions, shared by the MAVLink transport (which fills them from messages), the failsafe
logic (which reads ``link_ok``), the flight driver and the dashboard's autopilot panel. Times are the
ground station's monotonic clock in s; positions in m and velocities in m/s in the world frame (z up);
attitudes ``[w, x, y, z]`` body FLU to world (docs/interfaces.md section 1). The NED/FRD conversion happens in
the transport, with ``core.attitude``.

The measurement "through MAVLink alone" (no mocap on zenoh): the quadrotor's position and velocity from the
autopilot's ``LOCAL_POSITION_NED``, and the payload's position and velocity from an ``ODOMETRY`` message
(frame ``MAV_FRAME_LOCAL_NED``) sent by a payload tracker as component ``PAYLOAD_COMPONENT_ID`` of the
vehicle's system (the test emulator does this; on a real vehicle a companion computer could). The swing
angles and their rates follow from the cable vector exactly (``measurement_from_bodies``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from core.controllers.base import Measurement

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

#: Seconds without an autopilot heartbeat after which the link counts as lost (docs/interfaces.md section 5).
LINK_TIMEOUT = 2.0
#: MAVLink component id of the payload tracker (``MAV_COMP_ID_USER1``) whose ``ODOMETRY`` is the payload.
PAYLOAD_COMPONENT_ID = 25
#: Flight modes in which the autopilot obeys ``SET_ATTITUDE_TARGET``, by autopilot family.
OFFBOARD_MODES = {"px4": "OFFBOARD", "ardupilot": "GUIDED_NOGPS"}


def link_ok(last_heartbeat: float | None, now: float, timeout: float = LINK_TIMEOUT) -> bool:
    """True when an autopilot heartbeat arrived within ``timeout`` s before ``now`` (s)."""
    return last_heartbeat is not None and 0.0 <= now - last_heartbeat <= timeout


@dataclass(frozen=True, slots=True)
class BodySample:
    """One rigid body's position ``p`` (m) and velocity ``v`` (m/s), world frame, received at ``t`` (s)."""

    t: float
    p: Vec3
    v: Vec3


@dataclass(frozen=True, slots=True)
class AutopilotStatus:
    """A snapshot of the autopilot as the ground station sees it at ``t`` (s).

    ``connected``: a heartbeat was ever received; ``link_ok``: one arrived within ``LINK_TIMEOUT`` (the
    failsafe input); ``autopilot``: ``px4``, ``ardupilot`` or ``unknown``; ``mode``: the autopilot's mode
    name (``OFFBOARD``, ``GUIDED_NOGPS``, ...; empty when unknown); ``offboard``: the mode obeys attitude
    targets; battery in V and percent (None when not reported); ``attitude``: the autopilot's attitude
    (body FLU to world) and its age in s; ``commanded_q``/``commanded_thrust``: the last setpoint sent
    (normalised thrust 0-1); ``rejected``: messages dropped because signing rejected them; ``last_ack``: the
    last ``COMMAND_ACK`` as text.
    """

    t: float
    connected: bool = False
    link_ok: bool = False
    heartbeat_age: float | None = None
    autopilot: str = "unknown"
    system_id: int | None = None
    armed: bool = False
    mode: str = ""
    offboard: bool = False
    battery_voltage: float | None = None
    battery_remaining: float | None = None
    attitude: Quat | None = None
    attitude_age: float | None = None
    commanded_q: Quat | None = None
    commanded_thrust: float | None = None
    commands_sent: int = 0
    heartbeats_received: int = 0
    rejected: int = 0
    signing: bool = False
    last_ack: str | None = None


def is_offboard(autopilot: str, mode: str) -> bool:
    """True when ``mode`` is the mode in which ``autopilot`` follows ``SET_ATTITUDE_TARGET``."""
    return OFFBOARD_MODES.get(autopilot) == mode


def _finite(v: Sequence[float]) -> bool:
    return len(v) == 3 and all(math.isfinite(c) for c in v)


def measurement_from_bodies(
    p_quad: Sequence[float], v_quad: Sequence[float], p_payload: Sequence[float], v_payload: Sequence[float]
) -> Measurement | None:
    """The controller's ``q = [x, y, z, gamma_x, gamma_y]`` and ``dq`` from the two bodies (world frame).

    With the cable vector ``r = p_payload - p_quad = l u``, ``u = [sx cy, sy, -cx cy]`` (docs/paper-notes.md
    section 1): ``gamma_y = asin(r_y / l)``, ``gamma_x = atan2(r_x, -r_z)``; and since the columns ``J0, J1``
    of ``du/dgamma`` are orthogonal to ``u`` and to each other with ``|J0| = cos gamma_y``, ``|J1| = 1``:
    ``dgamma_x = J0 . dr / (l cos^2 gamma_y)``, ``dgamma_y = J1 . dr / l``. None for non-finite input, a
    cable shorter than 1 cm, or ``|gamma_y|`` within 1 deg of 90 deg (where the coordinates are singular).
    """
    if not (_finite(p_quad) and _finite(v_quad) and _finite(p_payload) and _finite(v_payload)):
        return None
    rx, ry, rz = (p_payload[i] - p_quad[i] for i in range(3))
    l = math.sqrt(rx * rx + ry * ry + rz * rz)
    if l < 0.01:
        return None
    gy = math.asin(max(-1.0, min(1.0, ry / l)))
    cy = math.cos(gy)
    if cy < math.sin(math.radians(1.0)):
        return None
    gx = math.atan2(rx, -rz)
    sx, cx, sy = math.sin(gx), math.cos(gx), math.sin(gy)
    drx, dry, drz = (v_payload[i] - v_quad[i] for i in range(3))
    dgx = (cx * cy * drx + sx * cy * drz) / (l * cy * cy)
    dgy = (-sx * sy * drx + cy * dry + cx * sy * drz) / l
    q = (float(p_quad[0]), float(p_quad[1]), float(p_quad[2]), gx, gy)
    dq = (float(v_quad[0]), float(v_quad[1]), float(v_quad[2]), dgx, dgy)
    return Measurement(q=q, dq=dq)


@dataclass(frozen=True, slots=True)
class BodyPairing:
    """Pairs the quadrotor sample with the payload sample sent in the same cycle (sender times in s).

    ``pending``: the last quadrotor sample not yet emitted, with its sender time; ``payload_seen``: receiver
    time (s) of the last payload sample (payload tracking counts as absent ``PAYLOAD_ABSENT_S`` after it).
    """

    pending: tuple[float, BodySample] | None = None
    payload_seen: float = -math.inf


#: Sender-time window (s) in which a payload sample belongs to the pending quadrotor sample.
PAIR_WINDOW_S = 0.03
#: Receiver time (s) after the last payload sample from which quadrotor samples go out without one.
PAYLOAD_ABSENT_S = 0.5

Paired = tuple[float, BodySample, BodySample | None]


def pair_quad(state: BodyPairing, t_sender: float, quad: BodySample) -> tuple[BodyPairing, Paired | None]:
    """A quadrotor sample arrives: held back for its payload, or emitted alone when no payload is tracked."""
    if quad.t - state.payload_seen > PAYLOAD_ABSENT_S:
        return BodyPairing(None, state.payload_seen), (t_sender, quad, None)
    out: Paired | None = None
    if state.pending is not None:  # the previous one never got its payload: emit it alone
        out = (state.pending[0], state.pending[1], None)
    return BodyPairing((t_sender, quad), state.payload_seen), out


def pair_payload(
    state: BodyPairing, t_sender: float, payload: BodySample
) -> tuple[BodyPairing, Paired | None]:
    """A payload sample arrives: emitted with the pending quadrotor sample of the same cycle, if any."""
    if state.pending is not None and abs(t_sender - state.pending[0]) <= PAIR_WINDOW_S:
        t_q, quad = state.pending
        return BodyPairing(None, payload.t), (t_q, quad, payload)
    return BodyPairing(state.pending, payload.t), None
