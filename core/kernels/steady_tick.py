"""The station's steady tick, compiled: tracking, with nothing for the failsafes to decide (issue 10).

Almost every tick of a flight is one in which the loop tracks and goes on tracking: the mocap is fresh, the
estimate finite, the swing inside its limit, the vehicle inside the geofence, the payload tracked, the link up,
no operator action and no failsafe timer running. ``core.safety.safety_step`` then keeps its state as it is,
and ``core.loop`` computes the law, limits the force and converts it to an attitude and a thrust. This kernel
does exactly that, with the same compiled law and limit kernels, so the live station answers a mocap sample
with one compiled call instead of some thirty Python calls and frozen values (the command goes out first;
the station builds its values after). It returns False, having written nothing, whenever the inputs ask for
anything else (a failsafe, a non-finite force): the station then runs ``core.loop.loop_step`` for the tick,
which stays the one definition of a tick. ``tests/test_steady_tick.py`` holds the two equal bit for bit.

The record ``K_*`` (``steady_record`` in ``app.station.ticks`` fills it once per controller, gains, target
and loop configuration): the failsafe thresholds of ``core.safety.SafetyConfig``, the law, the target, the
command limits of ``core.command.CommandLimits`` with the values ``core.attitude.force_to_attitude_thrust``
derives from them, the gain record (``core.kernels.layout.G_*``) and the LQR gain. Positions in m (world,
z up), angles in rad, times in s, forces in N.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.attitude import attitude_from_force, limit_force
from core.kernels.jit import kernel
from core.kernels.laws import adaptive_step, lqr_force
from core.kernels.layout import N_LQR_K

Vec5 = tuple[float, float, float, float, float]
Est4 = tuple[float, float, float, float]

(
    K_STALE_HOLD,  # s: mocap older than this is hold (core.safety)
    K_STALE_LAND,  # s
    K_SWING_LIMIT,  # rad
    K_PAYLOAD_STALE,  # s
    K_GEO_MIN,  # 3 entries, m
) = range(5)
K_GEO_MAX = 7  # 3 entries, m
(
    K_LAW,  # LAW_ADAPTIVE or LAW_LQR
    K_M_Q,  # kg, as the law knows it
    K_G,  # m/s^2
    K_LITERAL,  # 1.0: the printed barrier
    K_BARRIER_IN_Z,  # 1.0: s_z in Delta_z
    K_LQR_WEIGHT,  # N, the LQR's feed-forward weight
    K_TARGET,  # 3 entries, m
) = range(10, 17)
(
    K_TILT_MAX,  # rad, CommandLimits.max_tilt_rad (the force limit)
    K_FORCE_MAX,  # N, CommandLimits.max_force
    K_YAW,  # rad, the heading setpoint
    K_ATTITUDE_TILT,  # rad, the tilt limit force_to_attitude_thrust uses (clipped to [1, 80] deg)
    K_THRUST_MAX,  # N, the thrust at the largest normalised thrust
    K_HOVER_THRUST,  # 1, normalised
    K_U_MAX,  # 1, the largest normalised thrust
    K_WEIGHT,  # N, total_mass * g of the command limits
    K_GAINS,  # 19 entries, the gain record
) = range(19, 28)
K_LQR_K = K_GAINS + 19  # N_LQR_K entries
N_STEADY = K_LQR_K + N_LQR_K

LAW_ADAPTIVE, LAW_LQR = 0.0, 1.0
#: What the kernel writes into ``out``: the limited force (3), the attitude (4), the thrust, the new
#: adaptive estimates (4).
O_FORCE, O_ATTITUDE, O_THRUST, O_EST = 0, 3, 7, 8
N_OUT = 12


@kernel
def steady_tick(
    rec: np.ndarray,
    q: Vec5,
    dq: Vec5,
    mocap_age: float,
    payload_age: float,
    est: Est4,
    dt: float,
    out: np.ndarray,
) -> bool:
    """One steady tick on the measurement ``q, dq`` with the ages (s) of the last samples, the law's
    estimates ``est`` and the tick's ``dt`` (s): True with ``out`` (``O_*``) written, or False (nothing
    written) if this is not a steady tick."""
    for k in range(5):
        if not (math.isfinite(q[k]) and math.isfinite(dq[k])):
            return False
    # core.safety.demanded_mode: track, with no violation, exactly when all of these hold.
    if not (mocap_age <= rec[K_STALE_LAND] and mocap_age <= rec[K_STALE_HOLD]):
        return False
    if not max(abs(q[3]), abs(q[4])) <= rec[K_SWING_LIMIT]:
        return False
    for k in range(3):
        if not (rec[K_GEO_MIN + k] <= q[k] <= rec[K_GEO_MAX + k]):
            return False
    if payload_age > rec[K_PAYLOAD_STALE]:
        return False
    target = (rec[K_TARGET], rec[K_TARGET + 1], rec[K_TARGET + 2])
    new_est = est
    if rec[K_LAW] == LAW_ADAPTIVE:
        step_dt = dt if math.isfinite(dt) and dt > 0.0 else 0.0
        gains = rec[K_GAINS : K_GAINS + 19]
        literal, in_z = rec[K_LITERAL] != 0.0, rec[K_BARRIER_IN_Z] != 0.0
        force, new_est = adaptive_step(
            est, q, dq, target, gains, rec[K_M_Q], rec[K_G], literal, in_z, step_dt
        )
    else:
        force = lqr_force(q, dq, target, rec[K_LQR_K : K_LQR_K + N_LQR_K], rec[K_LQR_WEIGHT])
    fx, fy, fz = force
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        return False  # loop_step sends the hold force and says so
    lx, ly, lz, _changed = limit_force(fx, fy, fz, rec[K_TILT_MAX], 0.0, rec[K_FORCE_MAX])
    _valid, att, thrust, _f, _saturated, _tilt = attitude_from_force(
        lx, ly, lz, rec[K_YAW], rec[K_ATTITUDE_TILT], 0.0, rec[K_THRUST_MAX]
    )
    out[O_FORCE], out[O_FORCE + 1], out[O_FORCE + 2] = lx, ly, lz
    out[O_ATTITUDE], out[O_ATTITUDE + 1], out[O_ATTITUDE + 2], out[O_ATTITUDE + 3] = att
    out[O_THRUST] = min(rec[K_U_MAX], rec[K_HOVER_THRUST] * thrust / rec[K_WEIGHT])
    out[O_EST], out[O_EST + 1], out[O_EST + 2], out[O_EST + 3] = new_est
    return True
