"""The 5-DOF model's accelerations (paper eq 1, corrected as in docs/paper-notes.md section 1), compiled.

The one implementation: ``core.model.accelerations`` and every plant and the engine call this kernel.
"""

from __future__ import annotations

import math

from core.kernels.jit import kernel
from core.kernels.layout import P_C_GX, P_C_GY, P_C_X, P_C_Y, P_C_Z, P_G, P_L, P_M_P, P_M_Q, Record

Acc5 = tuple[float, float, float, float, float]


@kernel
def accelerations(
    gx: float,
    gy: float,
    xd: float,
    yd: float,
    zd: float,
    gxd: float,
    gyd: float,
    fx: float,
    fy: float,
    fz: float,
    p: Record,
) -> Acc5:
    """``ddq = (ax, ay, az, ddgamma_x, ddgamma_y)`` in m/s^2 and rad/s^2 for the world force ``f`` (N).

    ``p`` is the plant record (``P_*``).
    Swing angles ``gx, gy`` (rad), rates ``xd, yd, zd`` (m/s, world, z up) and ``gxd, gyd`` (rad/s). Closed
    form: the pendulum equations decouple after eliminating the quadrotor acceleration, because
    ``J^T J = diag(cos^2 gy, 1)`` for the cable direction Jacobian ``J``. Singular at ``gamma_y = +-90 deg``.
    """
    sx, cx = math.sin(gx), math.cos(gx)
    sy, cy = math.sin(gy), math.cos(gy)
    m_p, l, g = p[P_M_P], p[P_L], p[P_G]
    mt = p[P_M_Q] + m_p
    # w = dJ/dt gamma_dot: the centripetal part of the payload acceleration per unit cable length.
    gxd2, gyd2, gxy2 = gxd * gxd, gyd * gyd, 2.0 * gxd * gyd
    wx = -sx * cy * (gxd2 + gyd2) - cx * sy * gxy2
    wy = -sy * gyd2
    wz = cx * cy * (gxd2 + gyd2) - sx * sy * gxy2
    mpl = m_p * l
    # Right-hand side of the translational equations: forces, drag, weight, payload centripetal reaction.
    r1x = fx - p[P_C_X] * xd - mpl * wx
    r1y = fy - p[P_C_Y] * yd - mpl * wy
    r1z = fz - p[P_C_Z] * zd - mt * g - mpl * wz
    # Cable-direction Jacobian columns J0 = du/dgx, J1 = du/dgy.
    j0x, j0z = cx * cy, sx * cy
    j1x, j1y, j1z = -sx * sy, cy, cx * sy
    lwz_g = l * wz + g
    r2x = -mpl * (j0x * l * wx + j0z * lwz_g) - p[P_C_GX] * gxd
    r2y = -mpl * (j1x * l * wx + j1y * l * wy + j1z * lwz_g) - p[P_C_GY] * gyd
    k = mpl / mt
    denom = m_p * l * l * (p[P_M_Q] / mt)
    ggx = (r2x - k * (j0x * r1x + j0z * r1z)) / (denom * cy * cy)
    ggy = (r2y - k * (j1x * r1x + j1y * r1y + j1z * r1z)) / denom
    ax = (r1x - mpl * (j0x * ggx + j1x * ggy)) / mt
    ay = (r1y - mpl * (j1y * ggy)) / mt
    az = (r1z - mpl * (j0z * ggx + j1z * ggy)) / mt
    return (ax, ay, az, ggx, ggy)


@kernel
def rigid_tension(
    gx: float, gy: float, gxd: float, gyd: float, ax: float, ay: float, az: float, p: Record
) -> float:
    """Tension (N) of the rigid cable, from the payload's radial balance ``m_p a_p = m_p g_vec - T u``, given
    the swing angles (rad) and rates (rad/s) and the quadrotor's acceleration ``a`` (m/s^2, world): with
    ``u . a_p = u . a - |du/dt|^2 l`` (``u`` the cable direction, quadrotor to payload). Negative when a
    real cable would go slack."""
    sx, cx = math.sin(gx), math.cos(gx)
    sy, cy = math.sin(gy), math.cos(gy)
    ux, uy, uz = sx * cy, sy, -cx * cy
    m_p = p[P_M_P]
    spin2 = cy * cy * gxd * gxd + gyd * gyd
    return -m_p * p[P_G] * uz - m_p * (ux * ax + uy * ay + uz * az) + m_p * p[P_L] * spin2
