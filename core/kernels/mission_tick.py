"""A mission in the compiled station: the mission branch of ``core.loop._supervised_step`` and the per-leg
metrics of ``core.metrics.leg_metrics``, for ``core.kernels.station_flight``.

The mission's output record (``MO_*``, one row per flight of a batch): how many ticks were recorded, whether
and when (flight time, s) the mission was done, the failsafes that acted (entries into degraded, hold or
land; those while the phase was the take-off or the lift, and those while it was the set-down, the offset or
the landing), the last phase and the legs started; then per leg (``N_LEG_OUT`` entries from
``MO_LEGS + N_LEG_OUT * k``) its ``T_a``, ``sigma_d`` and ``M_r`` of the five axes (``core.metrics.AXES``
order; positions against the leg's target in m, swing angles against zero in degrees, ``T_a`` in s from the
leg's start; NaN where not settled or never flown) and its first and last tick (flight time, s). A leg flown
in two runs (a failsafe in between) keeps the metrics of its last run.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.jit import kernel
from core.kernels.layout import N_AXES, N_GAINS, N_SUMMARY, R_M_R, R_SIGMA_D, R_T_A
from core.kernels.metrics import add_tick, finish, new_accumulators
from core.kernels.mission import (
    L_GAINS,
    LAW_LAW,
    LAW_POSITION,
    PS_FORCE_Z,
    PS_LEG,
    PS_PHASE,
    leg_at,
    payload_resting,
    phase_force,
    phase_step,
)
from core.kernels.supervision import (
    MODE_DEGRADED,
    MODE_GROUND,
    MODE_HOLD,
    MODE_IDLE,
    MODE_LAND,
    MODE_LIFT,
    MODE_TAKEOFF,
    MODE_TRACK,
)

Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]

(
    MO_ROWS,
    MO_DONE,
    MO_DONE_T,
    MO_FAILSAFES,
    MO_FAILSAFES_LIFT,
    MO_FAILSAFES_SETDOWN,
    MO_PHASE,
    MO_LEGS_STARTED,
) = range(8)
MO_LEGS = 8
LO_T_A, LO_SIGMA_D, LO_M_R = 0, N_AXES, 2 * N_AXES  # 5 entries each
LO_T_START, LO_T_END = 3 * N_AXES, 3 * N_AXES + 1
N_LEG_OUT = 3 * N_AXES + 2

# The running leg's bookkeeping (``RUN_*``), then its metric accumulators.
RUN_LEG, RUN_T0, RUN_N, RUN_T_LAST = range(4)
N_RUN = 4


def mission_out_width(n_legs: int) -> int:
    """The length of the mission's output record for ``n_legs`` legs."""
    return MO_LEGS + N_LEG_OUT * n_legs


@kernel
def mission_out_start(out: np.ndarray) -> None:
    """Nothing flown yet: every leg's metrics NaN."""
    out[:] = math.nan
    for k in range(MO_LEGS):
        out[k] = 0.0
    out[MO_DONE_T] = math.nan


@kernel
def mission_tick(
    m: np.ndarray, ps: np.ndarray, law_gains: np.ndarray, mode: float, before: float, t: float,
    q: Vec5, dq: Vec5, payload: Vec3, dt: float, ok: bool,
) -> tuple[float, bool, Vec3, bool, Vec3, int]:  # fmt: skip
    """The mission's part of a supervised tick at loop time ``t`` (s) in the failsafes' ``mode``, after a
    tick in mode ``before``: ``(mode, law, force, moved, target, leg)`` (the tick's mode; whether the law
    flies it; a phase's force, N; whether the target changed and to what, m; the leg). A leg's start copies
    its gains row into ``law_gains``."""
    law = mode in (MODE_TRACK, MODE_DEGRADED)
    raw = (0.0, 0.0, 0.0)
    if law and ok:
        resumed = before in (MODE_HOLD, MODE_LAND)
        phase, how, sp, v, leg, started, loaded = phase_step(
            m, ps, t, q, dq, payload, ps[PS_FORCE_Z], dt, resumed
        )
        if started:
            o = leg_at(leg - 1) + L_GAINS
            for j in range(N_GAINS):
                law_gains[j] = m[o + j]
        if how != LAW_LAW:  # the phase's own force: no law this tick
            law, mode = False, phase
            if how == LAW_POSITION:
                raw = phase_force(m, sp, v, loaded, q, dq)
        return mode, law, raw, True, sp, leg
    if ps[PS_PHASE] == MODE_GROUND and mode != MODE_IDLE:
        return MODE_GROUND, False, raw, False, raw, 0  # on the floor whatever the failsafes demand
    return mode, law, raw, False, raw, int(ps[PS_LEG]) if law else 0


@kernel
def exempt_swing(m: np.ndarray, q: Vec5, payload: Vec3, ok: bool) -> bool:
    """The payload rests on the floor on a slack cable: the swing limit is not judged."""
    return ok and payload_resting(m, (q[0], q[1], q[2]), payload)


@kernel
def count_failsafe(out: np.ndarray, mode: float, before: float, phase: float) -> None:
    """Count a failsafe's entry (the failsafes' ``mode`` now, ``before`` last tick) and in which phase."""
    if mode == before or mode not in (MODE_DEGRADED, MODE_HOLD, MODE_LAND):
        return
    out[MO_FAILSAFES] += 1.0
    if phase in (MODE_TAKEOFF, MODE_LIFT):
        out[MO_FAILSAFES_LIFT] += 1.0
    elif phase > MODE_LIFT:  # set-down, offset, landing
        out[MO_FAILSAFES_SETDOWN] += 1.0


@kernel
def new_run() -> tuple[np.ndarray, np.ndarray]:
    """No leg running; fresh accumulators."""
    return np.zeros(N_RUN), new_accumulators()


@kernel
def close_run(run: np.ndarray, acc: np.ndarray, out: np.ndarray) -> None:
    """The running leg's metrics into its slot of ``out`` (a leg of at least two ticks)."""
    leg = int(run[RUN_LEG])
    if leg > 0 and run[RUN_N] >= 2.0:
        res = np.zeros(N_SUMMARY)
        finish(acc, run[RUN_T0], run[RUN_T_LAST], res)
        o = MO_LEGS + N_LEG_OUT * (leg - 1)
        for axis in range(N_AXES):
            out[o + LO_T_A + axis] = res[R_T_A + axis]
            out[o + LO_SIGMA_D + axis] = res[R_SIGMA_D + axis]
            out[o + LO_M_R + axis] = res[R_M_R + axis]
        out[o + LO_T_START], out[o + LO_T_END] = run[RUN_T0], run[RUN_T_LAST]
    run[RUN_LEG], run[RUN_N] = 0.0, 0.0


@kernel
def leg_tick(
    run: np.ndarray, acc: np.ndarray, out: np.ndarray, leg: int, t: float, q: Vec5, target: Vec3,
    bands: np.ndarray, deg: float,
) -> None:  # fmt: skip
    """Add a recorded tick (flight time ``t``, s) of leg ``leg`` (0: none) to the leg's metrics."""
    if leg != int(run[RUN_LEG]):
        close_run(run, acc, out)
        acc[:, :] = 0.0
        run[RUN_LEG], run[RUN_T0] = leg, t
        if leg > out[MO_LEGS_STARTED]:
            out[MO_LEGS_STARTED] = leg
    if leg == 0:
        return
    for axis in range(3):
        add_tick(acc, axis, t, q[axis], q[axis] - target[axis], bands[axis], False)
    for axis in range(3, 5):
        d = q[axis] * deg
        add_tick(acc, axis, t, d, d, bands[axis], False)
    run[RUN_N] += 1.0
    run[RUN_T_LAST] = t
