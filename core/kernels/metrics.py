"""The metrics of docs/interfaces.md 3.2 in one pass over the ticks, compiled (no trajectory stored).

Per axis: ``T_a``, and ``sigma_d`` (ddof 0), ``M_r``, ``mean`` over ``t >= t_s``, plus the same three over
the last ``TAIL_SECONDS``. ``t_s`` is only known at the end (the tick after the last one outside the band),
so the window statistics restart at every tick outside the band: what is left at the end is the window.
Statistics by Welford's update. Only ticks with ``t >= t0`` are added. Swing angles in degrees.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.jit import inline_kernel, kernel, tick_kernel
from core.kernels.layout import (
    N_AXES,
    R_M_R,
    R_MEAN,
    R_SIGMA_D,
    R_T_A,
    R_TAIL_M_R,
    R_TAIL_MEAN,
    R_TAIL_SIGMA_D,
)
from core.metrics import SETTLE_MARGIN

# Accumulator columns (one row per axis).
(
    A_EVER_OUT,  # 1.0 once a tick was outside the band
    A_N,  # ticks in the window since the last one outside the band
    A_MEAN,
    A_M2,  # sum of squared deviations from the mean (Welford)
    A_MAX,  # largest |dev| in the window
    A_T_S,  # time of the window's first tick, s
    A_TAIL_N,
    A_TAIL_MEAN,
    A_TAIL_M2,
    A_TAIL_MAX,
) = range(10)
N_ACCUMULATORS = 10


@kernel
def new_accumulators() -> np.ndarray:
    """Zeroed accumulators for the five axes."""
    return np.zeros((N_AXES, N_ACCUMULATORS))


@inline_kernel
def add_tick(
    acc: np.ndarray, axis: int, t: float, signal: float, dev: float, band: float, in_tail: bool
) -> None:
    """Add one tick (``t`` s, ``t >= t0``) of ``axis``: its ``signal`` and deviation ``dev`` from target."""
    # Index the 2-D array directly: a row view per call would cost two atomic reference counts.
    mag = abs(dev)
    if mag > band:
        acc[axis, A_EVER_OUT] = 1.0
        acc[axis, A_N] = 0.0
        acc[axis, A_MEAN] = 0.0
        acc[axis, A_M2] = 0.0
        acc[axis, A_MAX] = 0.0
    else:
        if acc[axis, A_N] == 0.0:
            acc[axis, A_T_S] = t
        _welford(acc, axis, A_N, A_MEAN, A_M2, A_MAX, signal, mag)
    if in_tail:
        _welford(acc, axis, A_TAIL_N, A_TAIL_MEAN, A_TAIL_M2, A_TAIL_MAX, signal, mag)


@tick_kernel
def add_axes(
    acc: np.ndarray,
    t: float,
    q: tuple[float, float, float, float, float],
    target: tuple[float, float, float],
    bands: np.ndarray,
    in_tail: bool,
    deg: float,
) -> None:
    """Add one tick (``t`` s, ``t >= t0``) of the five axes: the position ``q[:3]`` (m) against ``target`` (m),
    the swing angles ``q[3:]`` (rad) as degrees (``deg``: degrees per rad). One call a tick, and no counted
    references (``core.kernels.jit.tick_kernel``)."""
    for axis in range(3):
        add_tick(acc, axis, t, q[axis], q[axis] - target[axis], bands[axis], in_tail)
    for axis in range(3, 5):
        d = q[axis] * deg
        add_tick(acc, axis, t, d, d, bands[axis], in_tail)


@tick_kernel
def add_rows(
    acc: np.ndarray,
    t: np.ndarray,
    columns: np.ndarray,
    bands: np.ndarray,
    t0: float,
    tail_start: float,
    deg: float,
) -> None:
    """Add the rows of a log's chunk with ``t >= t0`` (s): ``columns`` one row per axis signal and target,
    ``x, y, z`` (m), ``gamma_x, gamma_y`` (rad), ``x_d, y_d, z_d`` (m), one column per tick at ``t``; the
    tail from ``tail_start`` (s)."""
    for i in range(t.shape[0]):
        ti = t[i]
        if ti >= t0:
            q = (columns[0, i], columns[1, i], columns[2, i], columns[3, i], columns[4, i])
            target = (columns[5, i], columns[6, i], columns[7, i])
            add_axes(acc, ti, q, target, bands, ti >= tail_start, deg)


@inline_kernel
def _welford(
    acc: np.ndarray,
    axis: int,
    n_col: int,
    mean_col: int,
    m2_col: int,
    max_col: int,
    signal: float,
    mag: float,
) -> None:
    """Welford's update of one window's count, mean, sum of squared deviations and largest ``|dev|``."""
    n = acc[axis, n_col] + 1.0
    mean = acc[axis, mean_col]
    d = signal - mean
    mean += d / n
    acc[axis, mean_col] = mean
    acc[axis, m2_col] += d * (signal - mean)
    acc[axis, n_col] = n
    acc[axis, max_col] = max(acc[axis, max_col], mag)


@kernel
def finish(acc: np.ndarray, t0: float, t_end: float, out: np.ndarray) -> None:
    """Write ``T_a`` (s), the window and the tail statistics of every axis into the summary record ``out``
    (NaN where not settled; ``t_end`` the time of the last tick, s)."""
    nan = math.nan
    for axis in range(N_AXES):
        a = acc[axis]
        settled = a[A_N] > 0.0 and t_end - a[A_T_S] >= SETTLE_MARGIN
        if settled:
            out[R_T_A + axis] = a[A_T_S] - t0 if a[A_EVER_OUT] > 0.0 else 0.0
            out[R_SIGMA_D + axis] = math.sqrt(a[A_M2] / a[A_N])
            out[R_M_R + axis] = a[A_MAX]
            out[R_MEAN + axis] = a[A_MEAN]
        else:
            out[R_T_A + axis] = nan
            out[R_SIGMA_D + axis] = nan
            out[R_M_R + axis] = nan
            out[R_MEAN + axis] = nan
        if a[A_TAIL_N] > 0.0:
            out[R_TAIL_SIGMA_D + axis] = math.sqrt(a[A_TAIL_M2] / a[A_TAIL_N])
            out[R_TAIL_M_R + axis] = a[A_TAIL_MAX]
            out[R_TAIL_MEAN + axis] = a[A_TAIL_MEAN]
        else:
            out[R_TAIL_SIGMA_D + axis] = nan
            out[R_TAIL_M_R + axis] = nan
            out[R_TAIL_MEAN + axis] = nan
