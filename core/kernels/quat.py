"""Quaternion algebra on 4-tuples, compiled: ``[w, x, y, z]``, Hamilton product, body to world.

The one implementation: ``core.frames`` wraps these for Python callers, the attitude-lag plant and the
force-to-attitude kernels call them directly. Total for finite input (never NaN).
"""

from __future__ import annotations

import math

from core.kernels.jit import kernel

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


@kernel
def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product ``a b`` (apply ``b`` first, then ``a``)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@kernel
def quat_conjugate(q: Quat) -> Quat:
    """The inverse rotation of the unit quaternion ``q``."""
    return (q[0], -q[1], -q[2], -q[3])


@kernel
def quat_normalize(q: Quat) -> Quat:
    """``q / |q|`` with a non-negative ``w``; the identity for a zero or non-finite ``q``."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not math.isfinite(n) or n < 1e-12:
        return (1.0, 0.0, 0.0, 0.0)
    s = 1.0 / n if q[0] >= 0.0 else -1.0 / n
    return (q[0] * s, q[1] * s, q[2] * s, q[3] * s)


@kernel
def quat_rotate(q: Quat, v: Vec3) -> Vec3:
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


@kernel
def matrix_from_quat(q: Quat) -> Mat3:
    """Rotation matrix (rows) of the unit quaternion ``q``; its columns are the body axes in the world."""
    w, x, y, z = q
    return (
        (1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
        (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
        (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)),
    )


@kernel
def quat_from_matrix(r: Mat3) -> Quat:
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


@kernel
def quat_from_axis_angle(axis: Vec3, angle: float) -> Quat:
    """Rotation by ``angle`` rad about ``axis`` (any non-zero length; the identity for a zero axis)."""
    n = math.sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2])
    if n < 1e-15:
        return (1.0, 0.0, 0.0, 0.0)
    s = math.sin(0.5 * angle) / n
    return quat_normalize((math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s))


@kernel
def quat_to_rotvec(q: Quat) -> Vec3:
    """The rotation vector (axis times angle in rad, angle in ``[0, pi]``) of ``q``."""
    w, x, y, z = quat_normalize(q)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    angle = 2.0 * math.atan2(s, w)
    k = angle / s
    return (x * k, y * k, z * k)


@kernel
def thrust_axis(q: Quat) -> Vec3:
    """``b3``: the body z axis (thrust direction, FLU up) in the world frame."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


@kernel
def level_attitude(yaw: float) -> Quat:
    """Level attitude with yaw ``yaw`` rad (the identity for a non-finite yaw)."""
    if not math.isfinite(yaw):
        return (1.0, 0.0, 0.0, 0.0)
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))
