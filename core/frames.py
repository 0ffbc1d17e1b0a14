"""Quaternion and frame algebra: attitudes as ``[w, x, y, z]`` tuples, and the world/FLU <-> NED/FRD maps.

Conventions (docs/interfaces.md sections 1 and 5):

- Quaternions are ``[w, x, y, z]``, Hamilton product, body to world: ``v_world = q v_body q*``.
- World frame: z up; body frame FLU (x forward, y left, z up).
- MAVLink uses NED (local frame) and FRD (body). The world frame maps to NED as ``(x, y, z) -> (x, -y, -z)``
  (the ``ned`` mocap frame of docs/interfaces.md section 4), and FLU maps to FRD the same way; both are the
  rotation by pi about x. A quaternion therefore converts as ``[w, x, y, z] -> [w, x, -y, -z]`` and a yaw
  angle changes sign. So the autopilot's local "north" is the mocap world x axis; forwarding mocap in the
  same convention keeps the autopilot's yaw reference and ours in agreement.
- Euler angles are the aerospace ZYX (yaw, then pitch, then roll) of the rotation matrix.

The operations that the compiled plants and the force-to-attitude conversion need are the kernels of
``core.kernels.quat`` (their one implementation); the functions here accept any sequence of numbers and call
them. Everything is total: finite input never gives NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from core.kernels import quat as _k
from core.kernels.jit import FastCall

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]

IDENTITY: Quat = (1.0, 0.0, 0.0, 0.0)
_UP: Vec3 = (0.0, 0.0, 1.0)
_EYE: Mat3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))

_multiply = FastCall(_k.quat_multiply, IDENTITY, IDENTITY)
_conjugate = FastCall(_k.quat_conjugate, IDENTITY)
_normalize = FastCall(_k.quat_normalize, IDENTITY)
_rotate = FastCall(_k.quat_rotate, IDENTITY, _UP)
_matrix = FastCall(_k.matrix_from_quat, IDENTITY)
_from_matrix = FastCall(_k.quat_from_matrix, _EYE)
_from_axis_angle = FastCall(_k.quat_from_axis_angle, _UP, 0.0)
_to_rotvec = FastCall(_k.quat_to_rotvec, IDENTITY)
_thrust_axis = FastCall(_k.thrust_axis, IDENTITY)
_level = FastCall(_k.level_attitude, 0.0)


def _q(q: Sequence[float]) -> Quat:
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def _v(v: Sequence[float]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


# --------------------------------------------------------------------------------------------------------
# Quaternion algebra (kernels of core.kernels.quat behind a Python face).


def quat_multiply(a: Sequence[float], b: Sequence[float]) -> Quat:
    """Hamilton product ``a b`` (apply ``b`` first, then ``a``)."""
    return _multiply(_q(a), _q(b))


def quat_conjugate(q: Sequence[float]) -> Quat:
    """The inverse rotation of the unit quaternion ``q``."""
    return _conjugate(_q(q))


def quat_normalize(q: Sequence[float]) -> Quat:
    """``q / |q|`` with a non-negative ``w``; the identity for a zero or non-finite ``q``."""
    return _normalize(_q(q))


def quat_rotate(q: Sequence[float], v: Sequence[float]) -> Vec3:
    """``q v q*``: the vector ``v`` of the body frame expressed in the world frame."""
    return _rotate(_q(q), _v(v))


def matrix_from_quat(q: Sequence[float]) -> Mat3:
    """Rotation matrix (rows) of the unit quaternion ``q``; its columns are the body axes in the world."""
    return _matrix(_q(q))


def quat_from_matrix(r: Sequence[Sequence[float]]) -> Quat:
    """Unit quaternion (``w >= 0``) of the rotation matrix ``r`` (rows), by Shepperd's method."""
    return _from_matrix((_v(r[0]), _v(r[1]), _v(r[2])))


def quat_from_axis_angle(axis: Sequence[float], angle: float) -> Quat:
    """Rotation by ``angle`` rad about ``axis`` (any non-zero length; the identity for a zero axis)."""
    return _from_axis_angle(_v(axis), float(angle))


def quat_to_rotvec(q: Sequence[float]) -> Vec3:
    """The rotation vector (axis times angle in rad, angle in ``[0, pi]``) of ``q``."""
    return _to_rotvec(_q(q))


def thrust_axis(q: Sequence[float]) -> Vec3:
    """``b3``: the body z axis (thrust direction, FLU up) in the world frame."""
    return _thrust_axis(_q(q))


def level_attitude(yaw: float) -> Quat:
    """Level attitude with yaw ``yaw`` rad (the identity for ``yaw = 0`` or a non-finite yaw)."""
    return _level(float(yaw))


def quat_is_valid(q: Sequence[float], tol: float = 1e-3) -> bool:
    """True for four finite numbers of unit norm within ``tol``."""
    if len(q) != 4 or not all(math.isfinite(c) for c in q):
        return False
    return abs(math.sqrt(sum(c * c for c in q)) - 1.0) <= tol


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
