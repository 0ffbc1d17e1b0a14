"""From a commanded world force to what a vehicle can fly: limits, attitude quaternion and normalised thrust.

A first version of the paper's Remark 1 (the thrust vector of a quadrotor is its body z axis times the
thrust): the body z axis is aligned with the force, the yaw is the requested heading, and the thrust is
normalised so that ``hover_thrust`` holds ``total_mass_estimate`` kg in hover. The MAVLink issue refines
this in ``core/attitude.py``; keep ``force_to_attitude_thrust`` a single pure function with this signature.

World frame z up, body frame FLU, quaternions ``[w, x, y, z]`` body to world (INTERFACES.md section 1).
Forces in N, masses in kg, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

LEVEL: Quat = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class CommandLimits:
    """What the vehicle may be asked for.

    ``max_tilt_rad``: largest angle between the body z axis and world up; ``hover_thrust``: the normalised
    thrust (0-1) that holds ``total_mass`` kg in hover under gravity ``g`` (m/s^2); ``max_thrust``: the
    largest normalised thrust commanded. The largest force is therefore
    ``max_thrust / hover_thrust * total_mass * g`` N.
    """

    total_mass: float
    g: float = 9.81
    hover_thrust: float = 0.5
    max_tilt_rad: float = math.radians(45.0)
    max_thrust: float = 1.0

    @property
    def max_force(self) -> float:
        """The force in N that ``max_thrust`` produces."""
        return self.max_thrust / self.hover_thrust * self.total_mass * self.g


def _finite3(v: Vec3) -> bool:
    return math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])


def limit_force(force: Vec3, limits: CommandLimits) -> Vec3:
    """``force`` (N, world) clipped to what the vehicle can produce: ``f_z >= 0``, tilt at most
    ``max_tilt_rad``, magnitude at most ``limits.max_force``. A non-finite force gives the hover force."""
    if not _finite3(force):
        return (0.0, 0.0, limits.total_mass * limits.g)
    fx, fy, fz = force
    fmax = limits.max_force
    fz = min(max(fz, 0.0), fmax)
    h = math.hypot(fx, fy)
    h_max = fz * math.tan(limits.max_tilt_rad)
    if h > h_max:
        scale = h_max / h
        fx, fy = fx * scale, fy * scale
        h = h_max
    n = math.sqrt(h * h + fz * fz)
    if n > fmax:
        s = fmax / n
        fx, fy, fz = fx * s, fy * s, fz * s
    return (fx, fy, fz)


def _quat_from_matrix(xb: Vec3, yb: Vec3, zb: Vec3) -> Quat:  # columns of the body-to-world rotation matrix
    m00, m10, m20 = xb
    m01, m11, m21 = yb
    m02, m12, m22 = zb
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return (w / n, x / n, y / n, z / n)


def force_to_attitude_thrust(
    force_world: Vec3,
    yaw: float,
    total_mass_estimate: float,
    g: float,
    hover_thrust: float,
    max_tilt_rad: float = math.radians(45.0),
    max_thrust: float = 1.0,
) -> tuple[Quat, float]:
    """Attitude setpoint (``[w, x, y, z]``, FLU body to world) and normalised thrust for ``force_world`` (N).

    The body z axis points along the force, tilted at most ``max_tilt_rad`` from world up; the body x axis
    keeps the heading ``yaw`` (rad about world z, 0 = world x). The thrust is the force along the body z
    axis normalised so that ``hover_thrust`` balances ``total_mass_estimate * g`` N (the mass at which
    ``hover_thrust`` was measured), clipped to ``[0, max_thrust]``. A force that is not finite, has no
    upward part or is zero gives a level attitude (and, if not finite, the hover thrust).
    """
    if not (_finite3(force_world) and math.isfinite(yaw)):
        return _yaw_only(yaw), min(max(hover_thrust, 0.0), max_thrust)
    fx, fy, fz = force_world
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    if fz <= 0.0 or n < 1e-9:
        zb: Vec3 = (0.0, 0.0, 1.0)
    else:
        tilt = math.acos(min(1.0, fz / n))
        if tilt > max_tilt_rad:
            h = math.hypot(fx, fy)
            st, ct = math.sin(max_tilt_rad), math.cos(max_tilt_rad)
            zb = (fx / h * st, fy / h * st, ct)
        else:
            zb = (fx / n, fy / n, fz / n)
    # Body axes: x along the heading projected onto the plane normal to zb (Remark 1 with yaw held).
    xc = (math.cos(yaw), math.sin(yaw), 0.0)
    yb = (zb[1] * xc[2] - zb[2] * xc[1], zb[2] * xc[0] - zb[0] * xc[2], zb[0] * xc[1] - zb[1] * xc[0])
    ny = math.sqrt(yb[0] ** 2 + yb[1] ** 2 + yb[2] ** 2)
    if ny < 1e-9:  # zb along the heading: only possible with a tilt limit of 90 deg
        return _yaw_only(yaw), 0.0
    yb = (yb[0] / ny, yb[1] / ny, yb[2] / ny)
    xb = (yb[1] * zb[2] - yb[2] * zb[1], yb[2] * zb[0] - yb[0] * zb[2], yb[0] * zb[1] - yb[1] * zb[0])
    q = _quat_from_matrix(xb, yb, zb)
    along = max(0.0, fx * zb[0] + fy * zb[1] + fz * zb[2])
    weight = total_mass_estimate * g
    thrust = hover_thrust * along / weight if weight > 0.0 and math.isfinite(weight) else 0.0
    return q, min(max(thrust, 0.0), max_thrust)


def _yaw_only(yaw: float) -> Quat:
    if not math.isfinite(yaw):
        return LEVEL
    return (math.cos(0.5 * yaw), 0.0, 0.0, math.sin(0.5 * yaw))


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """``v`` rotated by the unit quaternion ``q = [w, x, y, z]``."""
    w, x, y, z = q
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    return (
        v[0] + w * tx + (y * tz - z * ty),
        v[1] + w * ty + (z * tx - x * tz),
        v[2] + w * tz + (x * ty - y * tx),
    )
