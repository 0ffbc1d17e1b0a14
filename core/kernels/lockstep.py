"""Supervised flights side by side, ``LANES`` at a time: the station batch's loop for the flights sweeps fly.

A batch (``core.kernels.station_batch.fly_batch_supervised``) flies its flights on the rigid cable, without
the attitude lag, a mission or mocap faults (the station measures the true state, ``V_TRUTH``) and with one
RK4 step a control period (``lockstep_ok``) in groups of ``LANES``. Each tick, every flight of a group runs
its station in turn, as ``core.kernels.station_flight.fly_supervised`` does (the same functions:
``core.kernels.station_tick``, the supervision's, the law's); then the group's plants compute their inputs
(the swing sines, the first RK4 stage, the cable's tension) and take their RK4 step together in one loop
over the lanes (``advance_lanes``); then every flight records its tick and commits its step. That loop has
no branch and no call, so the compiler turns it into vector instructions (8 doubles with AVX-512): the
plant, half of a flight's tick on its own, costs about an eighth. A lane whose swing angles leave the sine
polynomials, or whose stage steps leave the series of ``shifted``, is taken again the scalar way
(``scalar_step``: ``plant_inputs`` and ``payload_advance_from``, with the maths library), so every flight
gets the very numbers of its own ``fly_supervised`` (``tests/test_lockstep.py``). Times in s, forces in N
(world, z up).
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels import flight_state as fs
from core.kernels.flight import DEG, flight_ticks, plant_values
from core.kernels.integrate import State10, payload_advance_from, rk4_stages, state_accelerations, substeps
from core.kernels.jit import inline_kernel, kernel, tick_kernel
from core.kernels.laws import gain_values
from core.kernels.layout import (
    CONTROLLER_ADAPTIVE,
    N_AXES,
    N_GAINS,
    PLANT_ATTITUDE,
    S_BARRIER_IN_Z,
    S_CONTROL_RATE,
    S_CONTROLLER,
    S_DIST_DGX,
    S_DIST_DGY,
    S_DIST_T,
    S_DURATION,
    S_LAW_G,
    S_LAW_M_Q,
    S_LITERAL_BARRIER,
    S_LQR_WEIGHT,
    S_PHYSICS_RATE,
    S_PLANT_MODEL,
    S_RICH,
    S_T0,
)
from core.kernels.metrics import N_ACCUMULATORS, add_axes
from core.kernels.mission import M_LEGS, M_N_LEGS
from core.kernels.model import rigid_tension
from core.kernels.plant_tick import plant_input_values, plant_inputs
from core.kernels.station_tick import law_command, record_checks, write_summary
from core.kernels.supervision import (
    MODE_DEGRADED,
    MODE_HOLD,
    MODE_IDLE,
    MODE_LAND,
    MODE_TRACK,
    N_SAFETY,
    SF_HOLD_ON,
    SF_LANDED,
    V_CMD_FORCE_MAX,
    V_CMD_TILT_MAX,
    V_G,
    V_M_P_MAX,
    V_M_P_NOMINAL,
    V_M_Q,
    V_ON,
    V_STALE_HOLD,
    V_TOTAL_MASS,
    V_TRUTH,
    command_limit,
    hold_or_land_force,
    hover_weight,
    safety_step,
)
from core.kernels.trig import POLY_MAX, cos_poly, sin_poly
from core.metrics import TAIL_SECONDS

#: Flights a group flies side by side: the doubles of an AVX-512 register.
LANES = 8
# Rows of the lane buffer (``advance_lanes``), ``LANES`` columns each: one array, at offsets the compiler
# sees, so it needs no run-time check that the lanes' inputs and outputs do not overlap.
B_X = 0  # the 5-DOF state (10 rows)
B_FORCE = 10  # the force the station commands, applied as it is (3)
B_PLANT = 13  # the plant record's values (13)
B_H = 26  # the step, s
B_NEW = 27  # the state a step on (10)
B_TENSION = 37  # the rigid cable's tension at the state, N
B_POLY = 38  # 1.0 where both swing angles are within the sine and cosine polynomials (``POLY_MAX``)
B_SERIES = 39  # 1.0 where, besides, every swing-angle step stayed within the series of ``shifted``
N_BUFFER = 40


#: Rows of the lanes' values (``_fly_ticks``), one column per lane; counts and flags as floats.
(
    L_LIVE, L_DT, L_N_TICKS, L_T0, L_T_END, L_TAIL_START, L_TILT_COS, L_TAN, L_HOVER, L_LAST_TICK, L_T_PLANT,
    L_STEPS, L_ROWS, L_SANITIZED, L_ACTIVE, L_KICKED, L_SHOWN, L_MODE, L_LIMITED,
    L_OK, L_SLACK, L_AT_LIMIT, L_MAX_SWING, L_DIVERGED_AT, L_MAX_TILT, L_MIN_TILT_COS, L_MP_FINAL,
) = range(27)  # fmt: skip
N_LANE = 27


@kernel
def lockstep_ok(setup: np.ndarray, sup: np.ndarray, mission: np.ndarray) -> bool:
    """Whether the flight of these records (a row each) flies in a group (the module docstring)."""
    flies_mission = mission.shape[0] > M_LEGS and mission[M_N_LEGS] > 0.0
    one_step = substeps(1.0 / setup[S_CONTROL_RATE], 1.0 / setup[S_PHYSICS_RATE]) == 1
    return (
        sup[V_ON] != 0.0
        and sup[V_TRUTH] != 0.0
        and setup[S_RICH] == 0.0
        and setup[S_PLANT_MODEL] != PLANT_ATTITUDE
        and not flies_mission
        and one_step
    )


@kernel
def lockstep_jobs(setup: np.ndarray, sup: np.ndarray, mission: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The batch's rows in groups of ``LANES`` (a row of indices each, -1 for an empty lane) and the rows
    that fly alone."""
    n = setup.shape[0]
    together = np.empty(n, np.int64)
    alone = np.empty(n, np.int64)
    n_together = n_alone = 0
    for j in range(n):
        if lockstep_ok(setup[j], sup[j], mission[j]):
            together[n_together] = j
            n_together += 1
        else:
            alone[n_alone] = j
            n_alone += 1
    groups = np.full(((n_together + LANES - 1) // LANES, LANES), -1, np.int64)
    for m in range(n_together):
        groups[m // LANES, m % LANES] = together[m]
    return groups, alone[:n_alone].copy()


@inline_kernel
def _lane_state(b: np.ndarray, row: int, k: int) -> State10:
    """The 10 values of lane ``k`` from row ``row`` of the lane buffer ``b`` on."""
    return (
        b[(row + 0) * LANES + k], b[(row + 1) * LANES + k], b[(row + 2) * LANES + k],
        b[(row + 3) * LANES + k], b[(row + 4) * LANES + k], b[(row + 5) * LANES + k],
        b[(row + 6) * LANES + k], b[(row + 7) * LANES + k], b[(row + 8) * LANES + k],
        b[(row + 9) * LANES + k],
    )  # fmt: skip


@kernel
def advance_lanes(b: np.ndarray) -> None:
    """What ``plant_inputs`` and ``rigid_advance`` compute for the rigid plant without the lag, for every
    lane of the buffer ``b`` (``B_*`` rows, ``LANES`` columns, flat): the swing sines and cosines by their
    polynomials, the first RK4 stage, the cable's tension and the RK4 step, taking the series for every
    swing-angle step; and whether the polynomials and the series held (else the lane is taken again the
    scalar way)."""
    for k in range(LANES):
        x = _lane_state(b, B_X, k)
        f = (b[(B_FORCE + 0) * LANES + k], b[(B_FORCE + 1) * LANES + k], b[(B_FORCE + 2) * LANES + k])
        p = (
            b[(B_PLANT + 0) * LANES + k], b[(B_PLANT + 1) * LANES + k], b[(B_PLANT + 2) * LANES + k],
            b[(B_PLANT + 3) * LANES + k], b[(B_PLANT + 4) * LANES + k], b[(B_PLANT + 5) * LANES + k],
            b[(B_PLANT + 6) * LANES + k], b[(B_PLANT + 7) * LANES + k], b[(B_PLANT + 8) * LANES + k],
            b[(B_PLANT + 9) * LANES + k], b[(B_PLANT + 10) * LANES + k], b[(B_PLANT + 11) * LANES + k],
            b[(B_PLANT + 12) * LANES + k],
        )  # fmt: skip
        trig = (sin_poly(x[3]), cos_poly(x[3]), sin_poly(x[4]), cos_poly(x[4]))
        poly = (abs(x[3]) <= POLY_MAX) & (abs(x[4]) <= POLY_MAX)
        a1 = state_accelerations(x, trig, f, p)
        b[B_TENSION * LANES + k] = rigid_tension(
            trig[0], trig[1], trig[2], trig[3], x[8], x[9], a1[0], a1[1], a1[2], p
        )
        y, series = rk4_stages(x, trig, a1, f, f, f, p, b[B_H * LANES + k], True)
        for m in range(10):
            b[(B_NEW + m) * LANES + k] = y[m]
        b[B_POLY * LANES + k] = 1.0 if poly else 0.0
        b[B_SERIES * LANES + k] = 1.0 if poly & series else 0.0


@kernel
def fly_lanes(
    setup: np.ndarray,
    plant: np.ndarray,
    gains: np.ndarray,
    lqr_gain: np.ndarray,
    sup: np.ndarray,
    bands: np.ndarray,
    summary: np.ndarray,
    rows: np.ndarray,
) -> None:
    """Fly the batch rows ``rows`` (``LANES`` indices, -1: an empty lane) side by side from their start
    (``core.kernels.flight_state.new_station_state``) to their end, writing each one's summary (``R_*``)
    into its row of ``summary``: what ``fly_supervised`` writes for it alone."""
    b = np.zeros(N_BUFFER * LANES)
    lane = np.zeros((N_LANE, LANES))
    est_l, target_l, attitude_l = np.zeros((LANES, 4)), np.zeros((LANES, 3)), np.zeros((LANES, 4))
    gain_l = np.zeros((LANES, N_GAINS))
    sf_l = np.zeros((LANES, N_SAFETY))
    acc_l = np.zeros((LANES, N_AXES, N_ACCUMULATORS))
    empty_mission = np.zeros(0)
    for k in range(LANES):
        j = rows[k]
        if j < 0:
            continue
        state = fs.new_station_state(setup[j], gains[j], sup[j], empty_mission)
        dt = 1.0 / setup[j, S_CONTROL_RATE]
        n_ticks = flight_ticks(setup[j, S_DURATION], setup[j, S_CONTROL_RATE])
        # The first tick starts the record (``V_TRUTH``): ``fly_supervised``'s start, i = 0 at now = 0.
        flight_t0 = 0 * dt
        t_end = (0 + n_ticks) * dt - flight_t0
        lane[L_LIVE, k], lane[L_DT, k], lane[L_N_TICKS, k], lane[L_T0, k] = 1.0, dt, n_ticks, setup[j, S_T0]
        lane[L_T_END, k], lane[L_TAIL_START, k] = t_end, t_end - TAIL_SECONDS
        lane[L_TILT_COS, k] = math.cos(min(math.pi, sup[j, V_CMD_TILT_MAX] * (1.0 + 1e-12)))
        lane[L_TAN, k] = math.tan(sup[j, V_CMD_TILT_MAX])
        lane[L_HOVER, k] = sup[j, V_TOTAL_MASS] * sup[j, V_G]
        lane[L_LAST_TICK, k], lane[L_T_PLANT, k] = state[fs.ST_LAST_TICK], state[fs.ST_T_PLANT]
        lane[L_STEPS, k], lane[L_SANITIZED, k] = state[fs.ST_STEPS], state[fs.ST_SANITIZED]
        lane[L_ACTIVE, k], lane[L_KICKED, k] = state[fs.ST_ACTIVE], state[fs.FS_KICKED]
        lane[L_OK, k], lane[L_SLACK, k], lane[L_AT_LIMIT, k] = (
            state[fs.FS_OK], state[fs.FS_SLACK_TICKS], state[fs.FS_AT_LIMIT_TICKS],
        )  # fmt: skip
        lane[L_MAX_SWING, k], lane[L_DIVERGED_AT, k] = state[fs.FS_MAX_SWING], state[fs.FS_DIVERGED_AT]
        lane[L_MAX_TILT, k], lane[L_MIN_TILT_COS, k] = state[fs.FS_MAX_TILT], state[fs.FS_MIN_TILT_COS]
        lane[L_MP_FINAL, k] = state[fs.FS_MP_FINAL]
        for m in range(10):
            b[(B_X + m) * LANES + k] = state[fs.FS_X + m]
        for m in range(4):
            est_l[k, m], attitude_l[k, m] = state[fs.FS_EST + m], state[fs.FS_ATTITUDE + m]
        for m in range(3):
            target_l[k, m] = state[fs.ST_TARGET + m]
        gain_l[k] = state[fs.ST_LAW_GAINS : fs.ST_LAW_GAINS + N_GAINS]
        sf_l[k] = state[fs.ST_SAFETY : fs.ST_SAFETY + N_SAFETY]
        acc_l[k] = state[fs.FS_ACC : fs.FS_ACC + fs.N_ACC].reshape((N_AXES, N_ACCUMULATORS))
        pl = plant_values(plant[j])
        for m in range(13):
            b[(B_PLANT + m) * LANES + k] = pl[m]
        b[B_H * LANES + k] = dt / substeps(dt, 1.0 / setup[j, S_PHYSICS_RATE])
    _fly_ticks(
        setup,
        plant,
        lqr_gain,
        sup,
        bands,
        summary,
        rows,
        b,
        lane,
        est_l,
        target_l,
        attitude_l,
        gain_l,
        sf_l,
        acc_l,
    )


@tick_kernel
def _fly_ticks(
    setup: np.ndarray,
    plant: np.ndarray,
    lqr_gain: np.ndarray,
    sup: np.ndarray,
    bands: np.ndarray,
    summary: np.ndarray,
    rows: np.ndarray,
    b: np.ndarray,
    lane: np.ndarray,
    est_l: np.ndarray,
    target_l: np.ndarray,
    attitude_l: np.ndarray,
    gain_l: np.ndarray,
    sf_l: np.ndarray,
    acc_l: np.ndarray,
) -> None:
    """``fly_lanes``'s ticks over its lane arrays (``lane``: the ``L_*`` rows), compiled without reference
    counts (``core.kernels.jit.tick_kernel``): the rows and lanes it indexes are views, which would count two
    atomic operations each, several a lane and tick. Each tick: every lane's station, the plants' inputs
    and steps together (``advance_lanes``), then every lane's record and step, in ``fly_supervised``'s
    order."""
    nan = math.nan
    i = 0
    while True:
        any_live = False
        for k in range(LANES):
            if lane[L_LIVE, k] == 0.0:
                continue
            any_live = True
            j = rows[k]
            now = i * lane[L_DT, k]
            x = _lane_state(b, B_X, k)
            # 1. The vehicle measures the true state at age 0. 2. The station ticks.
            q, dq = (x[0], x[1], x[2], x[3], x[4]), (x[5], x[6], x[7], x[8], x[9])
            mocap_age = payload_age = now - now
            last_tick = lane[L_LAST_TICK, k]
            tick_dt = min(max(now - last_tick, 0.0), 0.1) if last_tick > -math.inf else 0.0
            lane[L_LAST_TICK, k] = now
            estimate_ok = True
            for m in range(5):
                if not (math.isfinite(q[m]) and math.isfinite(dq[m])):
                    estimate_ok = False
            seen_q = q if estimate_ok else (0.0, 0.0, 0.0, 0.0, 0.0)
            mode = safety_step(sf_l[k], sup[j], now - 0.0, mocap_age, payload_age, seen_q, estimate_ok, False)
            adaptive = setup[j, S_CONTROLLER] == CONTROLLER_ADAPTIVE
            est = (est_l[k, 0], est_l[k, 1], est_l[k, 2], est_l[k, 3])
            shown = est if adaptive else (nan, nan, nan, nan)
            lane[L_SHOWN, k] = shown[0]
            weight = hover_weight(
                sup[j, V_M_Q], sup[j, V_G], sup[j, V_M_P_NOMINAL], sup[j, V_M_P_MAX], shown[0]
            )
            law = mode in (MODE_TRACK, MODE_DEGRADED)
            lane[L_MODE, k] = mode
            target = (target_l[k, 0], target_l[k, 1], target_l[k, 2])
            raw, est, not_finite = law_command(
                law, mode, (0.0, 0.0, 0.0), q, dq, est, target, gain_values(gain_l[k]), lqr_gain[j], adaptive,
                setup[j, S_LAW_M_Q], setup[j, S_LAW_G], setup[j, S_LITERAL_BARRIER] != 0.0,
                setup[j, S_BARRIER_IN_Z] != 0.0, setup[j, S_LQR_WEIGHT], weight, tick_dt,
            )  # fmt: skip
            lane[L_SANITIZED, k] += not_finite
            for m in range(4):
                est_l[k, m] = est[m]
            if mode in (MODE_HOLD, MODE_LAND):
                known = estimate_ok and mocap_age <= sup[j, V_STALE_HOLD]
                raw = hold_or_land_force(sf_l[k], sup[j], mode, q, dq, known, weight, tick_dt)
            else:
                sf_l[k, SF_HOLD_ON], sf_l[k, SF_LANDED] = 0.0, 0.0
            force, limited = command_limit(
                raw[0], raw[1], raw[2], lane[L_TAN, k], sup[j, V_CMD_FORCE_MAX], lane[L_HOVER, k]
            )
            lane[L_LIMITED, k] = 1.0 if limited else 0.0
            for m in range(3):
                b[(B_FORCE + m) * LANES + k] = force[m]
        if not any_live:
            return
        advance_lanes(b)
        for k in range(LANES):
            if lane[L_LIVE, k] == 0.0:
                continue
            j = rows[k]
            dt = lane[L_DT, k]
            now = i * dt
            x = _lane_state(b, B_X, k)
            force = (b[(B_FORCE + 0) * LANES + k], b[(B_FORCE + 1) * LANES + k], b[(B_FORCE + 2) * LANES + k])
            tension = b[B_TENSION * LANES + k]
            scalar = b[B_SERIES * LANES + k] == 0.0
            if scalar:  # beyond the polynomials or the series: the scalar way, with the maths library's trig
                tension, x_next = scalar_step(
                    x, force, lane[L_T_PLANT, k], setup[j], plant[j], attitude_l[k], dt
                )
            else:
                x_next = _lane_state(b, B_NEW, k)
            # The record: every tick from the first; the plant without the lag has no tilt of its own.
            t = now - 0.0  # the flight's t = 0 is its first tick's now
            checks = (
                lane[L_OK, k] != 0.0, int(lane[L_SLACK, k]), int(lane[L_AT_LIMIT, k]), lane[L_MAX_SWING, k],
                lane[L_DIVERGED_AT, k], lane[L_MAX_TILT, k], lane[L_MIN_TILT_COS, k], lane[L_MP_FINAL, k],
            )  # fmt: skip
            checks, _tilt_cos = record_checks(
                checks, force, lane[L_LIMITED, k] != 0.0, tension < 0.0, x, False, t, nan, False,
                lane[L_SHOWN, k], sup[j, V_CMD_FORCE_MAX], lane[L_TILT_COS, k],
            )  # fmt: skip
            ok, slack_ticks, at_limit_ticks, max_swing, diverged_at, max_tilt, min_tilt_cos, mp_final = checks
            lane[L_OK, k], lane[L_SLACK, k], lane[L_AT_LIMIT, k] = (
                1.0 if ok else 0.0,
                slack_ticks,
                at_limit_ticks,
            )
            lane[L_MAX_SWING, k], lane[L_DIVERGED_AT, k], lane[L_MAX_TILT, k] = (
                max_swing,
                diverged_at,
                max_tilt,
            )
            lane[L_MIN_TILT_COS, k], lane[L_MP_FINAL, k] = min_tilt_cos, mp_final
            if t >= lane[L_T0, k]:
                target = (target_l[k, 0], target_l[k, 1], target_l[k, 2])
                q = (x[0], x[1], x[2], x[3], x[4])
                add_axes(acc_l[k], t, q, target, bands, t >= lane[L_TAIL_START, k], DEG)
            lane[L_ROWS, k] += 1.0
            if i >= lane[L_N_TICKS, k]:  # the end: no step after the last tick
                write_summary(
                    summary[j], True, acc_l[k], lane[L_T0, k], lane[L_T_END, k], checks, False,
                    int(lane[L_ROWS, k]), int(lane[L_SANITIZED, k]),
                )  # fmt: skip
                lane[L_LIVE, k] = 0.0
                continue
            # 3. The plant flies the command for one control period.
            if lane[L_MODE, k] != MODE_IDLE:
                lane[L_ACTIVE, k] = 1.0
            if lane[L_ACTIVE, k] == 0.0:
                continue
            x = x_next
            lane[L_STEPS, k] += 1.0
            t_plant = int(lane[L_STEPS, k]) * dt
            lane[L_T_PLANT, k] = t_plant
            if lane[L_KICKED, k] == 0.0 and t_plant >= setup[j, S_DIST_T] - 1e-12:
                dgx, dgy = x[8] + setup[j, S_DIST_DGX], x[9] + setup[j, S_DIST_DGY]
                x = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], dgx, dgy)
                lane[L_KICKED, k] = 1.0
            for m in range(10):
                b[(B_X + m) * LANES + k] = x[m]
        i += 1


@tick_kernel
def scalar_step(
    x: State10,
    force: tuple[float, float, float],
    t_plant: float,
    setup: np.ndarray,
    plant: np.ndarray,
    attitude: np.ndarray,
    dt: float,
) -> tuple[float, State10]:
    """A lane's cable tension (N) and step as ``plant_inputs`` and ``rigid_advance`` take them on the rigid
    plant without the lag (``attitude`` its 4 values): compiled once, out of the lanes' tick."""
    pl = plant_values(plant)
    values = plant_input_values(setup)
    q0 = (attitude[0], attitude[1], attitude[2], attitude[3])
    applied, _q_sp, _thrust, _tilt, _sat, trig, a1, tension, _slack = plant_inputs(
        force, t_plant, values, pl, x, q0, False, False
    )
    return tension, payload_advance_from(x, trig, a1, applied, pl, dt, 1.0 / setup[S_PHYSICS_RATE])
