"""Wind as compiled kernels: a mean wind, Dryden turbulence (MIL-F-8785C low-altitude form) and 1-cosine gusts.

A flight's wind is one flat float64 record (indices ``W_*``, built by ``core.wind.wind_record``) and a seed.
``wind_series`` turns them into the wind velocity sampled every ``dt`` s (m/s, world frame, z up) for the
whole flight, drawing one Gaussian triple per sample (100 Hz), never per RK4 stage; ``wind_at`` reads it back
by linear interpolation at any time. The same record and seed give the same series, bit for bit.

Turbulence is the sum of three shaping filters driven by unit white noise, discretised exactly (the
zero-order-hold transition matrix and the integrated noise covariance, computed once in ``core.wind``):

- ``u`` (along the mean horizontal wind, world x when there is none): first order,
  ``R_u(tau) = sigma_u^2 exp(-V |tau| / L_u)``;
- ``v`` (horizontal, to the left of ``u``) and ``w`` (world z): second order,
  ``R(tau) = sigma^2 (1 - V |tau| / (2 L)) exp(-V |tau| / L)``.

Each filter starts from its stationary distribution, so the series is stationary from ``t = 0``.
A gust ``(T, D, v)`` adds ``v / 2 (1 - cos(2 pi (t - T) / D))`` for ``T <= t <= T + D``: a full 1-cosine
pulse that peaks at ``v`` (m/s, world) at ``T + D / 2`` and is gone at ``T + D``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from core.kernels.jit import kernel

# Mean wind (m/s, world) and the unit vector of the turbulence's u axis in the horizontal plane.
W_MEAN_X, W_MEAN_Y, W_MEAN_Z, W_U_COS, W_U_SIN = range(5)
# u filter: x+ = a x + b n, stationary standard deviation s (m/s).
W_U_A, W_U_B, W_U_S = range(5, 8)
#: Offset of the v and w second-order filters: Ad (2x2 row-major), the lower Cholesky factors of the step
#: noise covariance Qd (l11, l21, l22) and of the stationary covariance P (l11, l21, l22), output row C (2).
W_V, W_W = 8, 20
SO_AD, SO_QD, SO_P, SO_C = 0, 4, 7, 10
N_SECOND_ORDER = 12
#: Gusts: their count, then up to ``MAX_GUSTS`` of (start s, duration s, peak vx, vy, vz m/s).
W_N_GUSTS = 32
W_GUSTS = 33
GUST_FIELDS = 5
MAX_GUSTS = 8
N_WIND = W_GUSTS + GUST_FIELDS * MAX_GUSTS

Array = NDArray[np.float64]


@kernel
def _second_order_start(rec: Array, o: int) -> tuple[float, float]:
    """A draw of a second-order filter's state from its stationary distribution ``N(0, P)``."""
    n1, n2 = np.random.standard_normal(), np.random.standard_normal()
    x1 = rec[o + SO_P] * n1
    x2 = rec[o + SO_P + 1] * n1 + rec[o + SO_P + 2] * n2
    return x1, x2


@kernel
def _second_order_step(rec: Array, o: int, x1: float, x2: float) -> tuple[float, float]:
    """One exact discrete step ``x+ = Ad x + Lq n`` of a second-order filter."""
    n1, n2 = np.random.standard_normal(), np.random.standard_normal()
    y1 = rec[o + SO_AD] * x1 + rec[o + SO_AD + 1] * x2 + rec[o + SO_QD] * n1
    y2 = rec[o + SO_AD + 2] * x1 + rec[o + SO_AD + 3] * x2 + rec[o + SO_QD + 1] * n1 + rec[o + SO_QD + 2] * n2
    return y1, y2


@kernel
def gust_velocity(rec: Array, t: float) -> tuple[float, float, float]:
    """The sum of the record's 1-cosine gusts at time ``t`` s (m/s, world frame)."""
    gx = gy = gz = 0.0
    for i in range(int(rec[W_N_GUSTS])):
        o = W_GUSTS + GUST_FIELDS * i
        t0, d = rec[o], rec[o + 1]
        if t0 <= t <= t0 + d and d > 0.0:
            shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * (t - t0) / d))
            gx += shape * rec[o + 2]
            gy += shape * rec[o + 3]
            gz += shape * rec[o + 4]
    return gx, gy, gz


@kernel
def turbulence_series(rec: Array, seed: int, n: int) -> Array:
    """``n`` samples of the turbulence alone in the filters' own axes ``(u, v, w)``, m/s, shape ``(n, 3)``.

    Seeds numba's generator of the calling thread with ``seed``; the draws follow in a fixed order, so a
    flight gets the same series whichever thread of a batch flies it.
    """
    np.random.seed(seed)
    out = np.empty((n, 3))
    a, b = rec[W_U_A], rec[W_U_B]
    xu = rec[W_U_S] * np.random.standard_normal()
    v1, v2 = _second_order_start(rec, W_V)
    w1, w2 = _second_order_start(rec, W_W)
    cv1, cv2 = rec[W_V + SO_C], rec[W_V + SO_C + 1]
    cw1, cw2 = rec[W_W + SO_C], rec[W_W + SO_C + 1]
    for k in range(n):
        out[k, 0] = xu
        out[k, 1] = cv1 * v1 + cv2 * v2
        out[k, 2] = cw1 * w1 + cw2 * w2
        xu = a * xu + b * np.random.standard_normal()
        v1, v2 = _second_order_step(rec, W_V, v1, v2)
        w1, w2 = _second_order_step(rec, W_W, w1, w2)
    return out


@kernel
def wind_series(rec: Array, seed: int, n: int, dt: float) -> Array:
    """The wind velocity at ``t = k dt`` s for ``k < n``: mean + turbulence + gusts, m/s, world, ``(n, 3)``."""
    turb = turbulence_series(rec, seed, n)
    c, s = rec[W_U_COS], rec[W_U_SIN]
    out = np.empty((n, 3))
    for k in range(n):
        gx, gy, gz = gust_velocity(rec, k * dt)
        tu, tv = turb[k, 0], turb[k, 1]
        out[k, 0] = rec[W_MEAN_X] + c * tu - s * tv + gx
        out[k, 1] = rec[W_MEAN_Y] + s * tu + c * tv + gy
        out[k, 2] = rec[W_MEAN_Z] + turb[k, 2] + gz
    return out


@kernel
def wind_at(series: Array, dt: float, t: float) -> tuple[float, float, float]:
    """The wind at ``t`` s from ``series`` (sampled every ``dt`` s): linear interpolation, held at the ends."""
    n = series.shape[0]
    pos = t / dt
    if pos <= 0.0:
        return series[0, 0], series[0, 1], series[0, 2]
    k = int(pos)
    if k >= n - 1:
        return series[n - 1, 0], series[n - 1, 1], series[n - 1, 2]
    f = pos - k
    g = 1.0 - f
    return (
        g * series[k, 0] + f * series[k + 1, 0],
        g * series[k, 1] + f * series[k + 1, 1],
        g * series[k, 2] + f * series[k + 1, 2],
    )
