"""Named indices of the flat float64 records the kernels take, and the packing of the dataclasses into them.

A kernel receives the plant, the gains and a flight's set-up as flat records (a tuple from the readable API,
a row of a 2-D array in a batch) indexed by the constants below, never by bare numbers. To add a field
(wind, a slack cable), append a constant, bump the ``N_*`` count and fill it in the packing function.
"""

from __future__ import annotations

from typing import Any

from core.kernels.wind import N_WIND
from core.params import GAIN_NAMES, PLANT_NAMES, Gains, PlantParams

#: A flat record: a tuple from the readable API, or a row of a 2-D float64 array in a batch.
Record = Any

# Plant parameters (``core.params.PlantParams``, same order): kg, kg, m, m/s^2, N s/m x3, N m s/rad x2,
# kg/m (payload quadratic drag), 1 (the cable's restitution); then the floor of the simulated world (not a
# ``PlantParams`` field: the scenario's ``ground_z``): 1.0 when there is one, and its height (m, world z).
P_M_Q, P_M_P, P_L, P_G, P_C_X, P_C_Y, P_C_Z, P_C_GX, P_C_GY, P_C_P, P_CABLE_E, P_FLOOR, P_GROUND_Z = range(13)
N_PLANT = 13

# Gains (``core.params.Gains``, same order).
(
    G_ALPHA,
    G_K_PX,
    G_K_PY,
    G_K_PZ,
    G_K_DX,
    G_K_DY,
    G_K_DZ,
    G_K_DGX,
    G_K_DGY,
    G_KAPPA_X,
    G_KAPPA_Y,
    G_KAPPA_Z,
    G_EPS_X,
    G_EPS_Y,
    G_EPS_Z,
    G_MU_X,
    G_MU_Y,
    G_MU_MP,
    G_MU_Z,
) = range(19)
N_GAINS = 19

# Adaptive estimates: kg, N s/m x3.
E_MP_HAT, E_CX_HAT, E_CY_HAT, E_CZ_HAT = range(4)
N_ESTIMATES = 4

# LQR gain K (3x10, row-major, LQR state order of ``core.controllers.lqr``).
N_LQR_STATE = 10
N_LQR_K = 3 * N_LQR_STATE

assert PLANT_NAMES == ("m_q", "m_p", "l", "g", "c_x", "c_y", "c_z", "c_gx", "c_gy", "c_p", "cable_e")
assert len(GAIN_NAMES) == N_GAINS and GAIN_NAMES[G_MU_Z] == "mu_z" and GAIN_NAMES[G_EPS_X] == "eps_x"

PlantRecord = tuple[float, ...]
GainRecord = tuple[float, ...]


def plant_record(p: PlantParams, ground_z: float | None = None) -> PlantRecord:
    """``p`` as the flat record the kernels index with ``P_*``, with the floor at ``ground_z`` m (None: none)."""
    floor = (0.0, 0.0) if ground_z is None else (1.0, float(ground_z))
    return (p.m_q, p.m_p, p.l, p.g, p.c_x, p.c_y, p.c_z, p.c_gx, p.c_gy, p.c_p, p.cable_e, *floor)


def gain_record(k: Gains) -> GainRecord:
    """``k`` as the flat record the kernels index with ``G_*`` (19 floats)."""
    return (
        k.alpha,
        k.k_px,
        k.k_py,
        k.k_pz,
        k.k_dx,
        k.k_dy,
        k.k_dz,
        k.k_dgx,
        k.k_dgy,
        k.kappa_x,
        k.kappa_y,
        k.kappa_z,
        k.eps_x,
        k.eps_y,
        k.eps_z,
        k.mu_x,
        k.mu_y,
        k.mu_mp,
        k.mu_z,
    )


# A flight's set-up record (one row per flight of a batch; ``core.engine.setup_record`` fills it).
S_Q0 = 0  # 5 entries: x, y, z (m), gamma_x, gamma_y (rad) at t = 0
S_DQ0 = 5  # 5 entries: their rates (m/s, rad/s)
S_TARGET = 10  # 3 entries: x_d, y_d, z_d (m)
(
    S_DURATION,  # s
    S_T0,  # s, where the metrics start
    S_CONTROL_RATE,  # Hz
    S_PHYSICS_RATE,  # Hz
    S_CONTROLLER,  # CONTROLLER_ADAPTIVE or CONTROLLER_LQR
    S_LITERAL_BARRIER,  # 1.0: the printed barrier; 0.0: the error barrier
    S_BARRIER_IN_Z,  # 1.0: s_z in Delta_z
    S_LAW_M_Q,  # kg, quadrotor mass known to the law
    S_LAW_G,  # m/s^2, gravity known to the law
    S_LQR_WEIGHT,  # N, the LQR's feed-forward weight (m_q + m_p_nominal) g
    S_DIST_ON,  # 1.0 when a swing-rate disturbance happens
    S_DIST_T,  # s
    S_DIST_DGX,  # rad/s added to dgamma_x
    S_DIST_DGY,  # rad/s added to dgamma_y
    S_VEHICLE_LIMITS,  # 1.0: the commanded force goes through the vehicle's tilt and thrust limits
    S_TILT_MAX,  # rad, the vehicle's tilt limit
    S_THRUST_MAX,  # N, the vehicle's maximum thrust
    S_PLANT_MODEL,  # PLANT_POINT or PLANT_ATTITUDE
    S_ATTITUDE_TAU,  # s, attitude lag of the attitude plant
    S_PLANT_TILT_MAX,  # rad, the attitude plant's own tilt limit
    S_PLANT_THRUST_MAX,  # N, the attitude plant's own thrust limit
    S_YAW,  # rad, the yaw setpoint
    S_RICH,  # 1.0: the richer plant of core.kernels.slack (wind or a hybrid cable); 0.0: the paper's model
    S_HYBRID,  # 1.0: the cable can go slack; 0.0: rigid
    S_SEED,  # the wind's seed (an integer below 2^32)
    S_CUT_ON,  # 1.0 when the thrust is cut for a while
    S_CUT_T,  # s, when the thrust cut starts
    S_CUT_D,  # s, how long it lasts
) = range(13, 41)
S_WIND = 41  # N_WIND entries: the wind record of core.kernels.wind
#: 1.0 when the richer plant starts from the hybrid state at ``S_XH0`` (a floor: the payload may start lying
#: on it, the quadrotor on it), not from ``S_Q0``, ``S_DQ0``.
S_XH0_ON = S_WIND + N_WIND
S_XH0 = S_XH0_ON + 1  # N_XH0 entries: the hybrid state of core.kernels.slack (``core.cable.floor_start``)
N_XH0 = 13  # == core.kernels.slack.N_HYBRID (checked there)
#: 4 entries: the adaptive law's estimates at t = 0 (``E_*``: m_p_hat kg, c_x_hat, c_y_hat, c_z_hat N s/m);
#: zeros, the paper's start, unless a flight continues from a live state (``core.gain_guard``).
S_EST0 = S_XH0 + N_XH0
N_SETUP = S_EST0 + 4

CONTROLLER_ADAPTIVE, CONTROLLER_LQR = 0.0, 1.0
PLANT_POINT, PLANT_ATTITUDE = 0.0, 1.0

# A flight's summary record, in the order of ``core.engine.SUMMARY_COLUMNS`` (5 axes per block).
N_AXES = 5
R_T_A = 0
R_SIGMA_D = 5
R_M_R = 10
R_MEAN = 15
R_TAIL_SIGMA_D = 20
R_TAIL_M_R = 25
R_TAIL_MEAN = 30
R_MP_HAT_FINAL, R_MAX_SWING_DEG, R_MAX_TILT_DEG, R_LIMIT_FRACTION, R_OK, R_SLACK_FRACTION = range(35, 41)
#: s, when the state left the model (not finite, or a swing past ``SWING_LIMIT_DEG``); NaN if it never did.
#: A diverged flight's metrics (``R_T_A`` to ``R_TAIL_MEAN``) are NaN: they would measure nothing real.
R_DIVERGED_AT = 41
#: Supervised flights: ticks whose law force was not finite and got the hold force (the station's
#: ``sanitized`` counter); 0 for a plain flight. Not a column of the summary table.
R_SANITIZED = 42
N_SUMMARY = 43

# A recorded tick (one row per control tick of ``core.engine.run_flight``).
C_T = 0  # s
C_Q = 1  # 5: x, y, z (m), gamma_x, gamma_y (rad)
C_DQ = 6  # 5: rates (m/s, rad/s)
C_TARGET = 11  # 3: x_d, y_d, z_d (m)
C_FORCE = 14  # 3: the force applied (N, world)
C_EST = 17  # 4: mp_hat (kg), cx_hat, cy_hat, cz_hat (N s/m) in force (NaN for the LQR)
C_TILT = 21  # rad, tilt of the thrust direction commanded
C_AT_LIMIT = 22  # 1.0 when a tilt or thrust limit acted
C_TENSION = 23  # N, the cable tension the model needs (negative: a rigid cable pushes)
C_SLACK = 24  # 1.0 when the cable is slack (hybrid) or would be (rigid: tension below zero)
C_MODE = 25  # the station's mode (``core.kernels.supervision.MODE_*``; a plain flight leaves 0)
C_TRUE = 26  # 10: the true state (q, dq) of a supervised flight, whose C_Q, C_DQ are the estimate
C_LEG = 36  # the leg of a mission flown (1-based; 0: none, and a flight without a mission)
N_RECORD = 37
