"""The station's supervision of a simulated flight with mocap faults, compiled.

The same steps as the Python station (``app.station``) takes on a simulated plant with faults, on flat
records instead of frozen dataclasses, so the engine can fly thousands of such flights:

* ``mocap_gauss``: the mocap noise, a counter-based standard normal (splitmix64, Box-Muller) indexed by the
  frame's ``seq`` and coordinate, so the simulated port and the engine draw the same noise bit for bit;
* ``gate_sample``: ``core.estimation.gate_sample`` (seq, sender time, jumps, re-anchoring, restarts);
* ``estimator_update`` / ``measurement``: ``core.estimation``'s constant-velocity Kalman filters;
* ``safety_step``: ``core.safety.safety_step`` without an operator or an autopilot link (a simulated flight
  in a batch has neither: no kill, confirm or operator land, the link always up);
* ``supervised_force``: ``core.loop``'s force of the mode (law, closed- or open-loop hold and land) and the
  vehicle limits of ``core.command.limit_force``.

Records: the supervision record ``V_*`` (faults and the station's settings, ``core.engine``), the gate ``GT_*``,
the estimator ``ES_*`` and the failsafe state ``SF_*``, each a float64 array updated in place. Positions in m
(world, z up), angles in rad, times in s.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.attitude import limit_force_tan
from core.kernels.jit import inline_kernel, kernel, tick_kernel

Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]

# The supervision record: faults, gate, estimator, failsafes, hold and land, command limits.
(
    V_ON,  # 1.0: the flight is supervised (limits, modes, failsafes); 0.0: the plain engine flight
    V_LOSS_ON,  # 1.0: a mocap_loss window
    V_LOSS_T,  # s, its start on the plant's clock
    V_LOSS_D,  # s, its length
    V_PLOSS_ON,  # 1.0: a payload_loss window
    V_PLOSS_T,
    V_PLOSS_D,
    V_NOISE,  # m, standard deviation of each mocap coordinate
    V_LATENCY,  # s, from taking a frame to its arrival
    V_NOISE_SEED,  # the noise's seed (an integer below 2^32)
    V_WAIT_FOR_MOCAP,  # s, how long the station waits for a first sample
    V_MAX_JUMP,  # m per sample period
    V_RESTART_AFTER,  # s
    V_REANCHOR,  # samples
    V_POS_NOISE,  # m
    V_POS_PSD,  # m^2/s^3
    V_SWING_PSD,  # rad^2/s^3
    V_REINIT_GAP,  # s
    V_LENGTH_TOL,  # 1
    V_LENGTH_TAU,  # s
    V_MIN_LENGTH_FRACTION,  # 1
    V_INITIAL_RATE_VAR,  # (unit/s)^2
    V_SLACK_FRACTION,  # 1
    V_MAX_AHEAD,  # s, the longest extrapolation of the estimate
    V_STALE_HOLD,  # s
    V_STALE_LAND,  # s
    V_PAYLOAD_STALE,  # s
    V_SWING_LIMIT,  # rad
    V_SWING_CLEAR,  # rad
    V_GEO_MIN,  # 3 entries, m
) = range(30)
V_GEO_MAX = 32  # 3 entries, m
(
    V_VIOLATION_LAND,  # s
    V_RESUME_AUTO,  # 1.0: resume="auto"; 0.0: "confirm" (no operator in a batch: never)
    V_RESUME_AFTER,  # s
    V_M_Q,  # kg, as the loop knows it
    V_G,  # m/s^2
    V_M_P_NOMINAL,  # kg
    V_M_P_MAX,  # kg
    V_LAND_FRACTION,  # 1
    V_GROUND_Z,  # m
    V_LAND_SPEED,  # m/s
    V_HOLD_KP,  # 1/s^2
    V_HOLD_KD,  # 1/s
    V_SWING_DAMPING,  # 1/s
    V_CABLE_LENGTH,  # m
    V_TOTAL_MASS,  # kg, of the command limits
    V_CMD_TILT_MAX,  # rad
    V_CMD_FORCE_MAX,  # N
    V_TRUTH,  # 1.0: no mocap faults, the station measures the plant's true state (``TruthFeed``, age 0)
) = range(35, 53)
N_SUPERVISION = 53

# Modes (``core.log_schema.MODES`` without kill, which needs an operator), then a mission's phases.
MODE_IDLE, MODE_TRACK, MODE_DEGRADED, MODE_HOLD, MODE_LAND = 0.0, 1.0, 2.0, 3.0, 4.0
MODE_GROUND, MODE_TAKEOFF, MODE_LIFT, MODE_SETDOWN, MODE_OFFSET, MODE_LANDING = 5.0, 6.0, 7.0, 8.0, 9.0, 10.0
MODE_NAMES: tuple[str, ...] = (
    "idle", "track", "degraded", "hold", "land", "ground", "takeoff", "lift", "setdown", "offset", "landing",
)  # fmt: skip

# The gate's state (``core.estimation.GateState``); the ``*_ON`` flags stand for "not None".
(
    GT_HAS_LAST,
    GT_LAST_SEQ,
    GT_LAST_T,
    GT_ACCEPTED_AT,
    GT_QUAD_REF_ON,
    GT_QUAD_REF,  # 3
) = range(6)
(
    GT_QUAD_REF_SEQ,
    GT_PAYLOAD_REF_ON,
    GT_PAYLOAD_REF,  # 3
) = range(8, 11)
(
    GT_PAYLOAD_REF_SEQ,
    GT_QUAD_RUN,
    GT_QUAD_RUN_REF_ON,
    GT_QUAD_RUN_REF,  # 3
) = range(13, 17)
GT_QUAD_RUN_SEQ, GT_PAYLOAD_RUN = 19, 20
N_GATE = 21

# The estimator's state (``core.estimation.EstimatorState``): five axes of (x, v, pxx, pxv, pvv).
ES_QUAD = 0  # 3 axes x 5
ES_QUAD_ON, ES_T_QUAD = 15, 16
ES_SWING = 17  # 2 axes x 5
ES_SWING_ON, ES_T_SWING, ES_LENGTH, ES_LENGTH_OK, ES_SLACK = 27, 28, 29, 30, 31
N_ESTIMATOR = 32

# The failsafe state (``core.safety.SafetyState`` and ``core.loop.LoopState``'s hold point).
(
    SF_MODE,
    SF_VIOLATION_ON,
    SF_VIOLATION_SINCE,
    SF_VIOLATING,
    SF_CLEAR_ON,
    SF_CLEAR_SINCE,
    SF_HOLD_ON,
    SF_HOLD_POINT,  # 3
) = range(8)
SF_LANDED = 10
N_SAFETY = 11

_SEVERITY = (0, 1, 1, 2, 3)
_TWO_53 = 1.0 / 9007199254740992.0


# ------------------------------------------------------------------------------------------- the noise


@inline_kernel
def _splitmix(z: np.uint64) -> np.uint64:
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@kernel
def mocap_gauss(seed: int, seq: int, coordinate: int) -> float:
    """A standard normal for coordinate ``coordinate`` (0-5: quadrotor x, y, z, payload x, y, z) of the mocap
    frame ``seq`` of a flight with noise seed ``seed``: a pure function of the three (counter-based)."""
    key = np.uint64(seed) * np.uint64(0x9E3779B97F4A7C15) + np.uint64(seq * 8 + coordinate)
    a = _splitmix(key)
    b = _splitmix(a ^ np.uint64(0xD1B54A32D192ED03))
    u1 = (float(a >> np.uint64(11)) + 1.0) * _TWO_53  # (0, 1]: the logarithm stays finite
    u2 = float(b >> np.uint64(11)) * _TWO_53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@kernel
def wrap_pi(y: float) -> float:
    """``y`` (rad) taken into ``[-pi, pi]``: ``y`` itself when it is already there, else ``y - 2 pi n`` with ``n``
    the nearest integer (half to even) of ``y / 2 pi``. The estimator's angle innovations, in both stations."""
    if abs(y) <= math.pi or not math.isfinite(y):
        return y
    return y - 2.0 * math.pi * np.round(y / (2.0 * math.pi))


@inline_kernel
def in_window(on: float, start: float, length: float, t: float) -> bool:
    """``t`` (s) lies in the window ``[start, start + length)`` that is ``on``."""
    return on != 0.0 and start <= t < start + length


# -------------------------------------------------------------------------------------------- the gate


@kernel
def gate_fresh(gate: np.ndarray) -> None:
    """``GateState()`` in place: nothing accepted yet, no reference, no runs."""
    gate[:] = 0.0
    gate[GT_LAST_T] = math.nan
    gate[GT_ACCEPTED_AT] = -math.inf


@inline_kernel
def _dist(ax: float, ay: float, az: float, b: np.ndarray, o: int) -> float:
    return math.sqrt((ax - b[o]) ** 2 + (ay - b[o + 1]) ** 2 + (az - b[o + 2]) ** 2)


#: ``gate_sample``'s verdicts: accepted, or the reason of ``core.estimation.GateResult`` (``GATE_REASONS``).
GATE_ACCEPTED, GATE_SEQ, GATE_TIME, GATE_JUMP = 0, 1, 2, 3
GATE_REASONS: dict[int, str] = {GATE_SEQ: "seq", GATE_TIME: "time", GATE_JUMP: "jump"}


@kernel
def gate_sample(
    gate: np.ndarray,
    v: np.ndarray,
    seq: int,
    t: float,
    quad: Vec3,
    quad_valid: bool,
    payload: Vec3,
    payload_valid: bool,
    now: float,
) -> tuple[int, bool, bool, bool, bool]:
    """``core.estimation.gate_sample`` on the gate record ``gate`` (updated) for a frame that arrived at
    receiver time ``now`` (s). Returns ``(verdict, payload_valid, restarted, reanchored, payload_reanchored)``:
    ``GATE_*``, and the payload may have been marked untracked as a jump (the ``payload_jump`` note)."""
    max_jump, reanchor = v[V_MAX_JUMP], v[V_REANCHOR]
    restarted = reanchored = payload_reanchored = False
    if gate[GT_HAS_LAST] != 0.0 and now - gate[GT_ACCEPTED_AT] > v[V_RESTART_AFTER]:
        gate_fresh(gate)
        restarted = True
    if gate[GT_HAS_LAST] != 0.0:
        if seq <= gate[GT_LAST_SEQ]:
            return GATE_SEQ, payload_valid, restarted, False, False
        if not t > gate[GT_LAST_T]:
            return GATE_TIME, payload_valid, restarted, False, False
    if quad_valid:
        qx, qy, qz = quad
        if gate[GT_QUAD_REF_ON] != 0.0 and _dist(qx, qy, qz, gate, GT_QUAD_REF) > max_jump * (
            seq - gate[GT_QUAD_REF_SEQ]
        ):
            # A run of samples that agree with each other but not with the reference: re-anchor on them.
            consistent = gate[GT_QUAD_RUN_REF_ON] != 0.0 and _dist(
                qx, qy, qz, gate, GT_QUAD_RUN_REF
            ) <= max_jump * (seq - gate[GT_QUAD_RUN_SEQ])
            run = gate[GT_QUAD_RUN] + 1.0 if consistent else 1.0
            if run < reanchor:
                gate[GT_QUAD_RUN] = run
                gate[GT_QUAD_RUN_REF_ON] = 1.0
                gate[GT_QUAD_RUN_REF], gate[GT_QUAD_RUN_REF + 1], gate[GT_QUAD_RUN_REF + 2] = qx, qy, qz
                gate[GT_QUAD_RUN_SEQ] = seq
                return GATE_JUMP, payload_valid, restarted, False, False
            reanchored = True
        gate[GT_QUAD_REF_ON] = 1.0
        gate[GT_QUAD_REF], gate[GT_QUAD_REF + 1], gate[GT_QUAD_REF + 2] = qx, qy, qz
        gate[GT_QUAD_REF_SEQ] = seq
    payload_run = 0.0
    if payload_valid:
        px, py, pz = payload
        jumped = gate[GT_PAYLOAD_REF_ON] != 0.0 and _dist(px, py, pz, gate, GT_PAYLOAD_REF) > max_jump * (
            seq - gate[GT_PAYLOAD_REF_SEQ]
        )
        if jumped and gate[GT_PAYLOAD_RUN] + 1.0 < reanchor:
            payload_run = gate[GT_PAYLOAD_RUN] + 1.0
            payload_valid = False
        else:
            payload_reanchored = jumped
            gate[GT_PAYLOAD_REF_ON] = 1.0
            gate[GT_PAYLOAD_REF], gate[GT_PAYLOAD_REF + 1], gate[GT_PAYLOAD_REF + 2] = px, py, pz
            gate[GT_PAYLOAD_REF_SEQ] = seq
    gate[GT_HAS_LAST], gate[GT_LAST_SEQ], gate[GT_LAST_T], gate[GT_ACCEPTED_AT] = 1.0, seq, t, now
    gate[GT_PAYLOAD_RUN] = payload_run
    gate[GT_QUAD_RUN], gate[GT_QUAD_RUN_REF_ON], gate[GT_QUAD_RUN_SEQ] = 0.0, 0.0, 0.0
    return GATE_ACCEPTED, payload_valid, restarted, reanchored, payload_reanchored


# --------------------------------------------------------------------------------------- the estimator


@inline_kernel
def _axis_init(e: np.ndarray, o: int, z: float, r: float, v_var: float) -> None:
    e[o], e[o + 1], e[o + 2], e[o + 3], e[o + 4] = z, 0.0, r, 0.0, v_var


@inline_kernel
def _axis_update(e: np.ndarray, o: int, z: float, dt: float, q: float, r: float, wrap: bool) -> None:
    """``core.estimation.axis_update`` in place on the axis at offset ``o``."""
    ax, av, axx, axv, avv = e[o], e[o + 1], e[o + 2], e[o + 3], e[o + 4]
    dt2 = dt * dt
    x = ax + dt * av
    pxx = axx + 2.0 * dt * axv + dt2 * avv + q * dt2 * dt / 3.0
    pxv = axv + dt * avv + 0.5 * q * dt2
    pvv = avv + q * dt
    y = z - x
    if wrap:
        y = wrap_pi(y)
    s = pxx + r
    kx, kv = pxx / s, pxv / s
    e[o], e[o + 1], e[o + 2], e[o + 3], e[o + 4] = (
        x + kx * y,
        av + kv * y,
        (1.0 - kx) * pxx,
        (1.0 - kx) * pxv,
        pvv - kv * pxv,
    )


@kernel
def estimator_update(
    e: np.ndarray,
    v: np.ndarray,
    t: float,
    quad: Vec3,
    payload: Vec3,
    payload_valid: bool,
    cable_length: float,
) -> bool:
    """``core.estimation.estimator_update`` for an accepted frame with the quadrotor tracked, in place on
    ``e``. Returns whether the swing filters took the frame (the payload's age restarts)."""
    r = v[V_POS_NOISE] * v[V_POS_NOISE]
    v_var = v[V_INITIAL_RATE_VAR]
    dt = t - e[ES_T_QUAD]
    if e[ES_QUAD_ON] == 0.0 or not (0.0 < dt <= v[V_REINIT_GAP]):
        for k in range(3):
            _axis_init(e, ES_QUAD + 5 * k, quad[k], r, v_var)
    else:
        for k in range(3):
            _axis_update(e, ES_QUAD + 5 * k, quad[k], dt, v[V_POS_PSD], r, False)
    e[ES_QUAD_ON], e[ES_T_QUAD] = 1.0, t
    if not payload_valid:
        e[ES_SLACK] = 0.0
        return False
    rx, ry, rz = payload[0] - quad[0], payload[1] - quad[1], payload[2] - quad[2]
    n = math.sqrt(rx * rx + ry * ry + rz * rz)
    if not (math.isfinite(n) and n > 1e-6) or n < v[V_MIN_LENGTH_FRACTION] * cable_length:
        return False
    gx, gy, length = math.atan2(rx, -rz), math.asin(max(-1.0, min(1.0, ry / n))), n
    r = 2.0 * (v[V_POS_NOISE] / length) ** 2
    dt = t - e[ES_T_SWING]
    if e[ES_SWING_ON] == 0.0 or not (0.0 < dt <= v[V_REINIT_GAP]):
        smoothed = length if not math.isfinite(e[ES_LENGTH]) or e[ES_SWING_ON] == 0.0 else e[ES_LENGTH]
        _axis_init(e, ES_SWING, gx, r, v_var)
        _axis_init(e, ES_SWING + 5, gy, r, v_var)
    else:
        _axis_update(e, ES_SWING, gx, dt, v[V_SWING_PSD], r, True)
        _axis_update(e, ES_SWING + 5, gy, dt, v[V_SWING_PSD], r, True)
        w = 1.0 - math.exp(-dt / v[V_LENGTH_TAU])
        smoothed = e[ES_LENGTH] + w * (length - e[ES_LENGTH])
    mismatch = abs(smoothed - cable_length) / cable_length
    limit = v[V_LENGTH_TOL] if e[ES_LENGTH_OK] != 0.0 else 0.8 * v[V_LENGTH_TOL]
    e[ES_SWING_ON], e[ES_T_SWING], e[ES_LENGTH] = 1.0, t, smoothed
    e[ES_LENGTH_OK] = 1.0 if mismatch <= limit else 0.0
    e[ES_SLACK] = 1.0 if length < (1.0 - v[V_SLACK_FRACTION]) * cable_length else 0.0
    return True


@kernel
def estimator_restart(e: np.ndarray, quad: bool) -> None:
    """``core.estimation.estimator_restart`` in place: the swing filters (and the position filters if
    ``quad``) start again from the next frame."""
    if quad:
        e[ES_QUAD_ON] = 0.0
    e[ES_SWING_ON] = 0.0


@kernel
def new_estimator() -> np.ndarray:
    """``EstimatorState()``: nothing seen, length NaN, length ok."""
    e = np.zeros(N_ESTIMATOR)
    e[ES_T_QUAD] = e[ES_T_SWING] = e[ES_LENGTH] = math.nan
    e[ES_LENGTH_OK] = 1.0
    return e


@kernel
def measurement(e: np.ndarray, ahead: float, max_ahead: float) -> tuple[bool, Vec5, Vec5]:
    """``core.estimation.measurement``: ``(seen, q, dq)``, the estimate extrapolated ``ahead`` s (clamped to
    ``[0, max_ahead]``); zeros when the quadrotor was never seen (the station's ``ZERO_MEAS``)."""
    if e[ES_QUAD_ON] == 0.0:
        return False, (0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0)
    h = min(max(ahead, 0.0), max_ahead)
    o = ES_QUAD
    if e[ES_SWING_ON] == 0.0:
        gx = gy = dgx = dgy = 0.0
    else:
        s = ES_SWING
        gx, gy, dgx, dgy = e[s] + h * e[s + 1], e[s + 5] + h * e[s + 6], e[s + 1], e[s + 6]
    q = (e[o] + h * e[o + 1], e[o + 5] + h * e[o + 6], e[o + 10] + h * e[o + 11], gx, gy)
    return True, q, (e[o + 1], e[o + 6], e[o + 11], dgx, dgy)


# ---------------------------------------------------------------------------------------- the failsafes


@inline_kernel
def _outside(q: Vec5, v: np.ndarray) -> bool:
    for k in range(3):  # noqa: SIM110 - a loop: numba compiles no generator in any()
        if not (v[V_GEO_MIN + k] <= q[k] <= v[V_GEO_MAX + k]):
            return True
    return False


@tick_kernel
def safety_step(
    sf: np.ndarray, v: np.ndarray, t: float, mocap_age: float, payload_age: float, q: Vec5, ok: bool,
    exempt: bool,
) -> float:  # fmt: skip
    """``core.safety.safety_step`` (no operator, the link up) in place on ``sf``; returns the new mode.
    ``q`` is the estimate (its position and swing are zeros when ``ok``, the estimate finite, is False);
    ``exempt``: the swing limit is not judged (``SafetyInputs.swing_exempt``: the payload rests)."""
    mode = sf[SF_MODE]
    v_on, v_since, violating = sf[SF_VIOLATION_ON], sf[SF_VIOLATION_SINCE], sf[SF_VIOLATING]
    # The demanded mode (``demanded_mode``).
    if mocap_age == math.inf and mode == MODE_IDLE:
        want, v_on, violating = MODE_IDLE, 0.0, 0.0
    elif not mocap_age <= v[V_STALE_LAND]:
        want = MODE_LAND
    elif mocap_age > v[V_STALE_HOLD] or not ok:
        want = MODE_HOLD
    else:
        limit = v[V_SWING_CLEAR] if violating != 0.0 else v[V_SWING_LIMIT]
        swing = 0.0 if exempt else max(abs(q[3]), abs(q[4]))
        if not swing <= limit or _outside(q, v):
            since = v_since if v_on != 0.0 else t
            v_on, v_since, violating = 1.0, since, 1.0
            want = MODE_LAND if t - since >= v[V_VIOLATION_LAND] else MODE_HOLD
        elif payload_age > v[V_PAYLOAD_STALE]:
            want, v_on, violating = MODE_DEGRADED, 0.0, 0.0
        else:
            want, v_on, violating = MODE_TRACK, 0.0, 0.0
    clear = _SEVERITY[int(want)] <= 1
    c_on, c_since = sf[SF_CLEAR_ON], sf[SF_CLEAR_SINCE]
    if clear:
        c_since = c_since if c_on != 0.0 else t
        c_on = 1.0
    else:
        c_on, c_since = 0.0, 0.0
    sf[SF_VIOLATION_ON], sf[SF_VIOLATION_SINCE], sf[SF_VIOLATING] = v_on, v_since, violating
    sf[SF_CLEAR_ON], sf[SF_CLEAR_SINCE] = c_on, c_since
    new = mode
    if want == mode:
        pass
    elif mode in (MODE_IDLE, MODE_TRACK, MODE_DEGRADED) or _SEVERITY[int(want)] > _SEVERITY[int(mode)]:
        new = want
    elif clear and v[V_RESUME_AUTO] != 0.0 and t - c_since >= v[V_RESUME_AFTER]:
        new = want  # resume="confirm" waits for an operator a batch does not have
    sf[SF_MODE] = new
    return new


# ------------------------------------------------------------------------------- the force of the mode


@inline_kernel
def hover_weight(m_q: float, g: float, m_p_nominal: float, m_p_max: float, m_p_hat: float) -> float:
    """``core.loop.hover_weight``: ``(m_q + m_p_hat) g`` N, the estimate clipped to ``[0, m_p_max]``; from
    the supervision record's values (kg, m/s^2), which a flight takes once."""
    m_p = m_p_hat if math.isfinite(m_p_hat) else m_p_nominal
    m_p = min(max(m_p, 0.0), m_p_max)
    return (m_q + m_p) * g


@tick_kernel
def hold_or_land_force(
    sf: np.ndarray, v: np.ndarray, mode: float, q: Vec5, dq: Vec5, known: bool, weight: float, dt: float
) -> Vec3:
    """The force (N, world) of ``hold`` or ``land`` (``core.loop``: closed loop about the hold point while the
    position is ``known``, else open loop), updating the hold point and touch-down in ``sf``."""
    landing = mode == MODE_LAND
    # The heavier of the estimate and the configured payload: an early, low estimate must not sink it.
    nominal = v[V_M_P_NOMINAL]
    held = max(weight, hover_weight(v[V_M_Q], v[V_G], nominal, v[V_M_P_MAX], nominal))
    if not known:
        if sf[SF_LANDED] != 0.0:
            return 0.0, 0.0, 0.0
        return 0.0, 0.0, held if not landing else v[V_LAND_FRACTION] * held
    if sf[SF_HOLD_ON] == 0.0:  # where the vehicle is when hold or land begins
        sf[SF_HOLD_ON], sf[SF_LANDED] = 1.0, 0.0
        sf[SF_HOLD_POINT], sf[SF_HOLD_POINT + 1], sf[SF_HOLD_POINT + 2] = q[0], q[1], q[2]
    if landing and sf[SF_LANDED] == 0.0:  # ``land_setpoint``
        step = v[V_LAND_SPEED] * (dt if math.isfinite(dt) and dt > 0.0 else 0.0)
        z_sp = max(v[V_GROUND_Z], sf[SF_HOLD_POINT + 2] - step)
        z = q[2]
        down = z - v[V_GROUND_Z] <= 0.05 or (z - z_sp >= 0.25 and abs(dq[2]) < 0.05)
        sf[SF_HOLD_POINT + 2], sf[SF_LANDED] = z_sp, 1.0 if down else 0.0
    if sf[SF_LANDED] != 0.0:
        return 0.0, 0.0, 0.0
    g = v[V_G]
    m = held / g
    kp, kd, c, length = v[V_HOLD_KP], v[V_HOLD_KD], v[V_SWING_DAMPING], v[V_CABLE_LENGTH]
    hx, hy, hz = sf[SF_HOLD_POINT], sf[SF_HOLD_POINT + 1], sf[SF_HOLD_POINT + 2]
    ax = kp * (hx - q[0]) - kd * dq[0] + c * length * dq[3]
    ay = kp * (hy - q[1]) - kd * dq[1] + c * length * dq[4]
    az = kd * (-v[V_LAND_SPEED] - dq[2]) if landing else kp * (hz - q[2]) - kd * dq[2]
    fx, fy, fz = m * ax, m * ay, held + m * az
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        return 0.0, 0.0, held
    return fx, fy, fz


@inline_kernel
def command_limit(
    fx: float, fy: float, fz: float, tan_tilt_max: float, force_max: float, hover_force: float
) -> tuple[Vec3, bool]:
    """``core.command.limit_force``: the force (N, world) the vehicle can produce, vertical first, and whether
    a limit acted; a non-finite force gives the hover force of the command limits. From the supervision
    record, taken once a flight: ``tan(V_CMD_TILT_MAX)``, ``V_CMD_FORCE_MAX`` and ``V_TOTAL_MASS V_G`` (N)."""
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        return (0.0, 0.0, hover_force), True
    lx, ly, lz, changed = limit_force_tan(fx, fy, fz, tan_tilt_max, 0.0, force_max)
    return (lx, ly, lz), changed
