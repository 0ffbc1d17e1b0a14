"""World force to body attitude and thrust (paper Remark 1), thrust models, and the frame conversions.

The controller outputs a world-frame force ``f`` (N, world frame z up). A multirotor realises a force only
along its thrust axis ``b3`` (body z, FLU), so ``f`` becomes an attitude whose ``b3`` points along ``f`` and a
thrust magnitude ``T = |f|``, after the tilt and thrust limits. The yaw is free and comes from a setpoint.

Conventions (INTERFACES.md section 1 and 5):

- Quaternions are ``[w, x, y, z]``, Hamilton product, body to world: ``v_world = q v_body q*``.
- World frame: z up; body frame FLU (x forward, y left, z up).
- MAVLink uses NED (local frame) and FRD (body). The world frame maps to NED as ``(x, y, z) -> (x, -y, -z)``
  (the ``ned`` mocap frame of INTERFACES.md section 4), and FLU maps to FRD the same way; both are the
  rotation by pi about x. A quaternion therefore converts as ``[w, x, y, z] -> [w, x, -y, -z]`` and a yaw
  angle changes sign. So the autopilot's local "north" is the mocap world x axis; forwarding mocap in the
  same convention keeps the autopilot's yaw reference and ours in agreement.
- Euler angles are the aerospace ZYX (yaw, then pitch, then roll) of the rotation matrix.

Everything here is pure and total: functions never return NaN for finite input, and the force conversion
returns a flagged safe setpoint (``valid=False``) for a non-finite force instead of raising.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from core.params import ParameterError

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
DEFAULT_TILT_MAX = math.radians(35.0)
#: Hover weight of the paper's vehicle with the nominal payload, ``(m_q + m_p) g`` in N.
NOMINAL_HOVER_THRUST = (1.0082 + 0.0761) * 9.81


class AttitudeError(ValueError):
    """Data that cannot give an estimate (too few or degenerate samples)."""


# --------------------------------------------------------------------------------------------------------
# Quaternion algebra on tuples (the loop calls these at 1 kHz; numpy would be slower for 4-vectors).


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product ``a b`` (apply ``b`` first, then ``a``)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_conjugate(q: Sequence[float]) -> Quat:
    """The inverse rotation of the unit quaternion ``q``."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Sequence[float]) -> Quat:
    """``q / |q|`` with a non-negative ``w``; the identity for a zero or non-finite ``q``."""
    n = math.sqrt(sum(c * c for c in q))
    if not math.isfinite(n) or n < 1e-12:
        return IDENTITY
    s = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


def quat_is_valid(q: Sequence[float], tol: float = 1e-3) -> bool:
    """True for four finite numbers of unit norm within ``tol``."""
    if len(q) != 4 or not all(math.isfinite(c) for c in q):
        return False
    return abs(math.sqrt(sum(c * c for c in q)) - 1.0) <= tol


def quat_rotate(q: Sequence[float], v: Sequence[float]) -> Vec3:
    """``q v q*``: the vector ``v`` of the body frame expressed in the world frame."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 (q_vec x v); v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


def matrix_from_quat(q: Sequence[float]) -> Mat3:
    """Rotation matrix (rows) of the unit quaternion ``q``; its columns are the body axes in the world."""
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


def quat_from_matrix(r: Sequence[Sequence[float]]) -> Quat:
    """Unit quaternion (``w >= 0``) of the rotation matrix ``r`` (rows), by Shepperd's method."""
    r00, r01, r02 = r[0]
    r10, r11, r12 = r[1]
    r20, r21, r22 = r[2]
    trace = r00 + r11 + r22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(max(1.0 + r00 - r11 - r22, 1e-300))
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(max(1.0 + r11 - r00 - r22, 1e-300))
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + r22 - r00 - r11, 1e-300))
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    return quat_normalize(q)


def quat_from_axis_angle(axis: Sequence[float], angle: float) -> Quat:
    """Rotation by ``angle`` rad about ``axis`` (any non-zero length)."""
    n = math.sqrt(sum(c * c for c in axis))
    if n < 1e-15:
        return IDENTITY
    s = math.sin(0.5 * angle) / n
    return quat_normalize((math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s))


def quat_to_rotvec(q: Sequence[float]) -> Vec3:
    """The rotation vector (axis times angle in rad, angle in ``[0, pi]``) of ``q``."""
    w, x, y, z = quat_normalize(q)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(s, w)
    k = angle / s
    return (x * k, y * k, z * k)


def quat_angle_between(a: Sequence[float], b: Sequence[float]) -> float:
    """The rotation angle in rad (``[0, pi]``) that takes attitude ``a`` to attitude ``b``."""
    d = abs(sum(x * y for x, y in zip(a, b, strict=True)))
    return 2.0 * math.acos(min(1.0, d))


def quat_slerp(a: Sequence[float], b: Sequence[float], s: float) -> Quat:
    """Spherical interpolation from ``a`` (``s = 0``) to ``b`` (``s = 1``) along the shorter arc."""
    rel = quat_multiply(quat_conjugate(a), b)
    rv = quat_to_rotvec(rel)
    angle = math.sqrt(rv[0] ** 2 + rv[1] ** 2 + rv[2] ** 2)
    return quat_normalize(quat_multiply(a, quat_from_axis_angle(rv, s * angle)))


def euler_from_quat(q: Sequence[float]) -> Vec3:
    """ZYX Euler angles ``(roll, pitch, yaw)`` in rad of the rotation ``q``."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """The rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` (ZYX Euler angles in rad)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return quat_normalize(
        (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
    )


def thrust_axis(q: Sequence[float]) -> Vec3:
    """``b3``: the body z axis (thrust direction, FLU up) in the world frame."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def tilt_angle(q: Sequence[float]) -> float:
    """Angle in rad between the thrust axis ``b3`` and world up (0 when level)."""
    return math.acos(max(-1.0, min(1.0, thrust_axis(q)[2])))


# --------------------------------------------------------------------------------------------------------
# Frames: world (z up) / FLU  <->  NED / FRD.  Both maps are the rotation by pi about x, an involution.


def vector_world_to_ned(v: Sequence[float]) -> Vec3:
    """A world-frame (z up) vector in the NED frame: ``(x, y, z) -> (x, -y, -z)``."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def vector_ned_to_world(v: Sequence[float]) -> Vec3:
    """A NED vector in the world frame (z up): ``(n, e, d) -> (n, -e, -d)``."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def vector_flu_to_frd(v: Sequence[float]) -> Vec3:
    """A body FLU vector in FRD: ``(x, y, z) -> (x, -y, -z)``."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def vector_frd_to_flu(v: Sequence[float]) -> Vec3:
    """A body FRD vector in FLU."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


def quat_world_to_ned(q: Sequence[float]) -> Quat:
    """Body-FLU-to-world attitude ``q`` as the body-FRD-to-NED attitude MAVLink expects.

    ``R_ned_frd = C R_world_flu C`` with ``C = diag(1, -1, -1)``, i.e. ``[w, x, y, z] -> [w, x, -y, -z]``.
    """
    return (float(q[0]), float(q[1]), -float(q[2]), -float(q[3]))


def quat_ned_to_world(q: Sequence[float]) -> Quat:
    """Body-FRD-to-NED attitude (MAVLink) as the body-FLU-to-world attitude."""
    return (float(q[0]), float(q[1]), -float(q[2]), -float(q[3]))


def yaw_world_to_ned(yaw: float) -> float:
    """A world yaw (from x toward y, rad) as a NED heading (from north toward east, rad)."""
    return -yaw


def yaw_ned_to_world(yaw: float) -> float:
    """A NED heading (rad) as a world yaw (rad)."""
    return -yaw


# --------------------------------------------------------------------------------------------------------
# Thrust models: normalised throttle in [0, 1] <-> thrust in N.


@dataclass(frozen=True, slots=True)
class ThrustModel:
    """Map between collective thrust ``T`` (N) and the normalised thrust ``u`` in ``[0, 1]`` of MAVLink.

    ``kind="linear"``: ``T = T_h u / u_h`` (PX4 with its thrust curve ``THR_MDL_FAC`` set, ArduPilot with
    ``MOT_THST_EXPO`` linearising thrust). ``kind="quadratic"``: ``T = T_h (u / u_h)^2`` (thrust of an
    un-linearised propeller grows with the square of the command). ``hover_throttle`` ``u_h`` is the
    normalised thrust that holds ``hover_thrust`` ``T_h`` (N), e.g. PX4 ``MPC_THR_HOVER`` or ArduPilot
    ``MOT_THST_HOVER`` measured with the payload on.
    """

    kind: Literal["linear", "quadratic"] = "linear"
    hover_throttle: float = 0.5
    hover_thrust: float = NOMINAL_HOVER_THRUST

    def __post_init__(self) -> None:
        if self.kind not in ("linear", "quadratic"):
            raise ParameterError(f"thrust model must be 'linear' or 'quadratic', got {self.kind!r}")
        if not (math.isfinite(self.hover_throttle) and 0.05 <= self.hover_throttle <= 0.95):
            raise ParameterError(f"hover throttle {self.hover_throttle!r} must lie in [0.05, 0.95]")
        if not (math.isfinite(self.hover_thrust) and self.hover_thrust > 0.0):
            raise ParameterError(f"hover thrust {self.hover_thrust!r} N must be positive")

    @property
    def max_thrust(self) -> float:
        """Thrust at full throttle ``u = 1``, N."""
        r = 1.0 / self.hover_throttle
        return self.hover_thrust * (r if self.kind == "linear" else r * r)

    def throttle(self, thrust: float) -> float:
        """Normalised thrust in ``[0, 1]`` for ``thrust`` N (clipped; 0 for a non-finite value)."""
        if not math.isfinite(thrust) or thrust <= 0.0:
            return 0.0
        ratio = thrust / self.hover_thrust
        u = self.hover_throttle * (ratio if self.kind == "linear" else math.sqrt(ratio))
        return min(1.0, u)

    def thrust(self, throttle: float) -> float:
        """Thrust in N for the normalised ``throttle`` (clipped to ``[0, 1]``; 0 for a non-finite value)."""
        if not math.isfinite(throttle):
            return 0.0
        r = min(1.0, max(0.0, throttle)) / self.hover_throttle
        return self.hover_thrust * (r if self.kind == "linear" else r * r)


# --------------------------------------------------------------------------------------------------------
# Force -> attitude and thrust.


@dataclass(frozen=True, slots=True)
class AttitudeLimits:
    """Limits on the attitude setpoint: ``tilt_max`` in rad (angle of ``b3`` from up), thrust in N.

    ``thrust_max`` defaults to twice the nominal hover weight, matching ``ThrustModel()``'s full throttle.
    """

    tilt_max: float = DEFAULT_TILT_MAX
    thrust_min: float = 0.0
    thrust_max: float = 2.0 * NOMINAL_HOVER_THRUST

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tilt_max) and 0.0 < self.tilt_max < math.radians(89.0)):
            raise ParameterError(f"tilt limit {math.degrees(self.tilt_max):g} deg must lie in (0, 89)")
        if not (math.isfinite(self.thrust_min) and self.thrust_min >= 0.0):
            raise ParameterError(f"minimum thrust {self.thrust_min!r} N must be >= 0")
        if not (math.isfinite(self.thrust_max) and self.thrust_max > self.thrust_min):
            raise ParameterError(f"maximum thrust {self.thrust_max!r} N must exceed the minimum thrust")

    @staticmethod
    def for_model(
        model: ThrustModel, tilt_max: float = DEFAULT_TILT_MAX, thrust_min: float = 0.0
    ) -> AttitudeLimits:
        """Limits whose maximum thrust is the full throttle of ``model``."""
        return AttitudeLimits(tilt_max=tilt_max, thrust_min=thrust_min, thrust_max=model.max_thrust)


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """An attitude and thrust setpoint derived from a world force.

    ``q``: body (FLU) to world attitude; ``thrust``: N along ``b3``; ``force``: the force the setpoint
    realises, ``thrust * b3`` (N, world), equal to the requested force unless a limit acted
    (``saturated``). ``valid`` is False when the requested force was not finite: the setpoint is then level
    at the minimum thrust and the caller must decide what to send instead.
    """

    q: Quat
    thrust: float
    force: Vec3
    saturated: bool = False
    valid: bool = True
    tilt: float = field(default=0.0, compare=False)


def attitude_from_yaw_and_axis(b3: Sequence[float], yaw: float) -> Quat:
    """The attitude whose thrust axis is the unit vector ``b3`` (world) and whose ZYX yaw is ``yaw`` rad.

    ``b1 = normalize(y_c x b3)``, ``b2 = b3 x b1`` with ``y_c = (-sin yaw, cos yaw, 0)``: ``b1`` stays in the
    vertical plane of heading ``yaw``, so the Euler yaw of the result is exactly ``yaw``.
    """
    b3x, b3y, b3z = b3
    ycx, ycy = -math.sin(yaw), math.cos(yaw)
    # b1 = y_c x b3
    b1x, b1y, b1z = ycy * b3z, -ycx * b3z, ycx * b3y - ycy * b3x
    n = math.sqrt(b1x * b1x + b1y * b1y + b1z * b1z)
    if n < 1e-9:  # b3 horizontal along y_c: fall back on x_c = (cos yaw, sin yaw, 0)
        xcx, xcy = math.cos(yaw), math.sin(yaw)
        b2x, b2y, b2z = b3y * 0.0 - b3z * xcy, b3z * xcx - b3x * 0.0, b3x * xcy - b3y * xcx
        m = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
        b2x, b2y, b2z = b2x / m, b2y / m, b2z / m
        b1x, b1y, b1z = b2y * b3z - b2z * b3y, b2z * b3x - b2x * b3z, b2x * b3y - b2y * b3x
    else:
        b1x, b1y, b1z = b1x / n, b1y / n, b1z / n
        b2x, b2y, b2z = b3y * b1z - b3z * b1y, b3z * b1x - b3x * b1z, b3x * b1y - b3y * b1x
    return quat_from_matrix(((b1x, b2x, b3x), (b1y, b2y, b3y), (b1z, b2z, b3z)))


def level_attitude(yaw: float) -> Quat:
    """Level attitude with yaw ``yaw`` rad (the identity for ``yaw = 0`` or a non-finite yaw)."""
    if not math.isfinite(yaw):
        return IDENTITY
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def limit_force(force: Sequence[float], limits: AttitudeLimits) -> tuple[Vec3, bool]:
    """The force (N, world) nearest to ``force`` that the limits allow, vertical component first.

    1. ``f_z`` is clipped to ``[thrust_min, thrust_max]`` (a multirotor cannot push down);
    2. the horizontal part keeps its direction and is shortened to the smaller of ``f_z tan(tilt_max)``
       (tilt limit) and ``sqrt(thrust_max^2 - f_z^2)`` (what thrust is left after holding ``f_z``).
    Returns the force and whether it changed.
    """
    fx, fy, fz = float(force[0]), float(force[1]), float(force[2])
    fz_c = min(limits.thrust_max, max(limits.thrust_min, fz))
    h = math.hypot(fx, fy)
    h_max = min(fz_c * math.tan(limits.tilt_max), math.sqrt(max(0.0, limits.thrust_max**2 - fz_c**2)))
    if h > h_max:
        k = h_max / h
        fx, fy = fx * k, fy * k
    changed = fz_c != fz or h > h_max
    return (fx, fy, fz_c), changed


def attitude_from_force(
    force: Sequence[float], yaw: float = 0.0, limits: AttitudeLimits = AttitudeLimits()
) -> AttitudeSetpoint:
    """Attitude (thrust axis along the limited force) and thrust for the world force ``force`` (N).

    ``yaw`` in rad (world frame, from x toward y). Non-finite ``force`` gives ``valid=False`` and a level
    attitude at ``limits.thrust_min``; a non-finite yaw is taken as 0.
    """
    if not math.isfinite(yaw):
        yaw = 0.0
    if len(force) != 3 or not all(math.isfinite(c) for c in force):
        t = limits.thrust_min
        return AttitudeSetpoint(level_attitude(yaw), t, (0.0, 0.0, t), saturated=True, valid=False)
    f, saturated = limit_force(force, limits)
    t = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    if t < 1e-9:
        return AttitudeSetpoint(level_attitude(yaw), 0.0, (0.0, 0.0, 0.0), saturated=saturated)
    b3 = (f[0] / t, f[1] / t, f[2] / t)
    q = attitude_from_yaw_and_axis(b3, yaw)
    return AttitudeSetpoint(q, t, f, saturated=saturated, tilt=math.acos(max(-1.0, min(1.0, b3[2]))))


def force_from_attitude(q: Sequence[float], thrust: float) -> Vec3:
    """The world force ``thrust * b3(q)`` (N) of an attitude and a thrust."""
    b3 = thrust_axis(q)
    return (thrust * b3[0], thrust * b3[1], thrust * b3[2])


# --------------------------------------------------------------------------------------------------------
# Hover throttle from flight data.


@dataclass(frozen=True, slots=True)
class HoverFit:
    """A least-squares thrust gain and the hover throttle it implies.

    ``gain``: N per unit throttle (linear) or per unit throttle squared (quadratic); ``hover_throttle``:
    the throttle that holds ``mass * g``; ``rms_residual``: N; ``samples``: how many samples were used.
    """

    kind: str
    gain: float
    hover_throttle: float
    rms_residual: float
    samples: int

    def model(self, hover_thrust: float) -> ThrustModel:
        """The thrust model of this fit, for the weight ``hover_thrust`` (N) it was estimated at."""
        return ThrustModel(
            kind="linear" if self.kind == "linear" else "quadratic",
            hover_throttle=self.hover_throttle,
            hover_thrust=hover_thrust,
        )


def estimate_hover_throttle(
    throttle: ArrayLike,
    b3_z: ArrayLike,
    accel_z: ArrayLike,
    mass: float,
    g: float = 9.81,
    kind: Literal["linear", "quadratic"] = "linear",
    vel_z: ArrayLike | None = None,
    c_z: float = 0.0,
    min_samples: int = 20,
) -> HoverFit:
    """Hover throttle from flight data, by least squares on the vertical force balance.

    Each sample gives ``m (a_z + g) + c_z v_z = k phi(u) b3_z`` with ``phi(u) = u`` (linear) or ``u^2``
    (quadratic): ``throttle`` the normalised thrust sent, ``b3_z`` the z component of the thrust axis (cosine
    of the tilt, from the autopilot's attitude), ``accel_z`` the vertical acceleration in m/s^2 (z up) of the
    centre of mass of everything the rotors carry, ``mass`` that total mass in kg (quad plus payload),
    ``vel_z`` the vertical velocity (m/s) when a drag ``c_z`` (N s/m) is to be accounted for. The fit gives
    ``k`` and the hover throttle ``phi^-1(m g / k)``. Non-finite samples and samples at zero throttle are
    dropped. Raises ``AttitudeError`` when fewer than ``min_samples`` remain.
    """
    u = np.asarray(throttle, dtype=float).ravel()
    c = np.asarray(b3_z, dtype=float).ravel()
    a = np.asarray(accel_z, dtype=float).ravel()
    v = np.zeros_like(a) if vel_z is None else np.asarray(vel_z, dtype=float).ravel()
    if not (u.size == c.size == a.size == v.size):
        raise AttitudeError("throttle, b3_z, accel_z (and vel_z) must have the same length")
    if not (math.isfinite(mass) and mass > 0.0 and math.isfinite(g) and g > 0.0):
        raise AttitudeError("mass and g must be positive")
    if kind not in ("linear", "quadratic"):
        raise AttitudeError(f"thrust model must be 'linear' or 'quadratic', got {kind!r}")
    ok = np.isfinite(u) & np.isfinite(c) & np.isfinite(a) & np.isfinite(v) & (u > 1e-3) & (c > 0.2)
    if int(ok.sum()) < min_samples:
        raise AttitudeError(f"only {int(ok.sum())} usable samples (need {min_samples})")
    phi = u[ok] if kind == "linear" else u[ok] ** 2
    x = phi * c[ok]
    y = mass * (a[ok] + g) + c_z * v[ok]
    k = float(np.dot(x, y) / np.dot(x, x))
    if not k > 0.0:
        raise AttitudeError("the data do not give a positive thrust gain")
    hover_phi = mass * g / k
    hover = hover_phi if kind == "linear" else math.sqrt(hover_phi)
    rms = float(np.sqrt(np.mean((y - k * x) ** 2)))
    return HoverFit(kind=kind, gain=k, hover_throttle=hover, rms_residual=rms, samples=int(ok.sum()))


@dataclass(frozen=True, slots=True)
class HoverEstimator:
    """Recursive form of ``estimate_hover_throttle`` for the live loop, with exponential forgetting.

    ``sxx``, ``sxy`` are the discounted sums of the regression; ``forgetting`` in ``(0, 1]`` per sample
    (0.999 at 100 Hz forgets with a 10 s time constant). ``update`` returns a new value.
    """

    kind: Literal["linear", "quadratic"] = "linear"
    forgetting: float = 0.999
    sxx: float = 0.0
    sxy: float = 0.0
    samples: int = 0

    def update(
        self, throttle: float, b3_z: float, accel_z: float, mass: float, g: float = 9.81
    ) -> HoverEstimator:
        """Add one sample (same meaning as in ``estimate_hover_throttle``); bad samples are ignored."""
        vals = (throttle, b3_z, accel_z, mass, g)
        if not all(math.isfinite(x) for x in vals) or throttle <= 1e-3 or b3_z <= 0.2 or mass <= 0.0:
            return self
        x = (throttle if self.kind == "linear" else throttle * throttle) * b3_z
        y = mass * (accel_z + g)
        lam = self.forgetting
        return HoverEstimator(
            kind=self.kind,
            forgetting=lam,
            sxx=lam * self.sxx + x * x,
            sxy=lam * self.sxy + x * y,
            samples=self.samples + 1,
        )

    def hover_throttle(self, mass: float, g: float = 9.81) -> float | None:
        """The current estimate for total mass ``mass`` kg, or None before any usable sample."""
        if self.samples == 0 or self.sxx <= 0.0 or self.sxy <= 0.0:
            return None
        hover_phi = mass * g * self.sxx / self.sxy
        return hover_phi if self.kind == "linear" else math.sqrt(hover_phi)


def force_to_attitude_thrust(
    force_world: Vec3,
    yaw: float,
    total_mass_estimate: float,
    g: float,
    hover_thrust: float,
    max_tilt_rad: float = DEFAULT_TILT_MAX,
    max_thrust: float = 1.0,
) -> tuple[Quat, float]:
    """Attitude (``[w, x, y, z]``, FLU body to world) and normalised thrust for ``force_world`` (N).

    The signature of ``core.command.force_to_attitude_thrust`` (the live loop's entry point), computed with
    this module's limits: the linear thrust model in which the normalised ``hover_thrust`` holds
    ``total_mass_estimate * g`` N, a tilt limit ``max_tilt_rad`` and a thrust limit ``max_thrust`` (0-1),
    the vertical component kept first. Total: a non-finite force or yaw gives a level attitude at the hover
    thrust; parameters no vehicle has (non-positive weight, hover thrust outside (0, 1)) give the level
    attitude and the hover thrust clipped to ``[0, max_thrust]``.
    """
    u_max = min(1.0, max(0.0, max_thrust)) if math.isfinite(max_thrust) else 0.0
    hover = min(max(hover_thrust, 0.0), u_max) if math.isfinite(hover_thrust) else 0.0
    weight = total_mass_estimate * g
    tilt = max_tilt_rad if math.isfinite(max_tilt_rad) else DEFAULT_TILT_MAX
    tilt = min(max(tilt, math.radians(1.0)), math.radians(80.0))
    usable = math.isfinite(weight) and weight > 0.0 and 0.0 < hover_thrust < 1.0 and u_max > 0.0
    if not usable or not math.isfinite(yaw) or not all(math.isfinite(c) for c in force_world):
        return level_attitude(yaw), hover
    t_max = weight * u_max / hover_thrust
    sp = attitude_from_force(force_world, yaw, AttitudeLimits(tilt_max=tilt, thrust_max=t_max))
    return sp.q, min(u_max, hover_thrust * sp.thrust / weight)
