"""One recorded tick, written: the per-tick record writer of both compiled flight loops.

``core.kernels.flight.fly`` and ``core.kernels.station_flight.fly_supervised`` write their
record rows (``core.kernels.layout.C_*``) through ``write_row``, so a row holds the same columns in the same
units whichever loop flew it. Every column is written, so a record buffer can be reused from chunk to chunk.
"""

from __future__ import annotations

import numpy as np

from core.kernels.jit import tick_kernel
from core.kernels.layout import (
    C_AT_LIMIT,
    C_DQ,
    C_EST,
    C_FORCE,
    C_LEG,
    C_MODE,
    C_Q,
    C_SLACK,
    C_T,
    C_TARGET,
    C_TENSION,
    C_TILT,
    C_TRUE,
)

Vec3 = tuple[float, float, float]
Vec4 = tuple[float, float, float, float]
Vec5 = tuple[float, float, float, float, float]


@tick_kernel
def write_row(
    record: np.ndarray,
    r: int,
    t: float,
    q: Vec5,
    dq: Vec5,
    target: Vec3,
    force: Vec3,
    est: Vec4,
    tilt: float,
    at_limit: bool,
    tension: float,
    slack: bool,
    mode: float,
    leg: int,
    truth: tuple[float, ...],
) -> None:
    """Row ``r`` of ``record``: flight time ``t`` (s); the state the controller used (``q``: m, m, m, rad,
    rad; ``dq``: m/s, rad/s); the target (m) and the force applied (N), world frame; the estimates in force
    (kg, N s/m x3; NaN for the LQR); the commanded tilt (rad); whether a limit acted; the cable's tension (N)
    and slack; the station's ``mode`` (``core.kernels.supervision.MODE_*``; 0 for a plain flight); the
    mission's ``leg`` (0: none); the plant's true ``q, dq`` (``truth``, 10 values)."""
    # Indexed in 2-D: a row view per tick would cost two atomic reference counts.
    record[r, C_T] = t
    for j in range(5):
        record[r, C_Q + j] = q[j]
        record[r, C_DQ + j] = dq[j]
    for j in range(3):
        record[r, C_TARGET + j] = target[j]
        record[r, C_FORCE + j] = force[j]
    for j in range(4):
        record[r, C_EST + j] = est[j]
    record[r, C_TILT] = tilt
    record[r, C_AT_LIMIT] = 1.0 if at_limit else 0.0
    record[r, C_TENSION] = tension
    record[r, C_SLACK] = 1.0 if slack else 0.0
    record[r, C_MODE] = mode
    record[r, C_LEG] = leg
    for j in range(10):
        record[r, C_TRUE + j] = truth[j]
