"""The loop state of the compiled flights, in one flat float64 record: what makes them resumable.

``core.kernels.flight.fly`` and ``core.kernels.station_flight.fly_supervised`` read every value
their tick loop carries from one tick to the next out of a state record at their start (the plant, its
clock and disturbance, the mocap queue, the gate, the estimator, the failsafes, the law's estimates, the
mission's phases, the metric accumulators and counters, the tick index) and write it back when they
return. A flight flown in one call and one flown in many (each until its record buffer is full) therefore
fly the very same ticks, bit for bit, and a long flight's log can be written chunk by chunk in bounded
memory (``core.compiled_flight.CompiledFlight``).

The layout, by the named offsets below (integers and flags as floats, exact below 2^53): first the part both
flights carry (``FS_*``, ``N_FLIGHT_STATE`` values: all of the plain flight's), then the supervised flight's
own (``ST_*``), ending in its queue of mocap frames in flight (``queue_capacity`` rows of ``N_FRAME``).
The wind both fly through is drawn once per flight (``flight_wind``), not carried: it is an input.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.integrate import State10
from core.kernels.jit import inline_kernel, kernel
from core.kernels.layout import (
    N_AXES,
    N_GAINS,
    S_CONTROL_RATE,
    S_DIST_ON,
    S_DQ0,
    S_DURATION,
    S_EST0,
    S_Q0,
    S_RICH,
    S_SEED,
    S_TARGET,
    S_WIND,
    S_XH0,
    S_XH0_ON,
    S_YAW,
)
from core.kernels.metrics import N_ACCUMULATORS
from core.kernels.mission import M_LEGS, M_N_LEGS, N_PHASE_STATE, initial_phase_state
from core.kernels.mission_tick import N_RUN
from core.kernels.quat import level_attitude
from core.kernels.slack import N_HYBRID, hybrid_coordinates
from core.kernels.supervision import (
    MODE_IDLE,
    N_ESTIMATOR,
    N_GATE,
    N_SAFETY,
    SF_MODE,
    V_LATENCY,
    gate_fresh,
    new_estimator,
)
from core.kernels.wind import N_WIND, wind_series

#: The rate the wind is drawn at (Hz), as ``core.wind.WIND_RATE``.
WIND_RATE = 100.0
N_ACC = N_AXES * N_ACCUMULATORS

# Both flights.
FS_I = 0  # the index of the next control tick to fly
FS_DONE = 1  # 1.0 once the flight has ended and its summary is written
FS_X = 2  # 10: the plant's coordinates q (m, m, m, rad, rad) and dq (m/s, rad/s), world frame
FS_XH = FS_X + 10  # N_HYBRID: the richer plant's state (``core.kernels.slack``)
FS_ATTITUDE = FS_XH + N_HYBRID  # 4: the attitude-lag plant's attitude (quaternion w, x, y, z; body to world)
FS_EST = FS_ATTITUDE + 4  # 4: the adaptive law's estimates (kg, N s/m x3)
FS_ACC = FS_EST + 4  # N_ACC: the metric accumulators (``core.kernels.metrics``), row-major per axis
(
    FS_KICKED,  # 1.0 once the scenario's disturbance fell (or when there is none)
    FS_OK,
    FS_MAX_SWING,  # deg
    FS_DIVERGED_AT,  # s, NaN: not (yet)
    FS_MAX_TILT,  # rad
    FS_MIN_TILT_COS,  # the plain flight's smallest cosine of the commanded tilt
    FS_AT_LIMIT_TICKS,
    FS_SLACK_TICKS,
    FS_MP_FINAL,  # kg, the last finite payload-mass estimate
    FS_T_END,  # s, the flight time of the metrics' last tick (written when the flight ends)
) = range(FS_ACC + N_ACC, FS_ACC + N_ACC + 10)
N_FLIGHT_STATE = FS_T_END + 1

# The supervised flight's own.
(
    ST_ACTIVE,  # 1.0 once the plant left its stand
    ST_STEPS,  # control periods the plant flew
    ST_T_PLANT,  # s, the plant's clock
    ST_HEAD,  # the queue's first frame
    ST_QUEUED,  # frames in the queue
    ST_SEQ,  # the last frame's sequence number
    ST_LAST_QUAD,  # s, receiver time of the last accepted quadrotor position (-inf: none)
    ST_LAST_PAYLOAD,  # s, likewise of the payload's
    ST_LAST_TICK,  # s, the station's last tick (-inf: none)
    ST_STARTED,  # 1.0 once the record started (the first accepted frame)
    ST_FLIGHT_T0,  # s, station time of the flight's t = 0
    ST_START,  # the tick index of the record's first row (-1: not started)
    ST_T_END,  # s, flight time of the planned last tick
    ST_TAIL_START,  # s, where the metrics' tail starts
    ST_ROWS,  # rows recorded so far
    ST_SANITIZED,  # ticks whose law force was replaced by the hold force
    ST_DONE_AT,  # the tick index the mission was done at (-1: not done)
    ST_T_LAST,  # s, the last recorded tick's flight time
    ST_OUT_MODE,  # the last tick's mode (``MODE_*``)
) = range(N_FLIGHT_STATE, N_FLIGHT_STATE + 19)
ST_TARGET = ST_OUT_MODE + 1  # 3: the target (m, world), which a mission moves
ST_P_MEAS = ST_TARGET + 3  # 3: the payload position the phases measure (m, world)
ST_GATE = ST_P_MEAS + 3  # N_GATE
ST_ESTIMATOR = ST_GATE + N_GATE  # N_ESTIMATOR
ST_SAFETY = ST_ESTIMATOR + N_ESTIMATOR  # N_SAFETY
ST_LAW_GAINS = ST_SAFETY + N_SAFETY  # N_GAINS: the gains the law flies (a mission's leg sets its own)
ST_PHASE = ST_LAW_GAINS + N_GAINS  # N_PHASE_STATE: the mission's phases
ST_RUN = ST_PHASE + N_PHASE_STATE  # N_RUN: the running leg
ST_LEG_ACC = ST_RUN + N_RUN  # N_ACC: the running leg's metric accumulators
ST_QUEUE = ST_LEG_ACC + N_ACC  # queue_capacity rows of N_FRAME: the mocap frames in flight
N_STATION_STATE = ST_QUEUE

# A queued frame: arrival (s), sender time (s), seq, quadrotor x, y, z, payload x, y, z (m), payload valid.
F_ARRIVAL, F_T, F_SEQ, F_QUAD, F_PAYLOAD, F_PAYLOAD_VALID = 0, 1, 2, 3, 6, 9
N_FRAME = 10


@inline_kernel
def get3(a: np.ndarray, o: int) -> tuple[float, float, float]:
    """``a[o : o + 3]`` as a tuple."""
    return a[o], a[o + 1], a[o + 2]


@inline_kernel
def get4(a: np.ndarray, o: int) -> tuple[float, float, float, float]:
    """``a[o : o + 4]`` as a tuple."""
    return a[o], a[o + 1], a[o + 2], a[o + 3]


@inline_kernel
def get10(a: np.ndarray, o: int) -> State10:
    """``a[o : o + 10]`` as a tuple."""
    return a[o], a[o + 1], a[o + 2], a[o + 3], a[o + 4], a[o + 5], a[o + 6], a[o + 7], a[o + 8], a[o + 9]


@inline_kernel
def put(a: np.ndarray, o: int, values: tuple[float, ...]) -> None:
    """``a[o : o + len(values)] = values``."""
    for k in range(len(values)):
        a[o + k] = values[k]


@inline_kernel
def get_checks(s: np.ndarray) -> tuple[bool, int, int, float, float, float, float, float]:
    """The verdict and extremes the record keeps (``core.kernels.station_tick.Checks``) from ``s``."""
    return (
        s[FS_OK] != 0.0,
        int(s[FS_SLACK_TICKS]),
        int(s[FS_AT_LIMIT_TICKS]),
        s[FS_MAX_SWING],
        s[FS_DIVERGED_AT],
        s[FS_MAX_TILT],
        s[FS_MIN_TILT_COS],
        s[FS_MP_FINAL],
    )


@inline_kernel
def put_checks(s: np.ndarray, checks: tuple[bool, int, int, float, float, float, float, float]) -> None:
    """``get_checks`` back into ``s``."""
    ok, slack_ticks, at_limit_ticks, max_swing, diverged_at, max_tilt, min_tilt_cos, mp_final = checks
    s[FS_OK], s[FS_SLACK_TICKS], s[FS_AT_LIMIT_TICKS] = 1.0 if ok else 0.0, slack_ticks, at_limit_ticks
    s[FS_MAX_SWING], s[FS_DIVERGED_AT], s[FS_MAX_TILT] = max_swing, diverged_at, max_tilt
    s[FS_MIN_TILT_COS], s[FS_MP_FINAL] = min_tilt_cos, mp_final


@kernel
def flight_wind(setup: np.ndarray) -> np.ndarray:
    """The wind of a flight of ``setup`` (``S_*``): the richer plant's series at ``WIND_RATE`` over its whole
    duration (m/s, world; ``core.kernels.wind``), drawn once; one row of zeros for the paper's plant."""
    if setup[S_RICH] == 0.0:
        return np.zeros((1, 3))
    wind_dt = 1.0 / WIND_RATE
    n_wind = int(setup[S_DURATION] / wind_dt) + 2
    return wind_series(setup[S_WIND : S_WIND + N_WIND], int(setup[S_SEED]), n_wind, wind_dt)


@kernel
def new_flight_state(setup: np.ndarray, size: int) -> np.ndarray:
    """A state record of ``size`` values (at least ``N_FLIGHT_STATE``) at the start of a flight of ``setup``:
    the plant at its start (the hybrid state of ``core.cable.floor_start`` over a floor), the law's
    estimates at ``S_EST0``, nothing counted yet."""
    s = np.zeros(size)
    for j in range(5):
        s[FS_X + j] = setup[S_Q0 + j]
        s[FS_X + 5 + j] = setup[S_DQ0 + j]
    for j in range(10):
        s[FS_XH + j] = s[FS_X + j]
    if setup[S_RICH] != 0.0 and setup[S_XH0_ON] != 0.0:
        for j in range(N_HYBRID):
            s[FS_XH + j] = setup[S_XH0 + j]
        put(s, FS_X, hybrid_coordinates(s[FS_XH : FS_XH + N_HYBRID]))
    put(s, FS_ATTITUDE, level_attitude(setup[S_YAW]))
    put(s, FS_EST, get4(setup, S_EST0))
    s[FS_KICKED] = 1.0 if setup[S_DIST_ON] == 0.0 else 0.0
    s[FS_OK] = 1.0
    s[FS_DIVERGED_AT] = math.nan
    s[FS_MIN_TILT_COS] = 1.0
    s[FS_MP_FINAL] = math.nan
    return s


@kernel
def queue_capacity(setup: np.ndarray, sup: np.ndarray) -> int:
    """Frames the mocap can have in flight at once: its latency's worth of control ticks, and a margin."""
    return int(sup[V_LATENCY] * setup[S_CONTROL_RATE]) + 4


@kernel
def new_station_state(
    setup: np.ndarray, gains: np.ndarray, sup: np.ndarray, mission: np.ndarray
) -> np.ndarray:
    """The state record at the start of a supervised flight of ``setup``, ``gains``, the supervision ``sup``
    (``core.kernels.supervision.V_*``) and ``mission`` (``core.kernels.mission.M_*``; empty: none): the
    plant on its stand, no frame in flight, a fresh gate and estimator, the failsafes idle, no record yet."""
    s = new_flight_state(setup, N_STATION_STATE + queue_capacity(setup, sup) * N_FRAME)
    for name in (ST_LAST_QUAD, ST_LAST_PAYLOAD, ST_LAST_TICK):
        s[name] = -math.inf
    s[ST_FLIGHT_T0] = math.nan
    s[ST_START] = -1.0
    s[ST_DONE_AT] = -1.0
    s[ST_OUT_MODE] = MODE_IDLE
    put(s, ST_TARGET, get3(setup, S_TARGET))
    put(s, ST_P_MEAS, (math.nan, math.nan, math.nan))
    gate_fresh(s[ST_GATE : ST_GATE + N_GATE])
    s[ST_ESTIMATOR : ST_ESTIMATOR + N_ESTIMATOR] = new_estimator()
    s[ST_SAFETY + SF_MODE] = MODE_IDLE
    s[ST_LAW_GAINS : ST_LAW_GAINS + N_GAINS] = gains
    if mission.shape[0] > M_LEGS and mission[M_N_LEGS] > 0.0:
        s[ST_PHASE : ST_PHASE + N_PHASE_STATE] = initial_phase_state(mission)
    return s
