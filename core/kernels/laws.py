"""The control laws, compiled: the adaptive anti-swing law (paper eqs 16-22) and the hover LQR.

The one implementation: ``core.controllers.adaptive`` / ``core.controllers.lqr`` (the live loop, the
step-by-step simulator) and the engine call these kernels. Positions in m, rates in m/s and rad/s (world,
z up), forces in N. Readings of the paper as in docs/paper-notes.md section 2.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.jit import inline_kernel, kernel, tick_kernel
from core.kernels.layout import (
    E_CX_HAT,
    E_CY_HAT,
    E_CZ_HAT,
    E_MP_HAT,
    G_ALPHA,
    G_EPS_X,
    G_EPS_Y,
    G_EPS_Z,
    G_K_DGX,
    G_K_DGY,
    G_K_DX,
    G_K_DY,
    G_K_DZ,
    G_K_PX,
    G_K_PY,
    G_K_PZ,
    G_KAPPA_X,
    G_KAPPA_Y,
    G_KAPPA_Z,
    G_MU_MP,
    G_MU_X,
    G_MU_Y,
    G_MU_Z,
    N_LQR_STATE,
    Record,
)
from core.kernels.trig import fast_sin

Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]
Est4 = tuple[float, float, float, float]

#: Fraction of the barrier width beyond which the error barrier is evaluated as if at its edge, so a state
#: outside the barrier (a live glitch, a shrunken ``eps``) gives a large finite push back instead of inf/NaN.
BARRIER_EDGE = 0.999


@inline_kernel
def rho(s: float) -> float:
    """The differentiable saturation of eq (22): ``sin(s)`` inside ``|s| <= pi/2``, ``+-1`` outside."""
    if s > 0.5 * math.pi:
        return 1.0
    if s < -0.5 * math.pi:
        return -1.0
    return fast_sin(s)


@inline_kernel
def error_barrier(e: float, eps: float) -> float:
    """``s = 2 eps^2 / (eps^2 - e^2)^2`` in 1/m^2, the gradient weight of ``e^2 / (eps^2 - e^2)``."""
    e_eff = min(abs(e), BARRIER_EDGE * eps)
    gap = eps * eps - e_eff * e_eff
    return 2.0 * eps * eps / (gap * gap)


@kernel
def literal_barrier(pos: float, target: float, eps: float) -> float:
    """The printed ``s = [sqrt(2) (x_d + eps) / ((x_d + eps)^2 - x^2)]^2`` (bounds ``|x|`` about the origin)."""
    b = target + eps
    gap = b * b - pos * pos
    if abs(gap) < 1e-9:
        gap = math.copysign(1e-9, gap if gap != 0.0 else 1.0)
    r = math.sqrt(2.0) * b / gap
    return r * r


@inline_kernel
def gain_values(k: np.ndarray) -> tuple[float, ...]:
    """The gain record (``G_*``) as a tuple of its values: a flight loop passes these to ``adaptive_step``,
    whose inlined calls would count references to an array (``core.kernels.jit.tick_kernel``)."""
    return (
        k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8], k[9], k[10], k[11], k[12], k[13], k[14], k[15],
        k[16], k[17], k[18],
    )  # fmt: skip


@inline_kernel
def adaptive_step(
    est: Est4,
    q: Vec5,
    dq: Vec5,
    target: Vec3,
    k: Record,
    m_q: float,
    g: float,
    literal: bool,
    barrier_in_z: bool,
    dt: float,
) -> tuple[Vec3, Est4]:
    """Force of eq (16) (N, world) from the estimates ``est`` (``E_*``: kg, N s/m), then one Euler step of
    eq (21) over ``dt`` s: returns ``(force, new_est)``. ``k``: the gain record (``G_*``); ``m_q`` (kg) and
    ``g`` (m/s^2) known to the law; ``literal`` picks the printed barrier, ``barrier_in_z`` puts ``s_z`` in
    ``Delta_z``. Read as ``delta_x = xdot``, ``delta_z = [1, zdot]``, ``xi_z = [(m_q + m_p_hat) g, c_z_hat]``."""
    x, y, z = q[0], q[1], q[2]
    xd, yd, zd, gxd, gyd = dq
    e_x, e_y, e_z = x - target[0], y - target[1], z - target[2]
    if literal:
        s_x = literal_barrier(x, target[0], k[G_EPS_X])
        s_y = literal_barrier(y, target[1], k[G_EPS_Y])
        s_z = literal_barrier(z, target[2], k[G_EPS_Z])
    else:
        s_x = error_barrier(e_x, k[G_EPS_X])
        s_y = error_barrier(e_y, k[G_EPS_Y])
        s_z = error_barrier(e_z, k[G_EPS_Z])
    # The barriers (a division each) end their chain last: the rest of the force is summed meanwhile.
    delta_x = (k[G_KAPPA_X] * e_x) * s_x
    delta_y = (k[G_KAPPA_Y] * e_y) * s_y
    delta_z = (k[G_KAPPA_Z] * e_z) * (s_z if barrier_in_z else 1.0)
    mp_hat, cx_hat, cy_hat, cz_hat = est[E_MP_HAT], est[E_CX_HAT], est[E_CY_HAT], est[E_CZ_HAT]
    weight_hat = (m_q + mp_hat) * g
    f_x = (-k[G_K_PX] * e_x - k[G_K_DX] * xd + k[G_K_DGX] * gxd + xd * cx_hat) - delta_x
    f_y = (-k[G_K_PY] * e_y - k[G_K_DY] * yd + k[G_K_DGY] * gyd + yd * cy_hat) - delta_y
    f_z = (-k[G_K_PZ] * e_z - k[G_K_DZ] * zd + weight_hat + zd * cz_hat) - delta_z
    # Eq (21): xi_hat_dot = -Gamma delta (alpha qdot + rho(e/2)).
    alpha = k[G_ALPHA]
    w_x = alpha * xd + rho(0.5 * e_x)
    w_y = alpha * yd + rho(0.5 * e_y)
    w_z = alpha * zd + rho(0.5 * e_z)
    new_est = (
        mp_hat - dt * k[G_MU_MP] * w_z / g,
        cx_hat - dt * k[G_MU_X] * xd * w_x,
        cy_hat - dt * k[G_MU_Y] * yd * w_y,
        cz_hat - dt * k[G_MU_Z] * zd * w_z,
    )
    return (f_x, f_y, f_z), new_est


@tick_kernel
def lqr_force(q: Vec5, dq: Vec5, target: Vec3, gain: Record, weight: float) -> Vec3:
    """``f = -K x + [0, 0, weight]`` (N, world) with ``x = [e, dp, gamma, dgamma]`` (m, m/s, rad, rad/s),
    ``gain`` the 3x10 ``K`` flattened row-major, ``weight`` the feed-forward ``(m_q + m_p_nominal) g`` in N."""
    x = (
        q[0] - target[0],
        q[1] - target[1],
        q[2] - target[2],
        dq[0],
        dq[1],
        dq[2],
        q[3],
        q[4],
        dq[3],
        dq[4],
    )
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    for j in range(N_LQR_STATE):
        f0 += gain[j] * x[j]
        f1 += gain[N_LQR_STATE + j] * x[j]
        f2 += gain[2 * N_LQR_STATE + j] * x[j]
    return (-f0, -f1, -f2 + weight)
