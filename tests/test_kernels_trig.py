"""The inlined sine and cosine of the per-tick path (``core.kernels.trig``) against the maths library."""

from __future__ import annotations

import math

import numpy as np

from core.kernels.trig import POLY_MAX, fast_sin, fast_sincos


def _ulps(ours: float, ref: float) -> float:
    return abs(ours - ref) / math.ulp(ref) if ref != 0.0 else abs(ours)


def test_within_one_ulp_of_the_maths_library_inside_pi_over_4() -> None:
    rng = np.random.default_rng(3)
    xs = np.concatenate(
        [
            rng.uniform(-POLY_MAX, POLY_MAX, 20_000),
            rng.uniform(-1e-3, 1e-3, 2_000),  # a tick's step of a swing angle
            np.array([0.0, -0.0, 1e-300, -1e-300, 5e-324, POLY_MAX, -POLY_MAX, 0.3, -0.3]),
        ]
    )
    worst_sin = worst_cos = 0.0
    exact = 0
    for x in xs.tolist():
        s, c = fast_sincos(x)
        assert fast_sin(x) == s
        worst_sin = max(worst_sin, _ulps(s, math.sin(x)))
        worst_cos = max(worst_cos, _ulps(c, math.cos(x)))
        exact += s == math.sin(x) and c == math.cos(x)
    assert worst_sin <= 1.0 and worst_cos <= 1.0, (worst_sin, worst_cos)
    assert exact >= 0.9 * xs.size  # musl's polynomials mostly round as glibc does
    assert math.copysign(1.0, fast_sin(-0.0)) == -1.0


def test_beyond_pi_over_4_and_for_non_finite_angles_it_is_the_maths_library() -> None:
    for x in (0.7853981633974484, -0.8, 1.5, 3.0, -100.0, 1e6):
        assert fast_sincos(x) == (math.sin(x), math.cos(x))
        assert fast_sin(x) == math.sin(x)
    for x in (math.nan, math.inf, -math.inf):
        s, c = fast_sincos(x)
        assert math.isnan(s) and math.isnan(c) and math.isnan(fast_sin(x))
