"""Sine and cosine inlined into the per-tick path: the polynomial kernels of musl's ``__sin``/``__cos``.

A call to the maths library in the middle of a tick costs its own tens of nanoseconds and, worse, makes
the compiler save every live floating-point register around it (none survive a call in the x86-64 ABI);
a tick takes seven (four for the swing angles, three in the law's saturation). Inside ``|x| <= pi/4``,
where swing angles and the law's arguments live, musl's minimax polynomials (error below 1 ulp, from
FreeBSD's msun) need a dozen multiply-adds and no call; beyond it the maths library is called (the cold
path). Angles in rad.
"""

from __future__ import annotations

import math

from core.kernels.jit import inline_kernel

#: Largest ``|x|`` (rad) the polynomials take; beyond it, ``math.sin``/``math.cos``.
POLY_MAX = 0.7853981633974483  # pi/4

# musl src/math/__sin.c and __cos.c (from FreeBSD msun): |sin(x)/x - poly| < 2^-58 on [-pi/4, pi/4].
S1 = -1.66666666666666324348e-01
S2 = 8.33333333332248946124e-03
S3 = -1.98412698298579493134e-04
S4 = 2.75573137070700676789e-06
S5 = -2.50507602534068634195e-08
S6 = 1.58969099521155010221e-10
C1 = 4.16666666666666019037e-02
C2 = -1.38888888888741095749e-03
C3 = 2.48015872894767294178e-05
C4 = -2.75573143513906633035e-07
C5 = 2.08757232129817482790e-09
C6 = -1.13596475577881948265e-11


@inline_kernel
def sin_poly(x: float) -> float:
    """``sin(x)`` for ``|x| <= pi/4`` (musl ``__sin`` with no tail); ``x`` itself below 2^-26, as musl."""
    if abs(x) < 1.4901161193847656e-08:  # sin x = x to the last bit; keeps the sign of -0.0
        return x
    z = x * x
    w = z * z
    r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6)
    return x + z * x * (S1 + z * r)


@inline_kernel
def cos_poly(x: float) -> float:
    """``cos(x)`` for ``|x| <= pi/4`` (musl ``__cos`` with no tail)."""
    z = x * x
    w = z * z
    r = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + z * r)


@inline_kernel
def fast_sin(x: float) -> float:
    """``sin(x)``: the polynomial inside ``|x| <= pi/4``, the maths library beyond (and for NaN, inf)."""
    if abs(x) <= POLY_MAX:
        return sin_poly(x)
    return math.sin(x)


@inline_kernel
def fast_sincos(x: float) -> tuple[float, float]:
    """``(sin(x), cos(x))``: the polynomials inside ``|x| <= pi/4``, the maths library beyond."""
    if abs(x) <= POLY_MAX:
        return sin_poly(x), cos_poly(x)
    return math.sin(x), math.cos(x)
