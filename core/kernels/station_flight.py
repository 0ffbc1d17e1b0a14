"""One supervised flight, compiled: ``app.station.sim_port.fly_station`` tick for tick.

Station ticks at ``now = i / control_rate`` s from ``i = 0``. Per tick, in the station's order (without mocap
faults, ``V_TRUTH``: the station measures the plant's true state at age 0, as with its ``TruthFeed``, and
the record starts at the first tick; step 1 is then only that):

1. the vehicle measures: unless the mocap is lost (``scenario.mocap_loss``, on the plant's clock once it
   flies), a frame of the plant's quadrotor and payload positions is taken (noisy, the payload marker
   missing in ``payload_loss``) and queued to arrive ``mocap_latency`` s later; every frame due by ``now``
   goes through the gate and the estimator (``core.kernels.supervision``). The first accepted frame starts
   the record: its arrival is the flight's ``t = 0``.
2. the station ticks: the estimate extrapolated to ``now``, the failsafes on its ages, the force of the mode
   and the vehicle limits. Ticks are ``1 / control_rate`` s apart except the first (``dt = 0``).
3. the plant, standing still until the first command that is not ``idle``, flies the command for one
   control period (``core.kernels.plant_tick``); the scenario's disturbance falls on its clock.

The record ends ``n_ticks`` control periods after the first accepted frame (``n_ticks + 1`` rows). Its
metrics (the summary) are those ``swingfree fly`` writes: on the measurement the controller used. The loop's
state lives in a record (``core.kernels.flight_state``): the flight stops when its record buffer is full and
flies on from there when called again (``core.compiled_flight``), the very same ticks.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels import flight_state as fs
from core.kernels.flight import (
    DEG,
    WIND_RATE,
    flight_ticks,
    plant_values,
)
from core.kernels.flight_state import F_ARRIVAL, F_PAYLOAD, F_PAYLOAD_VALID, F_QUAD, F_SEQ, F_T
from core.kernels.integrate import substeps
from core.kernels.jit import kernel
from core.kernels.laws import gain_values
from core.kernels.layout import (
    CONTROLLER_ADAPTIVE,
    N_AXES,
    N_GAINS,
    P_FLOOR,
    P_L,
    PLANT_ATTITUDE,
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
)
from core.kernels.metrics import N_ACCUMULATORS, add_axes
from core.kernels.mission import M_LEGS, M_N_LEGS, N_PHASE_STATE, PS_DONE, PS_FORCE_Z, PS_PHASE
from core.kernels.mission_tick import (
    MO_DONE,
    MO_DONE_T,
    MO_PHASE,
    MO_ROWS,
    N_RUN,
    close_run,
    count_failsafe,
    exempt_swing,
    leg_tick,
    mission_out_start,
    mission_tick,
)
from core.kernels.plant_tick import (
    payload_at,
    plant_input_values,
    plant_inputs,
    rich_advance,
    rich_tension,
    rigid_advance,
)
from core.kernels.record import write_row
from core.kernels.slack import N_HYBRID, hybrid_coordinates, hybrid_kick
from core.kernels.station_tick import law_command, record_checks, write_summary
from core.kernels.supervision import (
    GATE_ACCEPTED,
    MODE_DEGRADED,
    MODE_HOLD,
    MODE_IDLE,
    MODE_LAND,
    MODE_TRACK,
    N_ESTIMATOR,
    N_GATE,
    N_SAFETY,
    SF_HOLD_ON,
    SF_LANDED,
    SF_MODE,
    V_CMD_FORCE_MAX,
    V_CMD_TILT_MAX,
    V_G,
    V_LATENCY,
    V_LOSS_D,
    V_LOSS_ON,
    V_LOSS_T,
    V_M_P_MAX,
    V_M_P_NOMINAL,
    V_M_Q,
    V_MAX_AHEAD,
    V_NOISE,
    V_NOISE_SEED,
    V_PLOSS_D,
    V_PLOSS_ON,
    V_PLOSS_T,
    V_STALE_HOLD,
    V_TOTAL_MASS,
    V_TRUTH,
    V_WAIT_FOR_MOCAP,
    command_limit,
    estimator_restart,
    estimator_update,
    gate_sample,
    hold_or_land_force,
    hover_weight,
    in_window,
    measurement,
    mocap_gauss,
    safety_step,
)
from core.metrics import TAIL_SECONDS


@kernel
def fly_supervised(
    setup: np.ndarray,
    plant: np.ndarray,
    gains: np.ndarray,
    lqr_gain: np.ndarray,
    sup: np.ndarray,
    bands: np.ndarray,
    series: np.ndarray,
    state: np.ndarray,
    summary: np.ndarray,
    record: np.ndarray,
    mission: np.ndarray,
    mission_out: np.ndarray,
) -> int:
    """Fly one supervised flight (the module docstring) of ``setup`` (``S_*``) on ``plant`` (``P_*``) with
    ``gains`` (``G_*``) or ``lqr_gain``, supervised as the record ``sup`` (``V_*``) says, through the wind
    ``series`` (``core.kernels.flight_state.flight_wind``), from the loop state ``state`` on
    (``core.kernels.flight_state.new_station_state`` at the start): until ``record`` (one row per recorded
    tick, ``C_*``) is full or the flight ends. Returns the rows written; ``state`` holds where it stopped, so
    the next call flies on. At the end (``FS_DONE``) the summary (``R_*``) is written into ``summary``.
    A ``record`` with no rows keeps nothing and flies the whole flight.

    With a mission (``mission``, ``core.kernels.mission.M_*``; an empty or leg-less record: none) the
    flight goes through its phases as ``core.loop`` does (``core.kernels.mission_tick``), writes the
    mission's output (``MO_*``) into ``mission_out`` (the same array from call to call) and ends as
    ``fly_station`` does: at the duration, or ``control_rate`` ticks after the mission is done. The payload
    the phases measure: its true position (``V_TRUTH``), else that of the last accepted frame."""
    dt = 1.0 / setup[S_CONTROL_RATE]
    physics_dt = 1.0 / setup[S_PHYSICS_RATE]
    n_ticks = flight_ticks(setup[S_DURATION], setup[S_CONTROL_RATE])
    n_sub = substeps(dt, physics_dt)
    room = record.shape[0]
    keep = room > 0
    t0 = setup[S_T0]
    adaptive = setup[S_CONTROLLER] == CONTROLLER_ADAPTIVE
    literal = setup[S_LITERAL_BARRIER] != 0.0
    in_z = setup[S_BARRIER_IN_Z] != 0.0
    m_q, g, weight_lqr = setup[S_LAW_M_Q], setup[S_LAW_G], setup[S_LQR_WEIGHT]
    lag = setup[S_PLANT_MODEL] == PLANT_ATTITUDE
    length = plant[P_L]
    inputs = plant_input_values(setup)
    pl = plant_values(plant)  # values the compiler can keep out of the tick (``core.kernels.flight.fly``)
    nan = math.nan
    flies_mission = mission.shape[0] > M_LEGS and mission[M_N_LEGS] > 0.0
    rich, hybrid = setup[S_RICH] != 0.0, setup[S_HYBRID] != 0.0
    floor = rich and plant[P_FLOOR] != 0.0
    wind_dt = 1.0 / WIND_RATE
    truth = sup[V_TRUTH] != 0.0
    latency, sigma, seed = sup[V_LATENCY], sup[V_NOISE], int(sup[V_NOISE_SEED])
    capacity = fs.queue_capacity(setup, sup)
    # cmd_tilt > V_CMD_TILT_MAX (1 + 1e-12), in cosines (``core.kernels.flight.fly``): no acos a tick.
    tilt_cos_limit = math.cos(min(math.pi, sup[V_CMD_TILT_MAX] * (1.0 + 1e-12)))
    tan_tilt_max = math.tan(sup[V_CMD_TILT_MAX])
    hover_force = sup[V_TOTAL_MASS] * sup[V_G]
    m_q_v, g_v, m_p_nominal, m_p_max = sup[V_M_Q], sup[V_G], sup[V_M_P_NOMINAL], sup[V_M_P_MAX]
    # The loop state (``core.kernels.flight_state``), into locals and fresh arrays for the loop: the plant
    # (on its stand until the first command that is not idle), the mocap (frames in flight, the gate, the
    # estimator, the ages' receiver times), the station (the law's estimates, the failsafes, the tick clock),
    # the record's start, the metrics and counters, the mission's phases.
    i = int(state[fs.FS_I])
    if i == 0 and flies_mission:
        mission_out_start(mission_out)
    x, attitude, est = fs.get10(state, fs.FS_X), fs.get4(state, fs.FS_ATTITUDE), fs.get4(state, fs.FS_EST)
    target, p_meas = fs.get3(state, fs.ST_TARGET), fs.get3(state, fs.ST_P_MEAS)
    xh = state[fs.FS_XH : fs.FS_XH + N_HYBRID].copy()
    acc = state[fs.FS_ACC : fs.FS_ACC + fs.N_ACC].copy().reshape((N_AXES, N_ACCUMULATORS))
    queue = state[fs.ST_QUEUE : fs.ST_QUEUE + capacity * fs.N_FRAME].copy().reshape((capacity, fs.N_FRAME))
    gate = state[fs.ST_GATE : fs.ST_GATE + N_GATE].copy()
    est_state = state[fs.ST_ESTIMATOR : fs.ST_ESTIMATOR + N_ESTIMATOR].copy()
    sf = state[fs.ST_SAFETY : fs.ST_SAFETY + N_SAFETY].copy()
    law_gains = state[fs.ST_LAW_GAINS : fs.ST_LAW_GAINS + N_GAINS].copy()
    gk = gain_values(law_gains)
    ps = state[fs.ST_PHASE : fs.ST_PHASE + N_PHASE_STATE].copy()
    run = state[fs.ST_RUN : fs.ST_RUN + N_RUN].copy()
    leg_acc = state[fs.ST_LEG_ACC : fs.ST_LEG_ACC + fs.N_ACC].copy().reshape((N_AXES, N_ACCUMULATORS))
    kicked, active, started = (
        state[fs.FS_KICKED] != 0.0,
        state[fs.ST_ACTIVE] != 0.0,
        state[fs.ST_STARTED] != 0.0,
    )
    steps, head, queued, seq = (
        int(state[fs.ST_STEPS]),
        int(state[fs.ST_HEAD]),
        int(state[fs.ST_QUEUED]),
        int(state[fs.ST_SEQ]),
    )
    start, rows, done_at = int(state[fs.ST_START]), int(state[fs.ST_ROWS]), int(state[fs.ST_DONE_AT])
    sanitized = int(state[fs.ST_SANITIZED])
    t_plant, last_quad, last_payload = state[fs.ST_T_PLANT], state[fs.ST_LAST_QUAD], state[fs.ST_LAST_PAYLOAD]
    last_tick, flight_t0, t_end = state[fs.ST_LAST_TICK], state[fs.ST_FLIGHT_T0], state[fs.ST_T_END]
    tail_start, t_last, out_mode = state[fs.ST_TAIL_START], state[fs.ST_T_LAST], state[fs.ST_OUT_MODE]
    checks = fs.get_checks(state)
    r = 0
    ended = False
    while True:
        if keep and r == room:
            break  # the record is full: the caller takes it and calls again
        now = i * dt
        # 1. The vehicle measures.
        if truth:  # the true state, age 0; the first tick starts the record
            last_quad = last_payload = now
            if not started:
                started = True
                flight_t0 = now
        elif not (active and in_window(sup[V_LOSS_ON], sup[V_LOSS_T], sup[V_LOSS_D], t_plant)):
            seq += 1
            lost = active and in_window(sup[V_PLOSS_ON], sup[V_PLOSS_T], sup[V_PLOSS_D], t_plant)
            p = payload_at(x, xh, length, floor)
            slot = (head + queued) % capacity
            queue[slot, F_ARRIVAL], queue[slot, F_T], queue[slot, F_SEQ] = now + latency, now, seq
            for k in range(3):
                noise = sigma * mocap_gauss(seed, seq, k) if sigma > 0.0 else 0.0
                queue[slot, F_QUAD + k] = x[k] + noise if sigma > 0.0 else x[k]
                if lost:
                    queue[slot, F_PAYLOAD + k] = nan
                elif sigma > 0.0:
                    queue[slot, F_PAYLOAD + k] = p[k] + sigma * mocap_gauss(seed, seq, 3 + k)
                else:
                    queue[slot, F_PAYLOAD + k] = p[k]
            queue[slot, F_PAYLOAD_VALID] = 0.0 if lost else 1.0
            queued += 1
        while not truth and queued > 0 and queue[head, F_ARRIVAL] <= now + 1e-12:
            arrival = queue[head, F_ARRIVAL]
            f_seq, f_t = int(queue[head, F_SEQ]), queue[head, F_T]
            quad = (queue[head, F_QUAD], queue[head, F_QUAD + 1], queue[head, F_QUAD + 2])
            pay = (queue[head, F_PAYLOAD], queue[head, F_PAYLOAD + 1], queue[head, F_PAYLOAD + 2])
            valid = queue[head, F_PAYLOAD_VALID] != 0.0
            head = (head + 1) % capacity
            queued -= 1
            verdict, valid, _restarted, reanchored, payload_reanchored = gate_sample(
                gate, sup, f_seq, f_t, quad, True, pay, valid, arrival
            )
            if verdict != GATE_ACCEPTED:
                continue
            if reanchored or payload_reanchored:
                estimator_restart(est_state, reanchored)
            swing_taken = estimator_update(est_state, sup, f_t, quad, pay, valid, length)
            last_quad = arrival
            p_meas = pay if valid else (nan, nan, nan)
            if swing_taken:
                last_payload = arrival
            if not started:  # the first accepted frame: the flight's t = 0
                started = True
                flight_t0 = arrival - 0.0
        # 2. The station ticks.
        if truth:
            q, dq = (x[0], x[1], x[2], x[3], x[4]), (x[5], x[6], x[7], x[8], x[9])
            if flies_mission:
                p_meas = payload_at(x, xh, length, floor)
        else:
            _seen, q, dq = measurement(
                est_state, now - last_quad if last_quad > -math.inf else 0.0, sup[V_MAX_AHEAD]
            )
        mocap_age, payload_age = now - last_quad, now - last_payload
        tick_dt = min(max(now - last_tick, 0.0), 0.1) if last_tick > -math.inf else 0.0
        last_tick = now
        estimate_ok = True
        for k in range(5):
            if not (math.isfinite(q[k]) and math.isfinite(dq[k])):
                estimate_ok = False
        seen_q = q if estimate_ok else (0.0, 0.0, 0.0, 0.0, 0.0)
        exempt = flies_mission and exempt_swing(mission, q, p_meas, estimate_ok)
        safety_before = sf[SF_MODE]
        mode = safety_step(sf, sup, now - 0.0, mocap_age, payload_age, seen_q, estimate_ok, exempt)
        shown = est if adaptive else (nan, nan, nan, nan)
        weight = hover_weight(m_q_v, g_v, m_p_nominal, m_p_max, shown[0])
        raw = (0.0, 0.0, 0.0)
        law = mode in (MODE_TRACK, MODE_DEGRADED)
        before, out_mode, leg = out_mode, mode, 0
        if flies_mission:
            count_failsafe(mission_out, mode, safety_before, ps[PS_PHASE])
            out_mode, law, raw, moved, new_target, leg = mission_tick(
                mission, ps, law_gains, mode, before, now - 0.0, q, dq, p_meas, tick_dt, estimate_ok
            )
            if moved:
                target = new_target
            gk = gain_values(law_gains)  # a leg may have set its gains
        raw, est, not_finite = law_command(
            law, mode, raw, q, dq, est, target, gk, lqr_gain, adaptive, m_q, g, literal, in_z, weight_lqr, weight,
            tick_dt,
        )  # fmt: skip
        sanitized += not_finite
        if out_mode in (MODE_HOLD, MODE_LAND):
            known = estimate_ok and mocap_age <= sup[V_STALE_HOLD]
            raw = hold_or_land_force(sf, sup, mode, q, dq, known, weight, tick_dt)
        else:
            sf[SF_HOLD_ON], sf[SF_LANDED] = 0.0, 0.0
        force, limited = command_limit(
            raw[0], raw[1], raw[2], tan_tilt_max, sup[V_CMD_FORCE_MAX], hover_force
        )
        if flies_mission:
            ps[PS_FORCE_Z] = force[2]
        # What the plant makes of it (the record's tension; the advance below, if the plant flies).
        applied, q_sp, thrust, tilt, saturated, trig, a1, tension, slack = plant_inputs(
            force, t_plant, inputs, pl, x, attitude, rich, lag
        )
        if rich:
            tension, slack = rich_tension(xh, applied, series, wind_dt, t_plant, pl, hybrid)
        # The record, from the tick of the first accepted frame on.
        if started:
            if start < 0:
                start = i
                t_end = (start + n_ticks) * dt - flight_t0
                tail_start = t_end - TAIL_SECONDS
            t = now - flight_t0
            t_last = t
            if flies_mission:
                leg_tick(run, leg_acc, mission_out, leg, t, q, target, bands, DEG)
            at_limit = limited or saturated
            checks, tilt_cos = record_checks(
                checks, force, at_limit, slack, x, exempt, t, tilt, lag, shown[0], sup[V_CMD_FORCE_MAX],
                tilt_cos_limit,
            )  # fmt: skip
            if t >= t0:
                in_tail = t >= tail_start
                add_axes(acc, t, q, target, bands, in_tail, DEG)
            if keep:
                tilt_row = tilt if lag else math.acos(tilt_cos)
                write_row(
                    record, r, t, q, dq, target, force, shown, tilt_row, at_limit, tension, slack, out_mode, leg, x
                )  # fmt: skip
                r += 1
            rows += 1
            if i - start >= n_ticks:
                ended = True
                break
            if flies_mission and ps[PS_DONE] != 0.0:  # a second more on the record, then stop
                if done_at < 0:
                    done_at = i
                    mission_out[MO_DONE], mission_out[MO_DONE_T] = 1.0, t
                if i - done_at >= round(setup[S_CONTROL_RATE]):
                    ended = True
                    break
        elif now > sup[V_WAIT_FOR_MOCAP] + latency:
            checks = (False,) + checks[1:]  # noqa: RUF005 (numba) never measured anything: no flight
            ended = True
            break
        # 3. The plant flies the command for one control period.
        if out_mode != MODE_IDLE:
            active = True
        if active:
            if rich:
                x, attitude = rich_advance(
                    xh, attitude, applied, q_sp, thrust, t_plant, setup, pl, series, wind_dt, hybrid, lag, dt,
                    n_sub,
                )  # fmt: skip
            else:
                x, attitude = rigid_advance(
                    x, attitude, applied, q_sp, thrust, trig, a1, inputs, pl, lag, dt, physics_dt
                )
            steps += 1
            t_plant = steps * dt  # counted, not summed: the disturbance falls on its tick exactly
            if not kicked and t_plant >= setup[S_DIST_T] - 1e-12:
                if rich:
                    hybrid_kick(xh, setup[S_DIST_DGX], setup[S_DIST_DGY])
                    x = hybrid_coordinates(xh)
                else:
                    dgx, dgy = x[8] + setup[S_DIST_DGX], x[9] + setup[S_DIST_DGY]
                    x = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], dgx, dgy)
                kicked = True
        i += 1
    state[fs.FS_I] = i
    fs.put(state, fs.FS_X, x)
    fs.put(state, fs.FS_ATTITUDE, attitude)
    fs.put(state, fs.FS_EST, est)
    fs.put(state, fs.ST_TARGET, target)
    fs.put(state, fs.ST_P_MEAS, p_meas)
    state[fs.FS_XH : fs.FS_XH + N_HYBRID] = xh
    state[fs.FS_ACC : fs.FS_ACC + fs.N_ACC] = acc.ravel()
    state[fs.ST_QUEUE : fs.ST_QUEUE + capacity * fs.N_FRAME] = queue.ravel()
    state[fs.ST_GATE : fs.ST_GATE + N_GATE] = gate
    state[fs.ST_ESTIMATOR : fs.ST_ESTIMATOR + N_ESTIMATOR] = est_state
    state[fs.ST_SAFETY : fs.ST_SAFETY + N_SAFETY] = sf
    state[fs.ST_LAW_GAINS : fs.ST_LAW_GAINS + N_GAINS] = law_gains
    state[fs.ST_PHASE : fs.ST_PHASE + N_PHASE_STATE] = ps
    state[fs.ST_RUN : fs.ST_RUN + N_RUN] = run
    state[fs.ST_LEG_ACC : fs.ST_LEG_ACC + fs.N_ACC] = leg_acc.ravel()
    state[fs.FS_KICKED], state[fs.ST_ACTIVE] = 1.0 if kicked else 0.0, 1.0 if active else 0.0
    state[fs.ST_STARTED] = 1.0 if started else 0.0
    state[fs.ST_STEPS], state[fs.ST_HEAD], state[fs.ST_QUEUED], state[fs.ST_SEQ] = steps, head, queued, seq
    state[fs.ST_START], state[fs.ST_ROWS], state[fs.ST_DONE_AT] = start, rows, done_at
    state[fs.ST_SANITIZED] = sanitized
    fs.put_checks(state, checks)
    state[fs.ST_T_PLANT], state[fs.ST_LAST_QUAD], state[fs.ST_LAST_PAYLOAD] = t_plant, last_quad, last_payload
    state[fs.ST_LAST_TICK], state[fs.ST_FLIGHT_T0], state[fs.ST_T_END] = last_tick, flight_t0, t_end
    state[fs.ST_TAIL_START], state[fs.ST_T_LAST], state[fs.ST_OUT_MODE] = tail_start, t_last, out_mode
    if not ended:
        return r
    state[fs.FS_DONE] = 1.0
    if flies_mission:
        close_run(run, leg_acc, mission_out)
        mission_out[MO_ROWS], mission_out[MO_PHASE] = rows, ps[PS_PHASE]
        t_end = t_last if started else t_end  # the last tick's: the mission may end early
    state[fs.FS_T_END] = t_end
    write_summary(summary, started, acc, t0, t_end, checks, lag, rows, sanitized)
    return r
