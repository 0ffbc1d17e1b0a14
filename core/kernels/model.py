"""The 5-DOF model's accelerations (paper eq 1, corrected as in docs/paper-notes.md section 1), compiled.

The one implementation: ``core.model.accelerations`` and every plant and the engine call this kernel.
"""

from __future__ import annotations

from core.kernels.jit import inline_kernel, kernel
from core.kernels.layout import P_C_GX, P_C_GY, P_C_X, P_C_Y, P_C_Z, P_G, P_L, P_M_P, P_M_Q, Record
from core.kernels.trig import cos_poly, fast_sincos, sin_poly

Acc5 = tuple[float, float, float, float, float]


#: Largest angle step (rad) that ``shifted`` takes by the angle-addition formula; beyond it, ``fast_sincos``.
SHIFT_SERIES_MAX = 0.05


@inline_kernel
def shifted(s: float, c: float, a: float, d: float) -> tuple[float, float]:
    """``(sin(a + d), cos(a + d))`` given ``s = sin(a)``, ``c = cos(a)`` (angles in rad).

    An RK4 stage moves a swing angle by ``d = h * rate``, a milliradian at 1 kHz; the angle-addition formula
    with the sine and cosine polynomials of the small step costs a dozen multiply-adds where a call to the
    maths library costs tens of nanoseconds. Larger steps take ``fast_sincos`` of the sum. (A Taylor series
    written with divisions by the factorials cost more than the rest of the step: a division by a constant
    that is not a power of two stays a division without fastmath.)
    """
    if abs(d) > SHIFT_SERIES_MAX:
        return fast_sincos(a + d)
    sd, cd = sin_poly(d), cos_poly(d)
    return s * cd + c * sd, c * cd - s * sd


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
    sx, cx = fast_sincos(gx)
    sy, cy = fast_sincos(gy)
    return accelerations_trig(sx, cx, sy, cy, xd, yd, zd, gxd, gyd, fx, fy, fz, p)


@inline_kernel
def accelerations_trig(
    sx: float,
    cx: float,
    sy: float,
    cy: float,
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
    """``accelerations`` given the sines and cosines of the swing angles (``sx = sin(gamma_x)``...)."""
    return accelerations_loaded_trig(sx, cx, sy, cy, xd, yd, zd, gxd, gyd, fx, fy, fz, 0.0, 0.0, 0.0, p)


@kernel
def accelerations_loaded(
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
    fpx: float,
    fpy: float,
    fpz: float,
    p: Record,
) -> Acc5:
    """``accelerations`` with the force ``f`` (N) on the quadrotor and ``fp`` (N, world) on the payload (the
    wind's drag on it): ``fp`` on the translational rows and ``l J^T fp`` on the swing rows."""
    sx, cx = fast_sincos(gx)
    sy, cy = fast_sincos(gy)
    return accelerations_loaded_trig(
        sx,
        cx,
        sy,
        cy,
        xd,
        yd,
        zd,
        gxd,
        gyd,
        fx,
        fy,
        fz,
        fpx,
        fpy,
        fpz,
        p,
    )


@inline_kernel
def accelerations_loaded_trig(
    sx: float,
    cx: float,
    sy: float,
    cy: float,
    xd: float,
    yd: float,
    zd: float,
    gxd: float,
    gyd: float,
    fx: float,
    fy: float,
    fz: float,
    fpx: float,
    fpy: float,
    fpz: float,
    p: Record,
) -> Acc5:
    """The one implementation of the model's accelerations: ``accelerations_loaded`` given the sines and
    cosines of the swing angles. With ``fp = 0`` every term it adds is an exact zero, so the unloaded model
    gets the same bits as if the terms were not there."""
    m_p, l, g = p[P_M_P], p[P_L], p[P_G]
    mt = p[P_M_Q] + m_p
    # w = dJ/dt gamma_dot: the centripetal part of the payload acceleration per unit cable length.
    gxd2, gyd2, gxy2 = gxd * gxd, gyd * gyd, 2.0 * gxd * gyd
    wx = -sx * cy * (gxd2 + gyd2) - cx * sy * gxy2
    wy = -sy * gyd2
    wz = cx * cy * (gxd2 + gyd2) - sx * sy * gxy2
    mpl = m_p * l
    # Right-hand side of the translational equations: forces, drag, weight, payload centripetal reaction.
    r1x = fx + fpx - p[P_C_X] * xd - mpl * wx
    r1y = fy + fpy - p[P_C_Y] * yd - mpl * wy
    r1z = fz + fpz - p[P_C_Z] * zd - mt * g - mpl * wz
    # Cable-direction Jacobian columns J0 = du/dgx, J1 = du/dgy.
    j0x, j0z = cx * cy, sx * cy
    j1x, j1y, j1z = -sx * sy, cy, cx * sy
    lwz_g = l * wz + g
    r2x = -mpl * (j0x * l * wx + j0z * lwz_g) - p[P_C_GX] * gxd + l * (j0x * fpx + j0z * fpz)
    r2y = -mpl * (j1x * l * wx + j1y * l * wy + j1z * lwz_g) - p[P_C_GY] * gyd
    r2y += l * (j1x * fpx + j1y * fpy + j1z * fpz)
    # Reciprocals of the plant constants: multiplications keep the divisions off the critical path of RK4.
    inv_mt = 1.0 / mt
    k = mpl * inv_mt
    inv_denom = 1.0 / (m_p * l * l * (p[P_M_Q] * inv_mt))
    ggy = (r2y - k * (j1x * r1x + j1y * r1y + j1z * r1z)) * inv_denom
    ggx = (r2x - k * (j0x * r1x + j0z * r1z)) * inv_denom / (cy * cy)
    ax = (r1x - mpl * (j0x * ggx + j1x * ggy)) * inv_mt
    ay = (r1y - mpl * (j1y * ggy)) * inv_mt
    az = (r1z - mpl * (j0z * ggx + j1z * ggy)) * inv_mt
    return (ax, ay, az, ggx, ggy)


@inline_kernel
def rigid_tension(
    sx: float,
    cx: float,
    sy: float,
    cy: float,
    gxd: float,
    gyd: float,
    ax: float,
    ay: float,
    az: float,
    p: Record,
) -> float:
    """Tension (N) of the rigid cable, from the payload's radial balance ``m_p a_p = m_p g_vec - T u``, given
    the sines and cosines of the swing angles (``sx = sin(gamma_x)``...), their rates (rad/s) and the
    quadrotor's acceleration ``a`` (m/s^2, world): with ``u . a_p = u . a - |du/dt|^2 l`` (``u`` the cable
    direction, quadrotor to payload). Negative when a real cable would go slack."""
    ux, uy, uz = sx * cy, sy, -cx * cy
    m_p = p[P_M_P]
    spin2 = cy * cy * gxd * gxd + gyd * gyd
    return -m_p * p[P_G] * uz - m_p * (ux * ax + uy * ay + uz * az) + m_p * p[P_L] * spin2
