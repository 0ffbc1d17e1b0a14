"""One simulated flight, compiled: the control tick loop of ``app.sim.headless.fly_sim`` over the kernels.

Per control tick (``1 / control_rate`` s): the disturbance (a step in the swing rates) once its time has
come, the law on the true state, the vehicle limits when asked for, the metrics of the tick, then the plant
over the tick (RK4 substeps at ``physics_rate``). The same order as the step-by-step simulator, so both fly
the same trajectory. Optionally every tick is written to a record array (``core.engine.run_flight``), in
chunks: the loop's state lives in a record of its own (``core.kernels.flight_state``), so the flight can
stop when the record is full and fly on from there.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.attitude import limit_force_tan
from core.kernels.flight_state import (
    FS_ACC,
    FS_AT_LIMIT_TICKS,
    FS_ATTITUDE,
    FS_DIVERGED_AT,
    FS_DONE,
    FS_EST,
    FS_I,
    FS_KICKED,
    FS_MAX_SWING,
    FS_MAX_TILT,
    FS_MIN_TILT_COS,
    FS_MP_FINAL,
    FS_OK,
    FS_SLACK_TICKS,
    FS_T_END,
    FS_X,
    FS_XH,
    N_ACC,
    N_FLIGHT_STATE,
    WIND_RATE,
    flight_wind,
    get4,
    get10,
    new_flight_state,
    put,
)
from core.kernels.integrate import (
    substeps,
)
from core.kernels.jit import inline_kernel, kernel, parallel_kernel, prange
from core.kernels.laws import adaptive_step, gain_values, lqr_force
from core.kernels.layout import (
    CONTROLLER_ADAPTIVE,
    N_AXES,
    N_RECORD,
    PLANT_ATTITUDE,
    R_DIVERGED_AT,
    R_LIMIT_FRACTION,
    R_MAX_SWING_DEG,
    R_MAX_TILT_DEG,
    R_MP_HAT_FINAL,
    R_OK,
    R_SLACK_FRACTION,
    R_T_A,
    R_TAIL_MEAN,
    S_BARRIER_IN_Z,
    S_CONTROL_RATE,
    S_CONTROLLER,
    S_DIST_DGX,
    S_DIST_DGY,
    S_DIST_T,
    S_DURATION,
    S_HYBRID,
    S_LAW_G,
    S_LAW_M_Q,
    S_LITERAL_BARRIER,
    S_LQR_WEIGHT,
    S_PHYSICS_RATE,
    S_PLANT_MODEL,
    S_RICH,
    S_T0,
    S_TARGET,
    S_THRUST_MAX,
    S_TILT_MAX,
    S_VEHICLE_LIMITS,
)
from core.kernels.metrics import N_ACCUMULATORS, add_axes, finish
from core.kernels.plant_tick import (
    plant_input_values,
    plant_inputs,
    rich_advance,
    rich_tension,
    rigid_advance,
)
from core.kernels.record import write_row
from core.kernels.slack import (
    N_HYBRID,
    hybrid_coordinates,
    hybrid_kick,
)
from core.metrics import TAIL_SECONDS

DEG = 180.0 / math.pi
#: Swing angle (deg) beyond which a flight is not ``ok``: the model is singular at 90 deg.
SWING_LIMIT_DEG = 89.0


@kernel
def flight_ticks(duration: float, control_rate: float) -> int:
    """Index of the last control tick of a flight of ``duration`` s (ticks ``0..n`` at ``t = i / rate``)."""
    return math.floor(duration * control_rate + 1e-9)


@inline_kernel
def tilt_cosine(fx: float, fy: float, fz: float) -> float:
    """Cosine of the angle of the force from world up, clamped to [-1, 1]; 1 for a zero force. The angle is
    ``acos`` of it: the flight keeps the cosine and takes ``acos`` only where an angle is written, since
    ``acos`` is decreasing (the largest tilt is the ``acos`` of the smallest cosine)."""
    t = math.sqrt(fx * fx + fy * fy + fz * fz)
    if t < 1e-9:
        return 1.0
    return max(-1.0, min(1.0, fz / t))


@inline_kernel
def plant_values(plant: np.ndarray) -> tuple[float, ...]:
    """The plant record (``P_*``) as a tuple of its 13 values."""
    return (
        plant[0],
        plant[1],
        plant[2],
        plant[3],
        plant[4],
        plant[5],
        plant[6],
        plant[7],
        plant[8],
        plant[9],
        plant[10],
        plant[11],
        plant[12],
    )


@kernel
def fly(
    setup: np.ndarray,
    plant: np.ndarray,
    gains: np.ndarray,
    lqr_gain: np.ndarray,
    bands: np.ndarray,
    series: np.ndarray,
    state: np.ndarray,
    summary: np.ndarray,
    record: np.ndarray,
) -> int:
    """Fly the flight of the set-up record ``setup`` (``S_*``) on the plant record ``plant`` (``P_*``) with the
    gain record ``gains`` (``G_*``) or the flattened LQR ``lqr_gain``, through the wind ``series``
    (``core.kernels.flight_state.flight_wind``), from the loop state ``state`` (``FS_*``; ``new_flight_state``
    at the start) on: until ``record`` (one row per tick, ``C_*``) is full or the flight ends. Returns the
    rows written; ``state`` holds where it stopped, so the next call flies on from there. At the end
    (``state[FS_DONE]``) the summary (``R_*``) is written into ``summary``. ``bands``: the metric thresholds
    per axis (m, m, m, deg, deg). A ``record`` with no rows keeps nothing and flies the whole flight."""
    dt = 1.0 / setup[S_CONTROL_RATE]
    physics_dt = 1.0 / setup[S_PHYSICS_RATE]
    n_ticks = flight_ticks(setup[S_DURATION], setup[S_CONTROL_RATE])
    room = record.shape[0]
    keep = room > 0
    t0 = setup[S_T0]
    t_end = n_ticks * dt
    tail_start = t_end - TAIL_SECONDS
    adaptive = setup[S_CONTROLLER] == CONTROLLER_ADAPTIVE
    literal = setup[S_LITERAL_BARRIER] != 0.0
    in_z = setup[S_BARRIER_IN_Z] != 0.0
    m_q, g, weight = setup[S_LAW_M_Q], setup[S_LAW_G], setup[S_LQR_WEIGHT]
    vehicle = setup[S_VEHICLE_LIMITS] != 0.0
    tilt_max, thrust_max = setup[S_TILT_MAX], setup[S_THRUST_MAX]
    lag = setup[S_PLANT_MODEL] == PLANT_ATTITUDE
    target = (setup[S_TARGET], setup[S_TARGET + 1], setup[S_TARGET + 2])
    nan = math.nan
    # tilt > tilt_max (1 + 1e-12), in cosines (tilt_max in [0, pi]).
    tilt_cos_limit = math.cos(min(math.pi, tilt_max * (1.0 + 1e-12)))
    tan_tilt_max = math.tan(tilt_max)
    rich, hybrid = setup[S_RICH] != 0.0, setup[S_HYBRID] != 0.0
    wind_dt = 1.0 / WIND_RATE
    n_sub = substeps(dt, physics_dt)
    # The plant's constants as values, not loads from an array that the loop's stores might alias: the
    # compiler can then keep them (and their reciprocals in the model) out of the tick.
    pl = plant_values(plant)
    inputs = plant_input_values(setup)
    gk = gain_values(gains)
    # The loop state (``core.kernels.flight_state``), into locals and fresh arrays for the loop.
    i = int(state[FS_I])
    x, attitude, est = get10(state, FS_X), get4(state, FS_ATTITUDE), get4(state, FS_EST)
    xh = state[FS_XH : FS_XH + N_HYBRID].copy()
    acc = state[FS_ACC : FS_ACC + N_ACC].copy().reshape((N_AXES, N_ACCUMULATORS))
    kicked, ok = state[FS_KICKED] != 0.0, state[FS_OK] != 0.0
    max_swing, diverged_at, max_tilt = state[FS_MAX_SWING], state[FS_DIVERGED_AT], state[FS_MAX_TILT]
    min_tilt_cos, mp_final = state[FS_MIN_TILT_COS], state[FS_MP_FINAL]
    at_limit_ticks, slack_ticks = int(state[FS_AT_LIMIT_TICKS]), int(state[FS_SLACK_TICKS])
    r = 0
    while i <= n_ticks:
        if keep and r == room:
            break  # the record is full: the caller takes it and calls again
        t = i * dt
        if rich and not kicked and t >= setup[S_DIST_T] - 1e-12:
            hybrid_kick(xh, setup[S_DIST_DGX], setup[S_DIST_DGY])
            x = hybrid_coordinates(xh)
            kicked = True
        if not kicked and t >= setup[S_DIST_T] - 1e-12:
            x = (
                x[0],
                x[1],
                x[2],
                x[3],
                x[4],
                x[5],
                x[6],
                x[7],
                x[8] + setup[S_DIST_DGX],
                x[9] + setup[S_DIST_DGY],
            )
            kicked = True
        q = (x[0], x[1], x[2], x[3], x[4])
        dq = (x[5], x[6], x[7], x[8], x[9])
        if adaptive:
            force, new_est = adaptive_step(est, q, dq, target, gk, m_q, g, literal, in_z, dt)
            shown = est
            est = new_est
        else:
            force = lqr_force(q, dq, target, lqr_gain, weight)
            shown = (nan, nan, nan, nan)
        at_limit = False
        tilt_cos = tilt_cosine(force[0], force[1], force[2])
        if vehicle:  # the live command path's limit (what attitude_from_force realises), vertical first
            if math.isfinite(force[0]) and math.isfinite(force[1]) and math.isfinite(force[2]):
                lx, ly, lz, at_limit = limit_force_tan(
                    force[0], force[1], force[2], tan_tilt_max, 0.0, thrust_max
                )
                force = (lx, ly, lz)
                tilt_cos = tilt_cosine(lx, ly, lz)
                f_norm = math.sqrt(lx * lx + ly * ly + lz * lz)
                if tilt_cos < tilt_cos_limit or f_norm > thrust_max * (1.0 + 1e-12):
                    ok = False
            else:
                ok = False
        applied, q_sp, thrust, tilt, saturated, trig, a1, tension, slack = plant_inputs(
            force, t, inputs, pl, x, attitude, rich, lag
        )
        if rich:
            tension, slack = rich_tension(xh, applied, series, wind_dt, t, pl, hybrid)
        at_limit = at_limit or saturated
        if slack:
            slack_ticks += 1
        # Book-keeping of the tick.
        if not (math.isfinite(force[0]) and math.isfinite(force[1]) and math.isfinite(force[2])):
            ok = False
        for v in x:
            if not math.isfinite(v):
                ok = False
        swing = max(abs(x[3]), abs(x[4])) * DEG
        max_swing = max(max_swing, swing)
        if math.isnan(diverged_at) and not (swing < SWING_LIMIT_DEG):  # NaN too: the state left the model
            diverged_at = t
        if lag:
            max_tilt = max(max_tilt, tilt)
        else:
            min_tilt_cos = min(min_tilt_cos, tilt_cos)
        if at_limit:
            at_limit_ticks += 1
        if math.isfinite(shown[0]):
            mp_final = shown[0]
        if t >= t0:
            in_tail = t >= tail_start
            add_axes(acc, t, q, target, bands, in_tail, DEG)
        if keep:
            tilt_row = tilt if lag else math.acos(tilt_cos)
            write_row(
                record, r, t, q, dq, target, force, shown, tilt_row, at_limit, tension, slack, 0.0, 0, x
            )
            r += 1
        if i < n_ticks:
            if rich:
                x, attitude = rich_advance(
                    xh, attitude, applied, q_sp, thrust, t, setup, pl, series, wind_dt, hybrid, lag, dt, n_sub
                )
            else:
                x, attitude = rigid_advance(
                    x, attitude, applied, q_sp, thrust, trig, a1, inputs, pl, lag, dt, physics_dt
                )
        i += 1
    state[FS_I] = i
    put(state, FS_X, x)
    put(state, FS_ATTITUDE, attitude)
    put(state, FS_EST, est)
    state[FS_XH : FS_XH + N_HYBRID] = xh
    state[FS_ACC : FS_ACC + N_ACC] = acc.ravel()
    state[FS_KICKED], state[FS_OK] = 1.0 if kicked else 0.0, 1.0 if ok else 0.0
    state[FS_MAX_SWING], state[FS_DIVERGED_AT], state[FS_MAX_TILT] = max_swing, diverged_at, max_tilt
    state[FS_MIN_TILT_COS], state[FS_MP_FINAL] = min_tilt_cos, mp_final
    state[FS_AT_LIMIT_TICKS], state[FS_SLACK_TICKS] = at_limit_ticks, slack_ticks
    if i <= n_ticks:
        return r
    state[FS_DONE], state[FS_T_END] = 1.0, t_end
    finish(acc, t0, t_end, summary)
    diverged(summary, diverged_at)
    summary[R_MP_HAT_FINAL] = mp_final
    summary[R_MAX_SWING_DEG] = max_swing
    summary[R_MAX_TILT_DEG] = max(max_tilt, math.acos(min_tilt_cos)) * DEG
    summary[R_LIMIT_FRACTION] = at_limit_ticks / (n_ticks + 1)
    summary[R_OK] = 1.0 if ok and max_swing < SWING_LIMIT_DEG else 0.0
    summary[R_SLACK_FRACTION] = slack_ticks / (n_ticks + 1)
    return r


@inline_kernel
def diverged(summary: np.ndarray, diverged_at: float) -> None:
    """Record when the flight diverged (``R_DIVERGED_AT``, s; NaN: never) and, if it did, blank its metrics:
    a step response of a state that left the model measures nothing."""
    summary[R_DIVERGED_AT] = diverged_at
    if not math.isnan(diverged_at):
        for k in range(R_T_A, R_TAIL_MEAN + N_AXES):
            summary[k] = math.nan


@parallel_kernel
def fly_batch(
    setup: np.ndarray,
    plant: np.ndarray,
    gains: np.ndarray,
    lqr_gain: np.ndarray,
    bands: np.ndarray,
    summary: np.ndarray,
) -> None:
    """``fly`` every row of the 2-D records over the cores (``prange``); rows are independent, so the result
    of a flight does not depend on the batch it is in or on the thread count."""
    nothing = np.empty((0, N_RECORD))
    for j in prange(setup.shape[0]):
        state = new_flight_state(setup[j], N_FLIGHT_STATE)
        fly(
            setup[j],
            plant[j],
            gains[j],
            lqr_gain[j],
            bands,
            flight_wind(setup[j]),
            state,
            summary[j],
            nothing,
        )
