"""A world force to an attitude and a thrust within the tilt and thrust limits (paper Remark 1), compiled.

The one implementation of the force limit and of the force-to-attitude conversion: ``core.attitude`` (the
live loop's command path, the attitude-lag plant) and the engine's ``vehicle`` limits call these kernels.
World frame z up, body FLU, quaternions ``[w, x, y, z]`` body to world; forces and thrust in N, angles in rad.
"""

from __future__ import annotations

import math

from core.kernels.jit import inline_kernel, kernel
from core.kernels.quat import level_attitude, quat_from_matrix

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@kernel
def limit_force(
    fx: float, fy: float, fz: float, tilt_max: float, thrust_min: float, thrust_max: float
) -> tuple[float, float, float, bool]:
    """The force (N, world) nearest to ``f`` that the limits allow, vertical component first, and whether it
    changed. ``f_z`` is clipped to ``[thrust_min, thrust_max]``; the horizontal part keeps its direction and
    is shortened to the smaller of ``f_z tan(tilt_max)`` and ``sqrt(thrust_max^2 - f_z^2)``."""
    return limit_force_tan(fx, fy, fz, math.tan(tilt_max), thrust_min, thrust_max)


@inline_kernel
def limit_force_tan(
    fx: float, fy: float, fz: float, tan_tilt_max: float, thrust_min: float, thrust_max: float
) -> tuple[float, float, float, bool]:
    """``limit_force`` given ``tan(tilt_max)``: for loops that limit every tick against the same tilt."""
    fz_c = min(thrust_max, max(thrust_min, fz))
    h_max = min(fz_c * tan_tilt_max, math.sqrt(max(0.0, thrust_max * thrust_max - fz_c * fz_c)))
    h2 = fx * fx + fy * fy
    if h_max > 0.0 and h2 < h_max * h_max * (1.0 - 1e-9):
        # Well inside: |f_h| (hypot's, to an ulp) < h_max too, so the same answer without its cost.
        return fx, fy, fz_c, fz_c != fz
    h = math.hypot(fx, fy)
    if h > h_max:
        k = h_max / h
        fx, fy = fx * k, fy * k
    changed = fz_c != fz or h > h_max
    return fx, fy, fz_c, changed


@kernel
def attitude_from_yaw_and_axis(b3: Vec3, yaw: float) -> Quat:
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


@kernel
def attitude_from_force(
    fx: float, fy: float, fz: float, yaw: float, tilt_max: float, thrust_min: float, thrust_max: float
) -> tuple[bool, Quat, float, Vec3, bool, float]:
    """``(valid, q, thrust, force, saturated, tilt)`` for the world force ``f`` (N) and yaw ``yaw`` (rad).

    ``q`` points ``b3`` along the limited force, ``thrust = |force|`` (N), ``force`` the force realised (the
    requested one unless a limit acted: ``saturated``), ``tilt`` the angle of ``b3`` from up (rad). A
    non-finite force gives ``valid=False``, a level attitude at ``thrust_min``; a non-finite yaw is taken as 0.
    """
    if not math.isfinite(yaw):
        yaw = 0.0
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        return False, level_attitude(yaw), thrust_min, (0.0, 0.0, thrust_min), True, 0.0
    lx, ly, lz, saturated = limit_force(fx, fy, fz, tilt_max, thrust_min, thrust_max)
    t = math.sqrt(lx * lx + ly * ly + lz * lz)
    if t < 1e-9:
        return True, level_attitude(yaw), 0.0, (0.0, 0.0, 0.0), saturated, 0.0
    b3 = (lx / t, ly / t, lz / t)
    q = attitude_from_yaw_and_axis(b3, yaw)
    return True, q, t, (lx, ly, lz), saturated, math.acos(max(-1.0, min(1.0, b3[2])))
