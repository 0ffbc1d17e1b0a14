"""Whether the rigid plant's RK4 step (half of a station tick) gets faster by flying flights side by side.

Prints, in ns per simulated step of one flight, all in one process (the ratios are against the first):

- one flight's step as the engine flies it (``core.kernels.integrate.rk4_step_from`` after its first
  stage), a PD force each step;
- two independent flights' steps in the same loop iteration (instruction-level parallelism: one flight's
  chain of dependent operations filling the other's latency);
- ``L`` flights a tick in one loop over lanes (8, 16, 64), the trig branch-free (the Taylor step only, no
  maths-library fallback), in two layouts: from one ``(10, L)`` array into another and back, and in place in
  one flat buffer at offsets the compiler sees. What the loop vectoriser makes of each without fastmath.

All compile as the kernels do, with ``error_model="numpy"``. Stop 32 measured the two-array layout with
numba's default (``python``) error model. Two in one loop gave 0.97-1.02x, and so did the lanes, and it
concluded that the step does not vectorise. It does; two things stopped it. The Python error model checks
every division for zero, a branch the vectoriser gives up on. And two arrays with run-time strides need
overlap checks beyond LLVM's limit. Stop 33, same machine (the 2-core AMD EPYC with AVX-512), load 1.3:
- one flight: 64.5-66.7 ns; two in one loop iteration: 1.06-1.11x;
- two 2-D arrays: 0.99-1.08x;
- one flat buffer: 7.7-8.0 ns a flight-step, 8.3-8.7x.
``core.kernels.lockstep`` flies the station batch with the flat buffer.
Usage: .venv/bin/python benchmarks/rk4_throughput.py   (the machine is shared: the load is printed)
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable

import numba
import numpy as np

from core.kernels.integrate import rk4_step_from, state_accelerations, swing_trig
from core.kernels.layout import plant_record
from core.kernels.model import _COS2, _COS4, _SIN3, _SIN5, accelerations_trig
from core.kernels.trig import S1, S2, S3, S4, S5, S6, cos_poly
from core.scenarios import case

State10 = tuple[float, float, float, float, float, float, float, float, float, float]


@numba.njit(inline="always")
def _shifted(s: float, c: float, d: float) -> tuple[float, float]:
    """``core.kernels.model.shifted`` without its fallback for large steps (branch-free)."""
    z = d * d
    sd = d + d * z * (_SIN3 + z * _SIN5)
    cd = 1.0 + z * (_COS2 + z * _COS4)
    return s * cd + c * sd, c * cd - s * sd


@numba.njit(inline="always")
def _sin(x: float) -> float:
    """``core.kernels.trig.sin_poly`` without its branch for tiny angles."""
    z = x * x
    w = z * z
    r = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6)
    return x + z * x * (S1 + z * r)


@numba.njit(inline="always")
def _force(x: State10) -> tuple[float, float, float]:
    return (-0.1 * x[0] - 0.2 * x[5], -0.1 * x[1] - 0.2 * x[6], 12.0 - 0.5 * x[7])


@numba.njit(inline="always")
def _lane_step(x: State10, f: tuple[float, float, float], p: tuple[float, ...], dt: float) -> State10:
    """``rk4_step_from`` with the branch-free trig above (the same arithmetic inside its range)."""
    h2, h6 = 0.5 * dt, dt / 6.0
    x0, x1, x2, x3, x4, v0, v1, v2, v3, v4 = x
    s3, c3, s4, c4 = _sin(x3), cos_poly(x3), _sin(x4), cos_poly(x4)
    a1 = accelerations_trig(s3, c3, s4, c4, v0, v1, v2, v3, v4, f[0], f[1], f[2], p)
    hh, dh = h2 * h2, dt * h2
    b0, b1, b2, b3, b4 = v0 + h2 * a1[0], v1 + h2 * a1[1], v2 + h2 * a1[2], v3 + h2 * a1[3], v4 + h2 * a1[4]
    sx, cx = _shifted(s3, c3, h2 * v3)
    sy, cy = _shifted(s4, c4, h2 * v4)
    a2 = accelerations_trig(sx, cx, sy, cy, b0, b1, b2, b3, b4, f[0], f[1], f[2], p)
    c0, c1, c2, c3_, c4_ = v0 + h2 * a2[0], v1 + h2 * a2[1], v2 + h2 * a2[2], v3 + h2 * a2[3], v4 + h2 * a2[4]
    sx, cx = _shifted(s3, c3, h2 * v3 + hh * a1[3])
    sy, cy = _shifted(s4, c4, h2 * v4 + hh * a1[4])
    a3 = accelerations_trig(sx, cx, sy, cy, c0, c1, c2, c3_, c4_, f[0], f[1], f[2], p)
    d0, d1, d2, d3, d4 = v0 + dt * a3[0], v1 + dt * a3[1], v2 + dt * a3[2], v3 + dt * a3[3], v4 + dt * a3[4]
    sx, cx = _shifted(s3, c3, dt * v3 + dh * a2[3])
    sy, cy = _shifted(s4, c4, dt * v4 + dh * a2[4])
    a4 = accelerations_trig(sx, cx, sy, cy, d0, d1, d2, d3, d4, f[0], f[1], f[2], p)
    return (
        x0 + h6 * (v0 + 2.0 * (b0 + c0) + d0),
        x1 + h6 * (v1 + 2.0 * (b1 + c1) + d1),
        x2 + h6 * (v2 + 2.0 * (b2 + c2) + d2),
        x3 + h6 * (v3 + 2.0 * (b3 + c3_) + d3),
        x4 + h6 * (v4 + 2.0 * (b4 + c4_) + d4),
        v0 + h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0]),
        v1 + h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1]),
        v2 + h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2]),
        v3 + h6 * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3]),
        v4 + h6 * (a1[4] + 2.0 * (a2[4] + a3[4]) + a4[4]),
    )


@numba.njit(error_model="numpy")
def one(x: State10, p: tuple[float, ...], n: int, dt: float) -> State10:
    for _ in range(n):
        f = _force(x)
        trig = swing_trig(x)
        x = rk4_step_from(x, trig, state_accelerations(x, trig, f, p), f, f, f, p, dt)
    return x


@numba.njit(error_model="numpy")
def two(x: State10, y: State10, p: tuple[float, ...], n: int, dt: float) -> tuple[State10, State10]:
    for _ in range(n):
        f, g = _force(x), _force(y)
        tx, ty = swing_trig(x), swing_trig(y)
        ax, ay = state_accelerations(x, tx, f, p), state_accelerations(y, ty, g, p)
        x = rk4_step_from(x, tx, ax, f, f, f, p, dt)
        y = rk4_step_from(y, ty, ay, g, g, g, p, dt)
    return x, y


def lanes_of(width: int, flat: bool) -> Callable[..., np.ndarray]:
    """``n`` steps of ``width`` flights a tick: ``flat``, in place in one flat buffer (row ``j`` of lane ``k``
    at ``j * width + k``, offsets the compiler sees); else from one ``(10, width)`` array into another and
    back, as stop 32 had it (two arrays and run-time strides: the vectoriser would need overlap checks)."""

    @numba.njit(error_model="numpy")
    def in_place(a: np.ndarray, p: tuple[float, ...], n: int, dt: float) -> np.ndarray:
        for _ in range(n):
            for k in range(width):
                x = (
                    a[0 * width + k], a[1 * width + k], a[2 * width + k], a[3 * width + k], a[4 * width + k],
                    a[5 * width + k], a[6 * width + k], a[7 * width + k], a[8 * width + k], a[9 * width + k],
                )  # fmt: skip
                y = _lane_step(x, _force(x), p, dt)
                for j in range(10):
                    a[j * width + k] = y[j]
        return a

    @numba.njit(error_model="numpy")
    def two_arrays(a: np.ndarray, p: tuple[float, ...], n: int, dt: float) -> np.ndarray:
        a2 = a.reshape((10, width)).copy()
        b2 = a2.copy()
        for _ in range(n):
            for k in range(a2.shape[1]):
                x = (
                    a2[0, k],
                    a2[1, k],
                    a2[2, k],
                    a2[3, k],
                    a2[4, k],
                    a2[5, k],
                    a2[6, k],
                    a2[7, k],
                    a2[8, k],
                    a2[9, k],
                )
                y = _lane_step(x, _force(x), p, dt)
                for j in range(10):
                    b2[j, k] = y[j]
            a2, b2 = b2, a2
        return a2.ravel()

    return in_place if flat else two_arrays


def best(fn: Callable[[], object], repeat: int = 3) -> float:
    out = 1e9
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - start)
    return out


def main() -> None:
    p = tuple(float(v) for v in plant_record(case(1).plant))
    x0: State10 = (0.1, 0.2, -1.6, 0.05, -0.02, 0.3, -0.1, 0.02, 0.2, 0.1)
    y0: State10 = (0.0, 0.1, -1.5, -0.04, 0.03, 0.1, 0.2, -0.02, -0.1, 0.2)
    n, dt = 1_000_000, 1e-3
    one(x0, p, 10, dt), two(x0, y0, p, 10, dt)
    column = np.array(x0)[:, None]
    same = all(
        np.array_equal(lanes_of(1, flat)(column.ravel().copy(), p, 1000, dt), np.array(one(x0, p, 1000, dt)))
        for flat in (True, False)
    )
    print(f"start: load {os.getloadavg()[0]:.2f}; the lanes' branch-free step equals the engine's: {same}")
    single = best(lambda: one(x0, p, n, dt)) / n
    print(f"one flight's RK4 step:                  {single * 1e9:6.1f} ns")
    pair = best(lambda: two(x0, y0, p, n, dt)) / (2 * n)
    print(
        f"two flights in one loop iteration:      {pair * 1e9:6.1f} ns a flight-step   {single / pair:.2f}x"
    )
    rng = np.random.default_rng(0)
    for flat in (False, True):
        for width in (8, 16, 64):
            a = (column + 1e-3 * rng.standard_normal((10, width))).ravel()
            step = lanes_of(width, flat)
            step(a.copy(), p, 10, dt)
            m = n // width
            t = best(lambda a=a, m=m, step=step: step(a.copy(), p, m, dt)) / (m * width)
            how = "one flat buffer" if flat else "two 2-D arrays "
            print(f"{width:3d} flights a loop, {how}:   {t * 1e9:6.1f} ns a flight-step   {single / t:.2f}x")
    print(f"end: load {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
