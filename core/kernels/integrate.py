"""Classical RK4 of the payload plant and of the attitude-lag plant, compiled, on local floats.

One RK4 step, ``rk4_step``, serves both plants: the force may change within the step (the attitude lag turns
the thrust axis), so it takes the force at the start, the middle and the end of the step. The payload plant
holds one force over the step; the attitude-lag plant evaluates ``T b3`` at the three stage times.
State ``x = (x, y, z, gamma_x, gamma_y, dx, dy, dz, dgamma_x, dgamma_y)`` in m, rad, m/s, rad/s (world, z up).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from core.kernels.attitude import attitude_from_force
from core.kernels.jit import inline_kernel, kernel
from core.kernels.layout import Record
from core.kernels.model import SHIFT_SERIES_MAX, Acc5, accelerations_trig, shifted, shifted_series
from core.kernels.quat import (
    level_attitude,
    matrix_from_quat,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_normalize,
    quat_to_rotvec,
)
from core.kernels.trig import fast_sincos

State10 = tuple[float, float, float, float, float, float, float, float, float, float]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
Trig4 = tuple[float, float, float, float]
Array = NDArray[np.float64]


@inline_kernel
def swing_trig(x: State10) -> Trig4:
    """``(sin gamma_x, cos gamma_x, sin gamma_y, cos gamma_y)`` of the state ``x``."""
    sx, cx = fast_sincos(x[3])
    sy, cy = fast_sincos(x[4])
    return sx, cx, sy, cy


@inline_kernel
def rk4_step_from(
    x: State10, trig: Trig4, a1: Acc5, fa: Vec3, fb: Vec3, fc: Vec3, p: Record, dt: float
) -> State10:
    """``rk4_step`` given ``trig = swing_trig(x)`` and its first stage ``a1 = accelerations(x, fa)`` (the
    caller may need them anyway)."""
    return rk4_stages(x, trig, a1, fa, fb, fc, p, dt, False)[0]


@inline_kernel
def rk4_stages(
    x: State10, trig: Trig4, a1: Acc5, fa: Vec3, fb: Vec3, fc: Vec3, p: Record, dt: float, series_only: bool
) -> tuple[State10, bool]:
    """``rk4_step_from``, and whether every swing-angle step of its stages was within the series of
    ``shifted`` (``SHIFT_SERIES_MAX``). ``series_only`` (a constant of the caller) takes the series for every
    step, with no branch and no call: where the flag is True, the very numbers of ``rk4_step_from``.

    The swing angles of stages 2-4 are the start angles plus a small step: their sines and cosines come from
    the start's by ``shifted`` instead of the maths library."""
    h2, h6 = 0.5 * dt, dt / 6.0
    x0, x1, x2, x3, x4, v0, v1, v2, v3, v4 = x
    s3, c3, s4, c4 = trig
    # The swing angles' steps of stages 3 and 4, h2 * (v + h2 a) and dt * (v + h2 a), are taken as
    # h2 v + h2^2 a: one multiply-add after the acceleration instead of two operations on the chain of
    # dependent operations that sets the speed of RK4.
    hh, dh = h2 * h2, dt * h2
    b0, b1, b2, b3, b4 = v0 + h2 * a1[0], v1 + h2 * a1[1], v2 + h2 * a1[2], v3 + h2 * a1[3], v4 + h2 * a1[4]
    d3, d4 = h2 * v3, h2 * v4
    sx, cx = shifted_series(s3, c3, d3) if series_only else shifted(s3, c3, x3, d3)
    sy, cy = shifted_series(s4, c4, d4) if series_only else shifted(s4, c4, x4, d4)
    step = max(abs(d3), abs(d4))
    a2 = accelerations_trig(sx, cx, sy, cy, b0, b1, b2, b3, b4, fb[0], fb[1], fb[2], p)
    c0, c1, c2, c3_, c4_ = v0 + h2 * a2[0], v1 + h2 * a2[1], v2 + h2 * a2[2], v3 + h2 * a2[3], v4 + h2 * a2[4]
    d3, d4 = h2 * v3 + hh * a1[3], h2 * v4 + hh * a1[4]
    sx, cx = shifted_series(s3, c3, d3) if series_only else shifted(s3, c3, x3, d3)
    sy, cy = shifted_series(s4, c4, d4) if series_only else shifted(s4, c4, x4, d4)
    step = max(step, max(abs(d3), abs(d4)))
    a3 = accelerations_trig(sx, cx, sy, cy, c0, c1, c2, c3_, c4_, fb[0], fb[1], fb[2], p)
    e0, e1, e2, e3, e4 = v0 + dt * a3[0], v1 + dt * a3[1], v2 + dt * a3[2], v3 + dt * a3[3], v4 + dt * a3[4]
    d3, d4 = dt * v3 + dh * a2[3], dt * v4 + dh * a2[4]
    sx, cx = shifted_series(s3, c3, d3) if series_only else shifted(s3, c3, x3, d3)
    sy, cy = shifted_series(s4, c4, d4) if series_only else shifted(s4, c4, x4, d4)
    step = max(step, max(abs(d3), abs(d4)))
    a4 = accelerations_trig(sx, cx, sy, cy, e0, e1, e2, e3, e4, fc[0], fc[1], fc[2], p)
    return (
        x0 + h6 * (v0 + 2.0 * (b0 + c0) + e0),
        x1 + h6 * (v1 + 2.0 * (b1 + c1) + e1),
        x2 + h6 * (v2 + 2.0 * (b2 + c2) + e2),
        x3 + h6 * (v3 + 2.0 * (b3 + c3_) + e3),
        x4 + h6 * (v4 + 2.0 * (b4 + c4_) + e4),
        v0 + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]),
        v1 + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]),
        v2 + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2]),
        v3 + h6 * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3]),
        v4 + h6 * (a1[4] + 2.0 * (a2[4] + a3[4]) + a4[4]),
    ), step <= SHIFT_SERIES_MAX


@inline_kernel
def state_accelerations(x: State10, trig: Trig4, f: Vec3, p: Record) -> Acc5:
    """``accelerations`` at the state ``x`` (``trig = swing_trig(x)``) under the world force ``f`` (N)."""
    return accelerations_trig(
        trig[0], trig[1], trig[2], trig[3], x[5], x[6], x[7], x[8], x[9], f[0], f[1], f[2], p
    )


@kernel
def rk4_step(x: State10, fa: Vec3, fb: Vec3, fc: Vec3, p: Record, dt: float) -> State10:
    """One RK4 step of ``dt`` s with the world force ``fa`` (N) at the start, ``fb`` at the midpoint (stages 2
    and 3) and ``fc`` at the end; ``p`` the plant record. The stage arithmetic of the textbook RK4."""
    trig = swing_trig(x)
    return rk4_step_from(x, trig, state_accelerations(x, trig, fa, p), fa, fb, fc, p, dt)


@kernel
def substeps(duration: float, physics_dt: float) -> int:
    """How many equal RK4 steps of at most ``physics_dt`` s cover ``duration`` s (at least one)."""
    return max(1, math.ceil(duration / physics_dt - 1e-9))


@inline_kernel
def payload_advance_from(
    x: State10, trig: Trig4, a1: Acc5, force: Vec3, p: Record, duration: float, physics_dt: float
) -> State10:
    """``payload_advance`` given ``trig = swing_trig(x)`` and the accelerations ``a1`` at ``x`` under
    ``force`` (its first RK4 stage)."""
    n = substeps(duration, physics_dt)
    h = duration / n
    x = rk4_step_from(x, trig, a1, force, force, force, p, h)
    for _ in range(n - 1):
        x = rk4_step(x, force, force, force, p, h)
    return x


@kernel
def payload_advance(x: State10, force: Vec3, p: Record, duration: float, physics_dt: float) -> State10:
    """The payload plant over ``duration`` s with the world force ``force`` (N) held: equal RK4 substeps."""
    trig = swing_trig(x)
    return payload_advance_from(
        x, trig, state_accelerations(x, trig, force, p), force, p, duration, physics_dt
    )


@kernel
def lag_force(s: float, t_cmd: float, angle: float, u: Vec3, r: tuple[Vec3, Vec3, Vec3], tau: float) -> Vec3:
    """``T b3`` (N, world) ``s`` s into the step: the body z axis turned by ``angle (1 - exp(-s/tau))``
    about the body axis ``u`` (Rodrigues), expressed in the world by the start attitude ``r``."""
    frac = 1.0 if tau <= 0.0 else 1.0 - math.exp(-s / tau)
    phi = angle * frac
    c, sn = math.cos(phi), math.sin(phi)
    ux, uy, uz = u
    k = uz * (1.0 - c)
    vx, vy, vz = uy * sn + ux * k, -ux * sn + uy * k, c + uz * k
    return (
        t_cmd * (r[0][0] * vx + r[0][1] * vy + r[0][2] * vz),
        t_cmd * (r[1][0] * vx + r[1][1] * vy + r[1][2] * vz),
        t_cmd * (r[2][0] * vx + r[2][1] * vy + r[2][2] * vz),
    )


@kernel
def lag_geodesic(
    q0: Quat, q_sp: Quat, thrust: float, thrust_max: float
) -> tuple[float, float, Vec3, tuple[Vec3, Vec3, Vec3]]:
    """``(t_cmd, angle, u, r)`` of one held setpoint of the attitude lag: the thrust applied (N, clipped to
    ``[0, thrust_max]``, 0 when not finite), the geodesic from ``q0`` to ``q_sp`` as an angle (rad) about the
    body axis ``u`` of ``q0``, and the rotation matrix ``r`` of ``q0`` (body to world)."""
    t_cmd = min(thrust_max, max(0.0, thrust)) if math.isfinite(thrust) else 0.0
    q_target = quat_normalize(q_sp)
    # The geodesic from q0 to q_target, as a rotation vector in the body frame of q0.
    rv = quat_to_rotvec(quat_multiply(quat_conjugate(q0), q_target))
    angle = math.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2])
    u = (rv[0] / angle, rv[1] / angle, rv[2] / angle) if angle > 1e-12 else (0.0, 0.0, 1.0)
    return t_cmd, angle, u, matrix_from_quat(q0)


@kernel
def lag_end(q0: Quat, angle: float, u: Vec3, tau: float, duration: float) -> Quat:
    """The attitude ``duration`` s along the geodesic ``(angle, u)`` from ``q0`` (``lag_geodesic``)."""
    frac = 1.0 if tau <= 0.0 else 1.0 - math.exp(-duration / tau)
    return quat_normalize(quat_multiply(q0, quat_from_axis_angle(u, angle * frac)))


@kernel
def attitude_lag_advance(
    x: State10,
    q0: Quat,
    q_sp: Quat,
    thrust: float,
    tau: float,
    thrust_max: float,
    p: Record,
    duration: float,
    physics_dt: float,
) -> tuple[State10, Quat, float]:
    """The attitude-lag plant over ``duration`` s from attitude ``q0`` toward the setpoint ``q_sp`` (body FLU to
    world) with the thrust setpoint ``thrust`` (N, clipped to ``[0, thrust_max]``) held.

    The attitude moves along the geodesic to ``q_sp``, the remaining angle decaying as ``exp(-t / tau)``;
    the force on the model is ``T b3(t)``. Returns the state, the attitude at the end and the thrust applied.
    """
    t_cmd, angle, u, r = lag_geodesic(q0, q_sp, thrust, thrust_max)
    n = substeps(duration, physics_dt)
    h = duration / n
    h2, h6 = 0.5 * h, h / 6.0
    s = 0.0  # time into the step, integrated like a state (ds/dt = 1) as the generic RK4 does
    for _ in range(n):
        fa = lag_force(s, t_cmd, angle, u, r, tau)
        fb = lag_force(s + h2 * 1.0, t_cmd, angle, u, r, tau)
        fc = lag_force(s + h * 1.0, t_cmd, angle, u, r, tau)
        x = rk4_step(x, fa, fb, fc, p, h)
        s = s + h6 * (1.0 + 2.0 * (1.0 + 1.0) + 1.0)
    return x, lag_end(q0, angle, u, tau, duration), t_cmd


@kernel
def lag_force_series(
    force: Array, h: float, tau: float, yaw: float, tilt_max: float, thrust_max: float
) -> Array:
    """The mean force ``T b3`` (N, world) the attitude-lag plant applies over each sample interval of ``h`` s
    when the commanded force is ``force[k]`` (N, world, ``(n, 3)``, held from sample to sample), shape
    ``(n, 3)``. The setpoint of each sample is ``attitude_from_force`` (yaw ``yaw`` rad, the tilt and
    thrust limits, rad and N); the attitude starts at the first setpoint. The mean over the interval is
    Simpson's rule on the lag's own ``lag_force`` (what identification compares the motion with)."""
    n = force.shape[0]
    out = np.empty((n, 3))
    q = level_attitude(yaw)
    for k in range(n):
        valid, q_sp, thrust, _f, _sat, _tilt = attitude_from_force(
            force[k, 0], force[k, 1], force[k, 2], yaw, tilt_max, 0.0, thrust_max
        )
        if not valid:  # hold the attitude, no thrust (as the plant does)
            q_sp, thrust = q, 0.0
        if k == 0:
            q = q_sp
        t_cmd, angle, u, r = lag_geodesic(q, q_sp, thrust, thrust_max)
        fa = lag_force(0.0, t_cmd, angle, u, r, tau)
        fb = lag_force(0.5 * h, t_cmd, angle, u, r, tau)
        fc = lag_force(h, t_cmd, angle, u, r, tau)
        for j in range(3):
            out[k, j] = (fa[j] + 4.0 * fb[j] + fc[j]) / 6.0
        q = lag_end(q, angle, u, tau, h)
    return out
