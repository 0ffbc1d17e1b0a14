"""The phases of a mission, compiled: ``core.phases.phase_step`` and ``phase_force`` on flat records.

``core/phases.py`` is the readable reference; this is its twin for the compiled station
(``core.kernels.station_flight``), held equal tick for tick by ``tests/test_engine_mission.py``. Records:

* the mission record ``M_*`` (``core.mission_record.mission_record`` packs it): the phase limits of
  ``core.phases.PhaseConfig`` (``PC_*``), the take-off (hover point, ``at_s``), the set-down point, and per
  leg (``N_LEG`` entries from ``M_LEGS + N_LEG * k``) its target, ``hold_s``, speed and the full gains row
  in force from its start (the leg's changes applied to the gains before it);
* the phase state ``PS_*`` (``core.phases.PhaseState``; the ``*_ON`` flags stand for "not None").

Phases are the station's mode codes (``core.kernels.supervision.MODE_*``). What a phase asks of a tick is
returned as ``(phase, law, setpoint, velocity, leg, leg_started, loaded)`` with ``law`` one of ``LAW_*``.
Positions in m (world, z up), velocities in m/s, angles in rad, forces in N, times in s.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.jit import inline_kernel, kernel
from core.kernels.layout import N_GAINS
from core.kernels.supervision import (
    MODE_GROUND,
    MODE_LANDING,
    MODE_LIFT,
    MODE_OFFSET,
    MODE_SETDOWN,
    MODE_TAKEOFF,
    MODE_TRACK,
)

Vec3 = tuple[float, float, float]

# The phase limits (``core.phases.PhaseConfig``, same order).
(
    PC_GROUND_Z,
    PC_L,
    PC_M_Q,
    PC_M_P,
    PC_G,
    PC_CLIMB,
    PC_LIFT_MPS,
    PC_DESCEND,
    PC_FINAL_MPS,
    PC_FINAL_HEIGHT,
    PC_LIFT_SWING,
    PC_TAUT,
    PC_LIFT_MARGIN,
    PC_REST_M,
    PC_REST_S,
    PC_CLEARANCE,
    PC_OFFSET,
    PC_TOUCHDOWN_SPEED,
    PC_TOUCHDOWN_S,
    PC_ARRIVE,
    PC_SPEED_TAU,
    PC_KP,
    PC_KD,
    PC_SWING_DAMPING,
) = range(24)
N_PHASE_CONFIG = 24
# The mission, after the phase limits.
M_TAKEOFF_ON = N_PHASE_CONFIG  # 1.0: the flight starts on the floor
M_HOVER = M_TAKEOFF_ON + 1  # 3: where the lift ends (m)
M_AT_S = M_HOVER + 3  # s, the take-off's flight time
M_SETDOWN_ON = M_AT_S + 1  # 1.0: the payload is set down after the legs
M_POINT = M_SETDOWN_ON + 1  # 2: the set-down point (m)
M_N_LEGS = M_POINT + 2
M_LEGS = M_N_LEGS + 1  # the legs, N_LEG entries each
L_TARGET, L_HOLD, L_SPEED_ON, L_SPEED, L_GAINS = 0, 3, 4, 5, 6  # within a leg; L_GAINS: N_GAINS entries
N_LEG = L_GAINS + N_GAINS

# The phase state (``core.phases.PhaseState``).
(
    PS_PHASE,
    PS_SINCE,
    PS_STEP,
    PS_LEG,
    PS_LEG_SINCE,
    PS_SP_ON,
    PS_SP,  # 3
) = range(7)
PS_FROM_ON, PS_FROM = 9, 10  # 3
PS_HOLD_ON, PS_HOLD_SINCE, PS_HOME_ON, PS_HOME = 13, 14, 15, 16  # PS_HOME: 3
PS_DONE, PS_FORCE_Z, PS_VZ = 19, 20, 21
N_PHASE_STATE = 22

LAW_ZERO, LAW_LAW, LAW_POSITION = 0, 1, 2
_ZERO3 = (0.0, 0.0, 0.0)


def leg_offset(k: int) -> int:
    """Where leg ``k`` (0-based) starts in the mission record."""
    return M_LEGS + N_LEG * k


@inline_kernel
def leg_at(k: int) -> int:
    """``leg_offset`` in a kernel."""
    return M_LEGS + N_LEG * k


@kernel
def initial_phase_state(m: np.ndarray) -> np.ndarray:
    """``core.phases.initial_phase_state``: on the floor before a take-off, else the first leg's ``track``."""
    ps = np.zeros(N_PHASE_STATE)
    ps[PS_PHASE] = MODE_GROUND if m[M_TAKEOFF_ON] != 0.0 else MODE_TRACK
    ps[PS_FORCE_Z] = math.nan
    return ps


@inline_kernel
def _get3(a: np.ndarray, o: int) -> Vec3:
    return a[o], a[o + 1], a[o + 2]


@inline_kernel
def _set3(a: np.ndarray, o: int, v: Vec3) -> None:
    a[o], a[o + 1], a[o + 2] = v[0], v[1], v[2]


@inline_kernel
def _norm3(x: float, y: float, z: float) -> float:
    return math.sqrt(x * x + y * y + z * z)


@inline_kernel
def _toward(sp: Vec3, goal: Vec3, speed: float, dt: float) -> tuple[Vec3, Vec3, bool]:
    """``core.phases._toward``: the new setpoint, its velocity and arrival."""
    dx, dy, dz = goal[0] - sp[0], goal[1] - sp[1], goal[2] - sp[2]
    dist = math.sqrt(dx * dx + dy * dy + dz * dz)
    step = speed * dt
    if dist <= step or dist == 0.0:
        return goal, _ZERO3, True
    k = step / dist
    v = speed / dist
    return (sp[0] + k * dx, sp[1] + k * dy, sp[2] + k * dz), (v * dx, v * dy, v * dz), False


@inline_kernel
def _near(a: Vec3, b: Vec3, tol: float) -> bool:
    return _norm3(a[0] - b[0], a[1] - b[1], a[2] - b[2]) <= tol


@kernel
def payload_resting(m: np.ndarray, q: Vec3, p: Vec3) -> bool:
    """``core.phases.payload_resting``: the payload ``p`` lies on the floor on a slack cable from ``q``."""
    d = math.sqrt((p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2 + (p[2] - q[2]) ** 2)
    return math.isfinite(d) and p[2] - m[PC_GROUND_Z] <= m[PC_REST_M] and d < m[PC_TAUT] * m[PC_L]


@inline_kernel
def _enter(ps: np.ndarray, phase: float, t: float, sp: Vec3) -> None:
    ps[PS_PHASE], ps[PS_SINCE], ps[PS_STEP], ps[PS_HOLD_ON] = phase, t, 0.0, 0.0
    ps[PS_SP_ON] = 1.0
    _set3(ps, PS_SP, sp)


@inline_kernel
def _held(ps: np.ndarray, condition: bool, t: float, needed_s: float) -> bool:
    if not condition:
        ps[PS_HOLD_ON] = 0.0
        return False
    if ps[PS_HOLD_ON] == 0.0:
        ps[PS_HOLD_ON], ps[PS_HOLD_SINCE] = 1.0, t
    return t - ps[PS_HOLD_SINCE] >= needed_s - 1e-9


@inline_kernel
def _start_leg(
    m: np.ndarray, ps: np.ndarray, t: float, index: int, start: Vec3
) -> tuple[float, int, Vec3, Vec3, int, bool, bool]:
    """``core.phases._start_leg``: begin leg ``index`` (0-based) from ``start``."""
    o = leg_at(index)
    target = _get3(m, o + L_TARGET) if m[o + L_SPEED_ON] == 0.0 else start
    if ps[PS_PHASE] != MODE_TRACK:
        ps[PS_SINCE] = t
    ps[PS_PHASE], ps[PS_STEP], ps[PS_LEG], ps[PS_LEG_SINCE] = MODE_TRACK, 0.0, index + 1, t
    ps[PS_SP_ON], ps[PS_FROM_ON], ps[PS_HOLD_ON] = 1.0, 1.0, 0.0
    _set3(ps, PS_SP, target)
    _set3(ps, PS_FROM, start)
    return MODE_TRACK, LAW_LAW, target, _ZERO3, index + 1, True, True


@kernel
def phase_step(
    m: np.ndarray, ps: np.ndarray, t: float, q: tuple[float, float, float, float, float],
    dq: tuple[float, float, float, float, float], payload: Vec3, force_z: float, dt: float, resumed: bool,
) -> tuple[float, int, Vec3, Vec3, int, bool, bool]:  # fmt: skip
    """``core.phases.phase_step`` in place on ``ps`` at loop time ``t`` (s), the estimate ``q``, ``dq``, the
    payload's measured position ``payload`` (NaN: not tracked), the last vertical force ``force_z`` (N).
    No operator in a compiled flight: the take-off is the mission's ``at_s`` after the first tick, and
    ``core.phases``' operator legs and set-down (``legs``, ``setdown``) never come."""
    pos = (q[0], q[1], q[2])
    vel = (dq[0], dq[1], dq[2])
    if ps[PS_HOME_ON] == 0.0:  # the first tick: a take-off's at_s counts from here
        ps[PS_HOME_ON], ps[PS_SINCE] = 1.0, t
        _set3(ps, PS_HOME, pos)
    phase = ps[PS_PHASE]
    if phase == MODE_LANDING:  # the land detector's smoothed vertical speed
        w = min(1.0, dt / m[PC_SPEED_TAU]) if dt > 0.0 else 0.0
        ps[PS_VZ] = ps[PS_VZ] + w * (vel[2] - ps[PS_VZ])
    if resumed or ps[PS_SP_ON] == 0.0:
        ps[PS_SP_ON] = 1.0
        _set3(ps, PS_SP, pos)
    sp = _get3(ps, PS_SP)
    l = m[PC_L]
    payload_known = math.isfinite(payload[0]) and math.isfinite(payload[1]) and math.isfinite(payload[2])
    d = math.sqrt((payload[0] - pos[0]) ** 2 + (payload[1] - pos[1]) ** 2 + (payload[2] - pos[2]) ** 2)
    resting = payload_resting(m, pos, payload)
    taut = math.isfinite(d) and d >= m[PC_TAUT] * l
    loaded = not resting or taut
    floor = m[PC_GROUND_Z]
    swing = max(abs(q[3]), abs(q[4]))
    climb, arrive = m[PC_CLIMB], m[PC_ARRIVE]

    if phase == MODE_GROUND:
        wants = m[M_TAKEOFF_ON] != 0.0 and ps[PS_DONE] == 0.0 and t - ps[PS_SINCE] >= m[M_AT_S] - 1e-9
        if wants:
            _enter(ps, MODE_TAKEOFF, t, pos)
            return MODE_TAKEOFF, LAW_POSITION, pos, _ZERO3, 0, False, False
        return MODE_GROUND, LAW_ZERO, pos, _ZERO3, 0, False, False

    if phase == MODE_TAKEOFF:
        if not payload_known:  # nothing to take off to: hold the setpoint
            return MODE_TAKEOFF, LAW_POSITION, sp, _ZERO3, 0, False, loaded
        z_c = payload[2] + m[PC_CLEARANCE] * l
        if ps[PS_STEP] == 0.0:
            sp, v, arrived = _toward(sp, (sp[0], sp[1], z_c), climb, dt)
            _set3(ps, PS_SP, sp)
            ps[PS_STEP] = 1.0 if arrived and abs(pos[2] - z_c) < arrive else 0.0
            return MODE_TAKEOFF, LAW_POSITION, sp, v, 0, False, loaded
        sp, v, arrived = _toward(sp, (payload[0], payload[1], z_c), climb, dt)
        over = math.hypot(pos[0] - payload[0], pos[1] - payload[1]) < arrive
        slow = math.hypot(vel[0], vel[1]) < 0.1
        if arrived and over and slow:
            _enter(ps, MODE_LIFT, t, sp)
            return MODE_LIFT, LAW_POSITION, sp, _ZERO3, 0, False, loaded
        _set3(ps, PS_SP, sp)
        return MODE_TAKEOFF, LAW_POSITION, sp, v, 0, False, loaded

    if phase == MODE_LIFT:
        hover = _get3(m, M_HOVER) if m[M_TAKEOFF_ON] != 0.0 else sp
        if ps[PS_STEP] == 0.0:  # climb slowly until the payload leaves the floor
            if taut and payload_known and payload[2] - floor >= m[PC_LIFT_MARGIN]:
                ps[PS_STEP] = 1.0
                _set3(ps, PS_SP, sp)
                return MODE_LIFT, LAW_POSITION, sp, _ZERO3, 0, False, True
            sp, v, _ = _toward(sp, (sp[0], sp[1], floor + 1.3 * l), m[PC_LIFT_MPS], dt)
            _set3(ps, PS_SP, sp)
            return MODE_LIFT, LAW_POSITION, sp, v, 0, False, loaded
        if ps[PS_STEP] == 1.0:  # hover until the swing settles
            if swing < m[PC_LIFT_SWING]:
                ps[PS_STEP] = 2.0
            return MODE_LIFT, LAW_POSITION, sp, _ZERO3, 0, False, True
        sp, v, arrived = _toward(sp, hover, climb, dt)
        _set3(ps, PS_SP, sp)
        if arrived and _near(pos, hover, 2.0 * arrive) and swing < m[PC_LIFT_SWING]:
            return _start_leg(m, ps, t, 0, hover)
        return MODE_LIFT, LAW_POSITION, sp, v, 0, False, True

    if phase == MODE_TRACK:
        done = ps[PS_DONE] != 0.0
        leg = int(ps[PS_LEG])
        if leg == 0 and not done:  # the first tick of a mission without a take-off
            return _start_leg(m, ps, t, 0, pos)
        if done:
            return MODE_TRACK, LAW_LAW, sp, _ZERO3, 0, False, True
        o = leg_at(leg - 1)
        leg_target = _get3(m, o + L_TARGET)
        target = leg_target
        if m[o + L_SPEED_ON] != 0.0:
            start = _get3(ps, PS_FROM) if ps[PS_FROM_ON] != 0.0 else pos
            travelled = m[o + L_SPEED] * (t - ps[PS_LEG_SINCE])
            target, _, _ = _toward(start, leg_target, 1.0, travelled)
        if t - ps[PS_LEG_SINCE] >= m[o + L_HOLD] - 1e-9:
            if leg < int(m[M_N_LEGS]):
                return _start_leg(m, ps, t, leg, leg_target)
            if m[M_SETDOWN_ON] != 0.0:
                _enter(ps, MODE_SETDOWN, t, pos)
                ps[PS_LEG] = 0.0
                return MODE_SETDOWN, LAW_POSITION, pos, _ZERO3, 0, False, True
            ps[PS_DONE], ps[PS_LEG], ps[PS_SP_ON] = 1.0, 0.0, 1.0
            _set3(ps, PS_SP, leg_target)
            return MODE_TRACK, LAW_LAW, leg_target, _ZERO3, 0, False, True
        _set3(ps, PS_SP, target)
        return MODE_TRACK, LAW_LAW, target, _ZERO3, leg, False, True

    if phase == MODE_SETDOWN:
        point = (m[M_POINT], m[M_POINT + 1]) if m[M_SETDOWN_ON] != 0.0 else (pos[0], pos[1])
        if ps[PS_STEP] == 0.0:  # over the set-down point at the present height
            goal = (point[0], point[1], sp[2])
            sp, v, arrived = _toward(sp, goal, climb, dt)
            _set3(ps, PS_SP, sp)
            if arrived and _near(pos, goal, 2.0 * arrive) and swing < m[PC_LIFT_SWING]:
                ps[PS_STEP] = 1.0
            return MODE_SETDOWN, LAW_POSITION, sp, v, 0, False, True
        height = payload[2] - floor if payload_known else pos[2] - l - floor
        speed = m[PC_FINAL_MPS] if height < m[PC_FINAL_HEIGHT] else m[PC_DESCEND]
        sp, v, _ = _toward(sp, (point[0], point[1], floor - 0.1), speed, dt)
        _set3(ps, PS_SP, sp)
        light = force_z < (m[PC_M_Q] + 0.5 * m[PC_M_P]) * m[PC_G] and payload_known and height < 0.1
        if _held(ps, resting or light, t, m[PC_REST_S]):
            _enter(ps, MODE_OFFSET, t, pos)
            return MODE_OFFSET, LAW_POSITION, pos, _ZERO3, 0, False, False
        return MODE_SETDOWN, LAW_POSITION, sp, v, 0, False, True

    if phase == MODE_OFFSET:
        ref = payload if payload_known else (sp[0], sp[1], floor)
        z_off = floor + m[PC_OFFSET] * l
        if ps[PS_STEP] == 0.0:
            sp, v, arrived = _toward(sp, (sp[0], sp[1], z_off), m[PC_DESCEND], dt)
            _set3(ps, PS_SP, sp)
            ps[PS_STEP] = 1.0 if arrived and abs(pos[2] - z_off) < arrive else 0.0
            return MODE_OFFSET, LAW_POSITION, sp, v, 0, False, loaded
        home = _get3(ps, PS_HOME) if ps[PS_HOME_ON] != 0.0 else (ref[0] - 1.0, ref[1], floor)
        hx, hy = home[0] - ref[0], home[1] - ref[1]
        n = math.hypot(hx, hy)
        ux, uy = (hx / n, hy / n) if n > 0.1 else (-1.0, 0.0)
        r = m[PC_OFFSET] * l
        if ps[PS_STEP] == 1.0:  # the retreat point, fixed once
            ps[PS_STEP], ps[PS_FROM_ON] = 2.0, 1.0
            _set3(ps, PS_FROM, (ref[0] + r * ux, ref[1] + r * uy, z_off))
        goal = _get3(ps, PS_FROM) if ps[PS_FROM_ON] != 0.0 else sp
        sp, v, arrived = _toward(sp, goal, climb, dt)
        _set3(ps, PS_SP, sp)
        if arrived and _near(pos, goal, 2.0 * arrive):
            _enter(ps, MODE_LANDING, t, sp)
            ps[PS_FROM_ON] = 0.0
            return MODE_LANDING, LAW_POSITION, sp, _ZERO3, 0, False, loaded
        return MODE_OFFSET, LAW_POSITION, sp, v, 0, False, loaded

    # landing: the setpoint goes on below the floor at the final speed (``core.phases``)
    height = pos[2] - floor
    speed = m[PC_FINAL_MPS] if height < m[PC_FINAL_HEIGHT] else m[PC_DESCEND]
    sp, v, _ = _toward(sp, (sp[0], sp[1], floor - 0.5), speed, dt)
    _set3(ps, PS_SP, sp)
    still = abs(ps[PS_VZ]) < m[PC_TOUCHDOWN_SPEED] and height < 0.1
    if _held(ps, still, t, m[PC_TOUCHDOWN_S]):
        _enter(ps, MODE_GROUND, t, pos)
        ps[PS_DONE] = 1.0
        return MODE_GROUND, LAW_ZERO, pos, _ZERO3, 0, False, False
    return MODE_LANDING, LAW_POSITION, sp, v, 0, False, loaded


@kernel
def phase_force(
    m: np.ndarray, sp: Vec3, vs: Vec3, loaded: bool, q: tuple[float, float, float, float, float],
    dq: tuple[float, float, float, float, float],
) -> Vec3:  # fmt: skip
    """``core.phases.phase_force``: the position law about ``sp`` with the feed-forward ``vs`` (N, world)."""
    mass = m[PC_M_Q] + (m[PC_M_P] if loaded else 0.0)
    kp, kd = m[PC_KP], m[PC_KD]
    c = m[PC_SWING_DAMPING] * m[PC_L] if loaded else 0.0
    ax = kp * (sp[0] - q[0]) + kd * (vs[0] - dq[0]) + c * dq[3]
    ay = kp * (sp[1] - q[1]) + kd * (vs[1] - dq[1]) + c * dq[4]
    az = kp * (sp[2] - q[2]) + kd * (vs[2] - dq[2])
    fx, fy, fz = mass * ax, mass * ay, mass * (m[PC_G] + az)
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        return 0.0, 0.0, mass * m[PC_G]
    return fx, fy, fz
