"""The cable that can go slack, and the drag of the air on both bodies, as compiled kernels.

A hybrid plant state is a flat float64 array of ``N_HYBRID`` entries. ``X_MODE`` is ``TAUT`` or ``SLACK``:

- taut: ``x[0:10] = q, dq`` of the paper's 5-DOF model (m, rad, m/s, rad/s; world frame, z up);
- slack: two point masses, ``x[0:3]`` / ``x[3:6]`` the quadrotor's position (m) and velocity (m/s), ``x[6:9]``
  / ``x[9:12]`` the payload's, world frame.

Taut, the model is the paper's with two additions that vanish in still air: the quadrotor's drag acts on its
velocity relative to the air, ``-c (v - w)`` (so the wind adds ``c w``), and the payload feels the change
the wind makes to its quadratic drag, ``-c_p (|v_p - w| (v_p - w) - |v_p| v_p)``. The paper's swing drag
``c_gx, c_gy`` is fitted in still air and already holds the payload's still-air drag; adding it again would
count it twice. Slack, the payload has no swing coordinates and feels its whole drag
``-c_p |v_p - w| (v_p - w)``; the quadrotor ``-c (v - w)`` as before. Quadratic, because a payload of a few
centimetres at 0.5-3 m/s flies at Reynolds numbers of 10^3-10^4, where a sphere's drag coefficient is flat
(about 0.47) and the force goes with the square of the speed.

Switching, checked at the start of every physics step:

- taut -> slack when the cable tension the model needs (``tension``) is not positive: a cable cannot push;
- slack -> taut when the distance reaches ``l`` with the payload moving away (``v_r = (v_p - v_q) . u > 0``):
  an impulse ``mu (1 + e) v_r`` along the cable (``mu = m_q m_p / (m_q + m_p)``, restitution ``e``) makes the
  radial relative velocity ``-e v_r``, conserving linear momentum and losing ``1/2 mu (1 - e^2) v_r^2``. The
  positions are first brought back to distance ``l`` along the cable about the centre of mass (the step's
  overshoot, at most ``v_r dt``). With ``e = 0``, or a rebound slower than ``g dt`` (which the next step would
  undo), the cable is taut again.

The floor (plant record ``P_FLOOR`` 1.0, at ``z = P_GROUND_Z``): ``core.kernels.floor``. With none, nothing
above changes (the same operations, bit for bit). Its contacts are in the slack layout; a taut step that ends
with the payload or the quadrotor below it is rewritten as the two free masses first, and the contact's
impulses bring the taut layout back when the cable holds both bodies off the floor.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from core.kernels.floor import below_floor, floor_contacts
from core.kernels.integrate import lag_end, lag_force, lag_geodesic
from core.kernels.jit import kernel
from core.kernels.layout import (
    N_XH0,
    P_C_X,
    P_C_Y,
    P_C_Z,
    P_FLOOR,
    P_G,
    P_GROUND_Z,
    P_L,
    P_M_P,
    P_M_Q,
    Record,
)
from core.kernels.model import accelerations_loaded
from core.kernels.trig import fast_sincos
from core.kernels.wind import wind_at

Array = NDArray[np.float64]
Acc5 = tuple[float, float, float, float, float]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

X_MODE = 12
N_HYBRID = 13
TAUT = 0.0
SLACK = 1.0
#: The tension (as a fraction of the payload's weight) at or below which the cable counts as slack.
SLACK_TENSION_FRACTION = 1e-9
assert N_XH0 == N_HYBRID


@kernel
def payload_velocity(
    gx: float, gy: float, xd: float, yd: float, zd: float, gxd: float, gyd: float, l: float
) -> Vec3:
    """The payload's velocity (m/s, world) from the 5-DOF rates."""
    sx, cx = fast_sincos(gx)
    sy, cy = fast_sincos(gy)
    return (
        xd + l * (cx * cy * gxd - sx * sy * gyd),
        yd + l * cy * gyd,
        zd + l * (sx * cy * gxd + cx * sy * gyd),
    )


@kernel
def payload_drag(vx: float, vy: float, vz: float, wx: float, wy: float, wz: float, c_p: float) -> Vec3:
    """The payload's whole quadratic drag ``-c_p |v - w| (v - w)`` in N (``c_p`` in kg/m)."""
    rx, ry, rz = vx - wx, vy - wy, vz - wz
    s = -c_p * math.sqrt(rx * rx + ry * ry + rz * rz)
    return (s * rx, s * ry, s * rz)


@kernel
def payload_wind_force(vx: float, vy: float, vz: float, wx: float, wy: float, wz: float, c_p: float) -> Vec3:
    """What the wind ``w`` changes in the payload's drag: ``-c_p (|v - w| (v - w) - |v| v)`` in N."""
    ax, ay, az = payload_drag(vx, vy, vz, wx, wy, wz, c_p)
    bx, by, bz = payload_drag(vx, vy, vz, 0.0, 0.0, 0.0, c_p)
    return (ax - bx, ay - by, az - bz)


@kernel
def taut_rates(
    x: tuple[float, float, float, float, float, float, float, float, float, float],
    f: Vec3,
    w: Vec3,
    p: Record,
    c_p: float,
) -> tuple[tuple[float, float, float, float, float, float, float, float, float, float], float]:
    """``d(q, dq)/dt`` of the taut model in wind ``w`` (m/s), and the cable tension (N) it implies."""
    gx, gy, xd, yd, zd, gxd, gyd = x[3], x[4], x[5], x[6], x[7], x[8], x[9]
    l = p[P_L]
    vp = payload_velocity(gx, gy, xd, yd, zd, gxd, gyd, l)
    fp = payload_wind_force(vp[0], vp[1], vp[2], w[0], w[1], w[2], c_p)
    fx = f[0] + p[P_C_X] * w[0]
    fy = f[1] + p[P_C_Y] * w[1]
    fz = f[2] + p[P_C_Z] * w[2]
    a = accelerations_loaded(gx, gy, xd, yd, zd, gxd, gyd, fx, fy, fz, fp[0], fp[1], fp[2], p)
    # Tension from the payload's radial balance m_p a_p = m_p g_vec + fp - T u, with
    # u . a_p = u . a_q - |du/dt|^2 l (the swing drag acts across the cable, not along it).
    sx, cx = fast_sincos(gx)
    sy, cy = fast_sincos(gy)
    ux, uy, uz = sx * cy, sy, -cx * cy
    m_p = p[P_M_P]
    spin2 = cy * cy * gxd * gxd + gyd * gyd
    tension = (
        -m_p * p[P_G] * uz
        + ux * fp[0]
        + uy * fp[1]
        + uz * fp[2]
        - m_p * (ux * a[0] + uy * a[1] + uz * a[2])
        + m_p * l * spin2
    )
    return (x[5], x[6], x[7], x[8], x[9], a[0], a[1], a[2], a[3], a[4]), tension


@kernel
def taut_tension(x: Array, f: Vec3, w: Vec3, p: Record, c_p: float) -> float:
    """The cable tension (N) of the taut state ``x[0:10]`` under force ``f`` (N) in wind ``w`` (m/s)."""
    s = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9])
    return taut_rates(s, f, w, p, c_p)[1]


@kernel
def _taut_rk4(
    x: Array,
    s0: tuple[float, float, float, float, float, float, float, float, float, float],
    k1: tuple[float, float, float, float, float, float, float, float, float, float],
    fb: Vec3,
    fc: Vec3,
    w: Vec3,
    p: Record,
    c_p: float,
    h: float,
) -> None:
    """One RK4 step of ``h`` s of the taut model from ``s0 = x[0:10]`` into ``x``, ``w`` held, the force ``fb``
    (N) at the midpoint and ``fc`` at the end; ``k1``: the rates at ``s0`` under the force at the start (the
    caller computed them with the tension)."""
    h2 = 0.5 * h
    s1 = (
        s0[0] + h2 * k1[0], s0[1] + h2 * k1[1], s0[2] + h2 * k1[2], s0[3] + h2 * k1[3], s0[4] + h2 * k1[4],
        s0[5] + h2 * k1[5], s0[6] + h2 * k1[6], s0[7] + h2 * k1[7], s0[8] + h2 * k1[8], s0[9] + h2 * k1[9],
    )  # fmt: skip
    k2 = taut_rates(s1, fb, w, p, c_p)[0]
    s2 = (
        s0[0] + h2 * k2[0], s0[1] + h2 * k2[1], s0[2] + h2 * k2[2], s0[3] + h2 * k2[3], s0[4] + h2 * k2[4],
        s0[5] + h2 * k2[5], s0[6] + h2 * k2[6], s0[7] + h2 * k2[7], s0[8] + h2 * k2[8], s0[9] + h2 * k2[9],
    )  # fmt: skip
    k3 = taut_rates(s2, fb, w, p, c_p)[0]
    s3 = (
        s0[0] + h * k3[0], s0[1] + h * k3[1], s0[2] + h * k3[2], s0[3] + h * k3[3], s0[4] + h * k3[4],
        s0[5] + h * k3[5], s0[6] + h * k3[6], s0[7] + h * k3[7], s0[8] + h * k3[8], s0[9] + h * k3[9],
    )  # fmt: skip
    k4 = taut_rates(s3, fc, w, p, c_p)[0]
    h6 = h / 6.0
    for i in range(10):
        x[i] = s0[i] + h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


@kernel
def _free_rates(s: Array, f: Vec3, w: Vec3, p: Record, c_p: float, out: Array) -> None:
    """``d/dt`` of the two free point masses ``s[0:12]`` into ``out[0:12]``."""
    m_q, m_p, g = p[P_M_Q], p[P_M_P], p[P_G]
    fd = payload_drag(s[9], s[10], s[11], w[0], w[1], w[2], c_p)
    for i in range(3):
        out[i] = s[3 + i]
        out[6 + i] = s[9 + i]
        out[9 + i] = fd[i] / m_p
    out[3] = (f[0] - p[P_C_X] * (s[3] - w[0])) / m_q
    out[4] = (f[1] - p[P_C_Y] * (s[4] - w[1])) / m_q
    out[5] = (f[2] - p[P_C_Z] * (s[5] - w[2])) / m_q - g
    out[11] -= g


@kernel
def _free_rk4(x: Array, fa: Vec3, fb: Vec3, fc: Vec3, w: Vec3, p: Record, c_p: float, h: float) -> None:
    """One RK4 step of ``h`` s of the two free masses on ``x[0:12]``, in place; the force (N) on the
    quadrotor ``fa`` at the start, ``fb`` at the midpoint, ``fc`` at the end."""
    k1, k2, k3, k4, s = np.empty(12), np.empty(12), np.empty(12), np.empty(12), np.empty(12)
    _free_rates(x, fa, w, p, c_p, k1)
    for i in range(12):
        s[i] = x[i] + 0.5 * h * k1[i]
    _free_rates(s, fb, w, p, c_p, k2)
    for i in range(12):
        s[i] = x[i] + 0.5 * h * k2[i]
    _free_rates(s, fb, w, p, c_p, k3)
    for i in range(12):
        s[i] = x[i] + h * k3[i]
    _free_rates(s, fc, w, p, c_p, k4)
    for i in range(12):
        x[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


@kernel
def taut_to_free(x: Array, l: float) -> None:
    """Rewrite the taut state ``x`` in place as the two point masses (positions and velocities unchanged)."""
    gx, gy = x[3], x[4]
    sx, cx = fast_sincos(gx)
    sy, cy = fast_sincos(gy)
    vp = payload_velocity(gx, gy, x[5], x[6], x[7], x[8], x[9], l)
    qx, qy, qz, vx, vy, vz = x[0], x[1], x[2], x[5], x[6], x[7]
    x[0], x[1], x[2], x[3], x[4], x[5] = qx, qy, qz, vx, vy, vz
    x[6], x[7], x[8] = qx + l * sx * cy, qy + l * sy, qz - l * cx * cy
    x[9], x[10], x[11] = vp[0], vp[1], vp[2]
    x[X_MODE] = SLACK


@kernel
def free_coordinates(
    x: Array,
) -> tuple[float, float, float, float, float, float, float, float, float, float, float]:
    """``(q, dq, d)`` of two free masses: the quadrotor's position and velocity, the swing angles of the
    quad-payload direction and their rates (from the relative velocity across it), and the distance ``d`` (m)."""
    rx, ry, rz = x[6] - x[0], x[7] - x[1], x[8] - x[2]
    d = math.sqrt(rx * rx + ry * ry + rz * rz)
    ux, uy, uz = rx / d, ry / d, rz / d
    gy = math.asin(min(1.0, max(-1.0, uy)))
    gx = math.atan2(ux, -uz)
    sx, cx = fast_sincos(gx)
    sy, cy = fast_sincos(gy)
    wx, wy, wz = x[9] - x[3], x[10] - x[4], x[11] - x[5]
    gxd = (cx * cy * wx + sx * cy * wz) / (d * cy * cy)
    gyd = (-sx * sy * wx + cy * wy + cx * sy * wz) / d
    return (x[0], x[1], x[2], gx, gy, x[3], x[4], x[5], gxd, gyd, d)


@kernel
def jerk(x: Array, p: Record, e: float, h: float) -> tuple[float, float]:
    """If the free masses ``x`` are at distance ``>= l`` and parting, apply the cable's jerk in place.

    Returns the impulse (N s, on the payload towards the quadrotor) and the kinetic energy lost (J); both 0
    when there is no jerk. Taut again afterwards (``x`` rewritten as 5-DOF coordinates) unless the rebound
    ``e v_r`` is at least ``g h`` (``h``: the physics step, s).
    """
    m_q, m_p, l = p[P_M_Q], p[P_M_P], p[P_L]
    rx, ry, rz = x[6] - x[0], x[7] - x[1], x[8] - x[2]
    d = math.sqrt(rx * rx + ry * ry + rz * rz)
    ux, uy, uz = rx / d, ry / d, rz / d
    v_r = (x[9] - x[3]) * ux + (x[10] - x[4]) * uy + (x[11] - x[5]) * uz
    if d < l or v_r <= 0.0:
        return 0.0, 0.0
    mt = m_q + m_p
    mu = m_q * m_p / mt
    impulse = mu * (1.0 + e) * v_r
    for i in range(3):
        u = (ux, uy, uz)[i]
        x[3 + i] += impulse / m_q * u
        x[9 + i] -= impulse / m_p * u
        # Back to distance l along the cable, the centre of mass where it was.
        x[i] += (d - l) * m_p / mt * u
        x[6 + i] -= (d - l) * m_q / mt * u
    loss = 0.5 * mu * (1.0 - e * e) * v_r * v_r
    if e * v_r < p[P_G] * h:
        q = free_coordinates(x)
        for i in range(10):
            x[i] = q[i]
        x[X_MODE] = TAUT
    return impulse, loss


@kernel
def hybrid_advance(
    x: Array,
    f: Vec3,
    series: Array,
    dt_w: float,
    t0: float,
    p: Record,
    c_p: float,
    e: float,
    hybrid: bool,
    h: float,
    n: int,
) -> tuple[Array, float, float, int]:
    """``n`` physics steps of ``h`` s from ``x`` at time ``t0`` s with the force ``f`` (N, world) held.

    The wind comes from ``series`` (sampled every ``dt_w`` s from ``t = 0``), read at each step's midpoint
    and held over it. ``hybrid`` False is the rigid cable (always taut, tension may go negative). Returns the
    new state, the summed jerk impulse (N s), the kinetic energy the jerks took (J) and their count.
    """
    y = x.copy()
    impulse = loss = 0.0
    jerks = 0
    for k in range(n):
        w = wind_at(series, dt_w, t0 + (k + 0.5) * h)
        j, de = hybrid_step(y, f, f, f, w, p, c_p, e, hybrid, h)
        if j > 0.0:
            impulse += j
            loss += de
            jerks += 1
    return y, impulse, loss, jerks


@kernel
def hybrid_step(
    y: Array, fa: Vec3, fb: Vec3, fc: Vec3, w: Vec3, p: Record, c_p: float, e: float, hybrid: bool, h: float
) -> tuple[float, float]:
    """One physics step of ``h`` s of the hybrid state ``y`` in place, in the wind ``w`` (m/s) held, with the
    force (N, world) ``fa`` at the start, ``fb`` at the midpoint and ``fc`` at the end (the attitude lag turns
    it within the step). Switches as the module says; returns the jerk's impulse (N s) and energy lost (J)."""
    floor = p[P_FLOOR] != 0.0
    if y[X_MODE] == TAUT:
        s0 = (y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], y[8], y[9])
        k1, tension = taut_rates(s0, fa, w, p, c_p)
        if not (hybrid and tension <= SLACK_TENSION_FRACTION * p[P_M_P] * p[P_G]):
            _taut_rk4(y, s0, k1, fb, fc, w, p, c_p, h)
            if floor and below_floor(y, p):
                taut_to_free(y, p[P_L])
                return _contacts(y, False, 0.0, 0.0, p, e, h)
            return 0.0, 0.0
        taut_to_free(y, p[P_L])
    if not floor:
        _free_rk4(y, fa, fb, fc, w, p, c_p, h)
        return jerk(y, p, e, h)
    ground = p[P_GROUND_Z]
    rested = y[2] == ground and y[3] == 0.0 and y[4] == 0.0 and y[5] == 0.0
    qx, qy = y[0], y[1]
    _free_rk4(y, fa, fb, fc, w, p, c_p, h)
    return _contacts(y, rested, qx, qy, p, e, h)


@kernel
def _contacts(
    y: Array, rested: bool, qx0: float, qy0: float, p: Record, e: float, h: float
) -> tuple[float, float]:
    """``core.kernels.floor.floor_contacts`` on the free masses ``y``, then the taut layout if it says so."""
    j, loss, taut = floor_contacts(y, rested, qx0, qy0, p, e, h)
    if taut:
        q = free_coordinates(y)
        for i in range(10):
            y[i] = q[i]
        y[X_MODE] = TAUT
    return j, loss


@kernel
def hybrid_lag_advance(
    x: Array,
    q0: Quat,
    q_sp: Quat,
    thrust: float,
    tau: float,
    thrust_max: float,
    series: Array,
    dt_w: float,
    t0: float,
    p: Record,
    c_p: float,
    e: float,
    hybrid: bool,
    h: float,
    n: int,
) -> tuple[Array, Quat, float, float, float, int]:
    """``hybrid_advance`` behind the attitude lag of ``core.kernels.integrate.attitude_lag_advance``: from the
    attitude ``q0`` toward ``q_sp`` (body FLU to world) with the lag ``tau`` (s) and the thrust ``thrust``
    (N, clipped to ``[0, thrust_max]``) held, the force ``T b3(t)`` at each RK4 stage's time. Returns the
    state, the attitude at the end, the thrust applied, the jerks' impulse (N s), energy lost (J), count."""
    t_cmd, angle, u, r = lag_geodesic(q0, q_sp, thrust, thrust_max)
    y = x.copy()
    impulse = loss = 0.0
    jerks = 0
    s = 0.0  # time into the tick, summed as attitude_lag_advance sums it
    for k in range(n):
        w = wind_at(series, dt_w, t0 + (k + 0.5) * h)
        fa = lag_force(s, t_cmd, angle, u, r, tau)
        fb = lag_force(s + 0.5 * h * 1.0, t_cmd, angle, u, r, tau)
        fc = lag_force(s + h * 1.0, t_cmd, angle, u, r, tau)
        j, de = hybrid_step(y, fa, fb, fc, w, p, c_p, e, hybrid, h)
        if j > 0.0:
            impulse += j
            loss += de
            jerks += 1
        s = s + h / 6.0 * (1.0 + 2.0 * (1.0 + 1.0) + 1.0)
    return y, lag_end(q0, angle, u, tau, n * h), t_cmd, impulse, loss, jerks


@kernel
def cable_tension(x: Array, f: Vec3, w: Vec3, p: Record, c_p: float) -> float:
    """The tension (N) of the hybrid state ``x`` under force ``f`` in wind ``w``: the model's when taut, 0 slack."""
    if x[X_MODE] != TAUT:
        return 0.0
    return taut_tension(x, f, w, p, c_p)


@kernel
def hybrid_coordinates(
    x: Array,
) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """The 5-DOF coordinates ``(q, dq)`` of ``x``; slack, those of the quad-payload direction (``free_coordinates``)."""
    if x[X_MODE] == TAUT:
        return (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9])
    c = free_coordinates(x)
    return (c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8], c[9])


@kernel
def hybrid_kick(x: Array, dgamma_x: float, dgamma_y: float) -> None:
    """Add ``(dgamma_x, dgamma_y)`` rad/s to the swing rates of ``x`` in place; slack, change the payload's
    velocity across the quad-payload direction as those rates would."""
    if x[X_MODE] == TAUT:
        x[8] += dgamma_x
        x[9] += dgamma_y
        return
    c = free_coordinates(x)
    gx, gy, d = c[3], c[4], c[10]
    sx, cx = fast_sincos(gx)
    sy, cy = fast_sincos(gy)
    x[9] += d * (cx * cy * dgamma_x - sx * sy * dgamma_y)
    x[10] += d * cy * dgamma_y
    x[11] += d * (sx * cy * dgamma_x + cx * sy * dgamma_y)


@kernel
def thrust_cut(t: float, start: float, duration: float) -> bool:
    """Whether the tick at ``t`` s falls in the thrust cut ``[start, start + duration)`` s (1 ns of slack for
    a clock that sums its steps)."""
    return start - 1e-9 <= t < start + duration - 1e-9
