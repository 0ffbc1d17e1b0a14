"""The 5-DOF model's accelerations (paper eq 1, corrected as in docs/paper-notes.md section 1), compiled.

The one implementation: ``core.model.accelerations`` and every plant and the engine call this kernel.
"""

from __future__ import annotations

from core.kernels.jit import inline_kernel, kernel
from core.kernels.layout import P_C_GX, P_C_GY, P_C_X, P_C_Y, P_C_Z, P_G, P_L, P_M_P, P_M_Q, Record
from core.kernels.trig import fast_sincos

Acc5 = tuple[float, float, float, float, float]


#: Largest angle step (rad) that ``shifted`` takes by the angle-addition formula; beyond it, ``fast_sincos``.
SHIFT_SERIES_MAX = 0.005
# Taylor coefficients of sin(d) / d - 1 and cos(d) - 1 in z = d^2. Inside |d| <= 0.005 the first terms left
# out, d^7 / 7! and d^6 / 6!, are below 3e-18 of sin(d) and 2.2e-17 (a tenth of an ulp) of cos(d).
_SIN3, _SIN5 = -1.0 / 6.0, 1.0 / 120.0
_COS2, _COS4 = -0.5, 1.0 / 24.0


@inline_kernel
def shifted(s: float, c: float, a: float, d: float) -> tuple[float, float]:
    """``(sin(a + d), cos(a + d))`` given ``s = sin(a)``, ``c = cos(a)`` (angles in rad).

    An RK4 stage moves a swing angle by ``d = h * rate``: a milliradian at 1 kHz, and 5 mrad at a swing rate
    of 5 rad/s. The angle-addition formula with short Taylor polynomials of the small step costs a few
    multiply-adds where a call to the maths library costs tens of nanoseconds, and it sits on the chain of
    dependent operations that sets the speed of RK4: short polynomials keep that chain short. Larger steps
    take ``fast_sincos`` of the sum. The coefficients are constants: a division by a constant that is not a
    power of two stays a division without fastmath.
    """
    if abs(d) > SHIFT_SERIES_MAX:
        return fast_sincos(a + d)
    return shifted_series(s, c, d)


@inline_kernel
def shifted_series(s: float, c: float, d: float) -> tuple[float, float]:
    """``shifted`` for a step ``|d| <= SHIFT_SERIES_MAX`` (rad): the angle-addition formula alone, no branch
    and no call (``core.kernels.lockstep`` flies it on several flights at once)."""
    z = d * d
    sd = d + d * z * (_SIN3 + z * _SIN5)
    cd = 1.0 + z * (_COS2 + z * _COS4)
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
    return accelerations_loaded_trig(
        sx, cx, sy, cy, xd, yd, zd, gxd, gyd, fx, fy, fz, 0.0, 0.0, 0.0, p, False
    )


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
    loaded: bool = True,
) -> Acc5:
    """The one implementation of the model's accelerations: ``accelerations_loaded`` given the sines and
    cosines of the swing angles. With ``fp = 0`` every term it adds is an exact zero, so the unloaded model
    gets the same bits as if the terms were not there (up to the sign of a zero); ``loaded`` False (a
    constant of the caller: ``accelerations_trig``) leaves them out, some fifty operations an RK4 step."""
    m_p, l, g = p[P_M_P], p[P_L], p[P_G]
    mt = p[P_M_Q] + m_p
    inv_mt = 1.0 / mt
    mpl = m_p * l
    k = mpl * inv_mt
    # 1 / (m_p l^2 m_q / m_t): the reduced inertia of the swing rows; k_red = k / that inertia.
    inv_red = 1.0 / (mpl * l * (p[P_M_Q] * inv_mt))
    k_red = k * inv_red
    # Cable-direction Jacobian columns J0 = du/dgx, J1 = du/dgy (u = (sx cy, sy, -cx cy)).
    j0x, j0z = cx * cy, sx * cy
    j1x, j1y, j1z = -sx * sy, cy, cx * sy
    # Forces on the translational rows without the weight and without the payload's centripetal reaction;
    # the commanded force added last, since it arrives last (the control law runs just before).
    if loaded:
        fqx = (fpx - p[P_C_X] * xd) + fx
        fqy = (fpy - p[P_C_Y] * yd) + fy
        fqz = (fpz - p[P_C_Z] * zd) + fz
    else:  # (0 - a) + b is b - a to the bit
        fqx, fqy, fqz = fx - p[P_C_X] * xd, fy - p[P_C_Y] * yd, fz - p[P_C_Z] * zd
    # w = dJ/dt gamma_dot, the centripetal part of the payload acceleration per unit cable length, and its
    # projections on J0, J1, which reduce (sx^2 + cx^2 = 1) to J0.w = -2 sy cy gxd gyd, J1.w = sy cy gxd^2.
    gxd2, gyd2, gxy2 = gxd * gxd, gyd * gyd, 2.0 * gxd * gyd
    spin = gxd2 + gyd2
    wx = -sx * cy * spin - cx * sy * gxy2
    wy = -sy * gyd2
    wz = cx * cy * spin - sx * sy * gxy2
    sycy = sy * cy
    # The swing rows after eliminating the quadrotor's acceleration: the weight cancels (the quadrotor and
    # the payload fall together). The terms known early are summed first, the commanded force's last: the
    # sum sits on the chain of dependent operations that sets the speed of RK4.
    if loaded:
        own_x = sycy * gxy2 + (l * (j0x * fpx + j0z * fpz) - p[P_C_GX] * gxd) * inv_red
        own_y = (l * (j1x * fpx + j1y * fpy + j1z * fpz) - p[P_C_GY] * gyd) * inv_red - sycy * gxd2
    else:  # +-0 - a is -a
        own_x = sycy * gxy2 + (-(p[P_C_GX] * gxd)) * inv_red
        own_y = (-(p[P_C_GY] * gyd)) * inv_red - sycy * gxd2
    ggx = (own_x - k_red * (j0x * fqx + j0z * fqz)) * (1.0 / (cy * cy))
    ggy = own_y - k_red * (j1x * fqx + j1y * fqy + j1z * fqz)
    # The quadrotor: the forces less the payload's reaction m_p l (J ddgamma + w).
    ax = (fqx * inv_mt - k * wx) - k * (j0x * ggx + j1x * ggy)
    ay = (fqy * inv_mt - k * wy) - k * (j1y * ggy)
    az = ((fqz - mt * g) * inv_mt - k * wz) - k * (j0z * ggx + j1z * ggy)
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
