"""The simulated plant's side of one control tick, compiled: shared by the engine's two flight loops.

``plant_inputs`` turns the force the station or the law commands (N, world, z up) into what the plant does
with it at plant time ``t`` (s): the force applied now (none during a thrust cut), the attitude setpoint and
thrust of the attitude-lag plant, the cable tension (N) and whether the cable is (hybrid) or would be (rigid)
slack. ``rigid_advance`` or ``rich_advance`` then flies the plant over one control period (RK4 substeps at
the physics rate).
The plain flight (``core.kernels.flight``) and the supervised one (``core.kernels.station_flight``) call
both in the same order, so a plant flies the same whichever loop commands it.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.attitude import attitude_from_force
from core.kernels.integrate import (
    State10,
    Trig4,
    attitude_lag_advance,
    lag_force,
    lag_geodesic,
    payload_advance_from,
    state_accelerations,
    swing_trig,
)
from core.kernels.jit import inline_kernel, kernel
from core.kernels.layout import (
    P_C_P,
    P_CABLE_E,
    S_ATTITUDE_TAU,
    S_CUT_D,
    S_CUT_ON,
    S_CUT_T,
    S_PLANT_THRUST_MAX,
    S_PLANT_TILT_MAX,
    S_RICH,
    S_YAW,
    Record,
)
from core.kernels.model import Acc5, rigid_tension
from core.kernels.slack import (
    TAUT,
    X_MODE,
    cable_tension,
    hybrid_advance,
    hybrid_coordinates,
    hybrid_lag_advance,
)
from core.kernels.slack import thrust_cut as in_thrust_cut
from core.kernels.wind import wind_at

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


#: What ``plant_inputs`` reads of the setup record, as values (``plant_input_values``): the yaw (rad), the
#: attitude lag's time constant (s), tilt (rad) and thrust (N) limits, whether the thrust is cut, when and
#: for how long (s).
PlantInputValues = tuple[float, float, float, float, bool, float, float]


@inline_kernel
def plant_input_values(setup: np.ndarray) -> PlantInputValues:
    """The setup values ``plant_inputs`` reads, taken once a flight: values, not an array, so its calls
    count no references (``core.kernels.jit.tick_kernel``)."""
    return (
        setup[S_YAW],
        setup[S_ATTITUDE_TAU],
        setup[S_PLANT_TILT_MAX],
        setup[S_PLANT_THRUST_MAX],
        setup[S_RICH] != 0.0 and setup[S_CUT_ON] != 0.0,
        setup[S_CUT_T],
        setup[S_CUT_D],
    )


@inline_kernel
def plant_inputs(
    force: Vec3,
    t: float,
    values: PlantInputValues,
    plant: Record,
    x: State10,
    attitude: Quat,
    rich: bool,
    lag: bool,
) -> tuple[Vec3, Quat, float, float, bool, Trig4, Acc5, float, bool]:
    """What the plant does with ``force`` (N, world) at plant time ``t`` (s); ``values`` from
    ``plant_input_values``.

    Returns ``(applied, q_sp, thrust, tilt, saturated, trig, a1, tension, slack)``: the force applied at the
    start of the tick (N); the attitude setpoint and thrust (N) of the attitude plant (its own limits;
    ``saturated`` when they acted, ``tilt`` rad, NaN without the lag); the rigid plant's swing sines and first
    RK4 stage (reused by ``rigid_advance``); the rigid cable's tension (N) and whether it would be slack. The
    richer plant's tension and slack are ``rich_tension``'s (here 0 and False).
    """
    yaw, tau, plant_tilt, plant_thrust, cut_on, cut_t, cut_d = values
    saturated = False
    tilt = math.nan
    applied = force
    cut = cut_on and in_thrust_cut(t, cut_t, cut_d)
    if cut:
        applied = (0.0, 0.0, 0.0)  # the plant loses its thrust; the log keeps the command
    q_sp, thrust = attitude, 0.0
    if lag:  # the attitude plant realises the force as T b3 within its own limits
        valid, q_sp, thrust, _f_plant, saturated, tilt = attitude_from_force(
            force[0], force[1], force[2], yaw, plant_tilt, 0.0, plant_thrust
        )
        if not valid:  # hold the attitude, no thrust
            q_sp, thrust = attitude, 0.0
        if cut:
            thrust = 0.0
        if rich:  # what the lag applies at the start of the tick: T b3 of the present attitude
            t_cmd, angle, axis, rot = lag_geodesic(attitude, q_sp, thrust, plant_thrust)
            applied = lag_force(0.0, t_cmd, angle, axis, rot, tau)
    a1 = (0.0, 0.0, 0.0, 0.0, 0.0)
    trig = (0.0, 1.0, 0.0, 1.0)
    tension, slack = 0.0, False
    if not rich:  # the rigid cable: the accelerations are also the first RK4 stage of the point plant's step
        trig = swing_trig(x)
        a1 = state_accelerations(x, trig, applied, plant)
        tension = rigid_tension(trig[0], trig[1], trig[2], trig[3], x[8], x[9], a1[0], a1[1], a1[2], plant)
        slack = tension < 0.0
    return applied, q_sp, thrust, tilt, saturated, trig, a1, tension, slack


@kernel
def rich_tension(
    xh: np.ndarray, applied: Vec3, series: np.ndarray, wind_dt: float, t: float, plant: Record, hybrid: bool
) -> tuple[float, bool]:
    """The richer plant's cable tension (N) under ``applied`` (N, world) in the wind of plant time ``t``
    (s), and whether the cable is (hybrid) or would be (rigid) slack."""
    tension = cable_tension(xh, applied, wind_at(series, wind_dt, t), plant, plant[P_C_P])
    if hybrid and tension <= 0.0:  # the cable goes slack in this tick's first step
        tension = 0.0
    return tension, xh[X_MODE] != 0.0 or tension == 0.0 if hybrid else tension < 0.0


@inline_kernel
def rigid_advance(
    x: State10,
    attitude: Quat,
    applied: Vec3,
    q_sp: Quat,
    thrust: float,
    trig: Trig4,
    a1: Acc5,
    values: PlantInputValues,
    plant: Record,
    lag: bool,
    dt: float,
    physics_dt: float,
) -> tuple[State10, Quat]:
    """The rigid-cable plant ``dt`` s on under the inputs of ``plant_inputs`` (and its ``values``): the
    5-DOF coordinates ``x`` and the attitude (``[w, x, y, z]``, body to world). No arrays, so no counted
    references a tick (``core.kernels.jit.tick_kernel``)."""
    if lag:
        _yaw, tau, _tilt, plant_thrust, _cut_on, _cut_t, _cut_d = values
        x, attitude, _t_applied = attitude_lag_advance(
            x, attitude, q_sp, thrust, tau, plant_thrust, plant, dt, physics_dt
        )
        return x, attitude
    return payload_advance_from(x, trig, a1, applied, plant, dt, physics_dt), attitude


@kernel
def rich_advance(
    xh: np.ndarray,
    attitude: Quat,
    applied: Vec3,
    q_sp: Quat,
    thrust: float,
    t: float,
    setup: np.ndarray,
    plant: Record,
    series: np.ndarray,
    wind_dt: float,
    hybrid: bool,
    lag: bool,
    dt: float,
    n_sub: int,
) -> tuple[State10, Quat]:
    """The richer plant ``dt`` s on from plant time ``t`` (s) under the inputs of ``plant_inputs``, in
    ``n_sub`` steps: its state ``xh`` moves on in place; returns its 5-DOF coordinates and the attitude.
    Its steps allocate, so this one counts references (once a tick, for the richer plant only)."""
    tau, plant_thrust = setup[S_ATTITUDE_TAU], setup[S_PLANT_THRUST_MAX]
    if lag:
        y, attitude, _t_applied, _impulse, _loss, _jerks = hybrid_lag_advance(
            xh,
            attitude,
            q_sp,
            thrust,
            tau,
            plant_thrust,
            series,
            wind_dt,
            t,
            plant,
            plant[P_C_P],
            plant[P_CABLE_E],
            hybrid,
            dt / n_sub,
            n_sub,
        )
    else:
        y, _impulse, _loss, _jerks = hybrid_advance(
            xh, applied, series, wind_dt, t, plant, plant[P_C_P], plant[P_CABLE_E], hybrid, dt / n_sub, n_sub
        )
    xh[:] = y
    return hybrid_coordinates(xh), attitude


@inline_kernel
def payload_at(
    x: tuple[float, ...], xh: np.ndarray, length: float, floor: bool
) -> tuple[float, float, float]:
    """The payload's true position (m, world): at ``length`` along the cable; over a floor with the cable
    slack where the free payload is (``app.station.sim_port.SimPlantPort.payload_truth``)."""
    if floor and xh[X_MODE] != TAUT:
        return xh[6], xh[7], xh[8]
    sx, cx = math.sin(x[3]), math.cos(x[3])
    sy, cy = math.sin(x[4]), math.cos(x[4])
    return x[0] + length * sx * cy, x[1] + length * sy, x[2] - length * cx * cy
