"""The paper's 5-DOF quadrotor-payload model (eqs 1-6), corrected as in docs/paper-notes.md section 1.

Generalised coordinates ``q = [x, y, z, gamma_x, gamma_y]``: quadrotor position in m (world frame, z up)
and the swing angles in rad; ``dq`` their rates in m/s and rad/s. The payload hangs at
``p = [x + l sin(gx) cos(gy), y + l sin(gy), z - l cos(gx) cos(gy)]`` (world frame, m).

The matrix functions (``mass_matrix``, ``coriolis_matrix``, ...) return numpy arrays and follow the paper's
notation; ``accelerations`` is the fast closed form used by the simulator (the compiled kernel of
``core.kernels.model``). The Coriolis matrix is derived from ``M_c`` through its Christoffel symbols, so Property 2 (``dM/dt = C + C^T``) holds; the printed eq (3) has the
wrong sign on the ``S_x S_y`` terms of ``c_34`` and ``c_35``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from core.kernels import model as _kernels
from core.kernels.jit import FastCall
from core.kernels.layout import plant_record
from core.params import PlantParams

Array = NDArray[np.float64]
Vec5 = tuple[float, float, float, float, float]

_accelerations = FastCall(_kernels.accelerations, *([0.0] * 10), plant_record(PlantParams()))


def mass_matrix(q: Sequence[float], p: PlantParams) -> Array:
    """Inertia matrix ``M_c(q)`` of eq (2), 5x5, in kg, kg m and kg m^2."""
    return mass_matrices(np.array([q[3]]), np.array([q[4]]), p)[0]


def mass_matrices(gamma_x: Array, gamma_y: Array, p: PlantParams) -> Array:
    """``M_c`` of eq (2) at each pair of swing angles ``gamma_x[i], gamma_y[i]`` (rad): shape (N, 5, 5), in
    kg, kg m and kg m^2 (``M_c`` depends on no other coordinate)."""
    sx, cx = np.sin(gamma_x), np.cos(gamma_x)
    sy, cy = np.sin(gamma_y), np.cos(gamma_y)
    mt = p.m_q + p.m_p
    ml = p.m_p * p.l
    m = np.zeros((len(gamma_x), 5, 5))
    m[:, 0, 0] = m[:, 1, 1] = m[:, 2, 2] = mt
    m[:, 3, 3] = ml * p.l * cy * cy
    m[:, 4, 4] = ml * p.l
    m[:, 0, 3] = m[:, 3, 0] = ml * cx * cy
    m[:, 0, 4] = m[:, 4, 0] = -ml * sx * sy
    m[:, 1, 4] = m[:, 4, 1] = ml * cy
    m[:, 2, 3] = m[:, 3, 2] = ml * sx * cy
    m[:, 2, 4] = m[:, 4, 2] = ml * cx * sy
    return m


def _mass_matrix_partials(q: Sequence[float], p: PlantParams) -> tuple[Array, Array]:
    """``dM_c/dgamma_x`` and ``dM_c/dgamma_y`` (the only coordinates ``M_c`` depends on)."""
    sx, cx = math.sin(q[3]), math.cos(q[3])
    sy, cy = math.sin(q[4]), math.cos(q[4])
    ml = p.m_p * p.l
    d3 = np.zeros((5, 5))
    d3[0, 3] = d3[3, 0] = -ml * sx * cy
    d3[0, 4] = d3[4, 0] = -ml * cx * sy
    d3[2, 3] = d3[3, 2] = ml * cx * cy
    d3[2, 4] = d3[4, 2] = -ml * sx * sy
    d4 = np.zeros((5, 5))
    d4[3, 3] = -2.0 * ml * p.l * cy * sy
    d4[0, 3] = d4[3, 0] = -ml * cx * sy
    d4[0, 4] = d4[4, 0] = -ml * sx * cy
    d4[1, 4] = d4[4, 1] = -ml * sy
    d4[2, 3] = d4[3, 2] = -ml * sx * sy
    d4[2, 4] = d4[4, 2] = ml * cx * cy
    return d3, d4


def mass_matrix_rate(q: Sequence[float], dq: Sequence[float], p: PlantParams) -> Array:
    """Time derivative ``dM_c/dt`` along the motion, 5x5."""
    d3, d4 = _mass_matrix_partials(q, p)
    return d3 * dq[3] + d4 * dq[4]


def coriolis_matrix(q: Sequence[float], dq: Sequence[float], p: PlantParams) -> Array:
    """Centripetal-Coriolis matrix ``C(q, dq)`` from the Christoffel symbols of ``M_c``, 5x5.

    ``C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) dq_i``; satisfies ``dM/dt = C + C^T``.
    """
    d3, d4 = _mass_matrix_partials(q, p)
    dqv = np.asarray(dq, dtype=float)
    c = d3 * dq[3] + d4 * dq[4]
    v3, v4 = d3 @ dqv, d4 @ dqv
    c[:, 3] += v3
    c[:, 4] += v4
    c[3, :] -= v3
    c[4, :] -= v4
    return 0.5 * c


def gravity_vector(q: Sequence[float], p: PlantParams) -> Array:
    """Gravity vector ``G(q)`` of eq (4) in N and N m (z up: ``+(m_q + m_p) g`` on z)."""
    sx, cx = math.sin(q[3]), math.cos(q[3])
    sy, cy = math.sin(q[4]), math.cos(q[4])
    mgl = p.m_p * p.g * p.l
    return np.array([0.0, 0.0, (p.m_q + p.m_p) * p.g, mgl * sx * cy, mgl * cx * sy])


def drag_vector(dq: Sequence[float], p: PlantParams) -> Array:
    """Aerodynamic drag ``f_d`` of eq (6): ``-c dq`` per coordinate, in N and N m."""
    return -np.array([p.c_x, p.c_y, p.c_z, p.c_gx, p.c_gy]) * np.asarray(dq, dtype=float)


def payload_position(q: Sequence[float], p: PlantParams) -> Array:
    """Payload position in the world frame, m."""
    sx, cx = math.sin(q[3]), math.cos(q[3])
    sy, cy = math.sin(q[4]), math.cos(q[4])
    return np.array([q[0] + p.l * sx * cy, q[1] + p.l * sy, q[2] - p.l * cx * cy])


def payload_velocity(q: Sequence[float], dq: Sequence[float], p: PlantParams) -> Array:
    """Payload velocity in the world frame, m/s."""
    sx, cx = math.sin(q[3]), math.cos(q[3])
    sy, cy = math.sin(q[4]), math.cos(q[4])
    gxd, gyd = dq[3], dq[4]
    return np.array(
        [
            dq[0] + p.l * (cx * cy * gxd - sx * sy * gyd),
            dq[1] + p.l * cy * gyd,
            dq[2] + p.l * (sx * cy * gxd + cx * sy * gyd),
        ]
    )


def energy(q: Sequence[float], dq: Sequence[float], p: PlantParams) -> float:
    """Energy of eq (13), J: kinetic ``1/2 dq^T M_c dq`` plus the swing potential ``m_p g l (1 - Cx Cy)``.

    The z potential is left out as in the paper, so with the hover force ``f_z = (m_q + m_p) g`` and no drag
    this energy is conserved.
    """
    dqv = np.asarray(dq, dtype=float)
    kinetic = 0.5 * float(dqv @ mass_matrix(q, p) @ dqv)
    return kinetic + p.m_p * p.g * p.l * (1.0 - math.cos(q[3]) * math.cos(q[4]))


def accelerations(q: Sequence[float], dq: Sequence[float], f: Sequence[float], p: PlantParams) -> Vec5:
    """Generalised accelerations ``ddq`` of eq (1) for the world force ``f = [f_x, f_y, f_z]`` in N.

    Closed form (``core.kernels.model.accelerations``, the one implementation): the pendulum equations
    decouple after eliminating the quadrotor acceleration, because ``J^T J = diag(cos^2 gy, 1)`` for the cable
    direction Jacobian ``J``. Returns m/s^2 and rad/s^2. Equivalent to ``solve(M_c, f + f_d - C dq - G)``;
    singular at ``gamma_y = +-90 deg``.
    """
    return _accelerations(q[3], q[4], dq[0], dq[1], dq[2], dq[3], dq[4], f[0], f[1], f[2], plant_record(p))


def accelerations_by_solve(
    q: Sequence[float], dq: Sequence[float], f: Sequence[float], p: PlantParams
) -> Array:
    """The straightforward form ``solve(M_c, f + f_d - C dq - G)``: a reference for tests and benchmarks."""
    force = np.array([f[0], f[1], f[2], 0.0, 0.0])
    dqv = np.asarray(dq, dtype=float)
    rhs = force + drag_vector(dq, p) - coriolis_matrix(q, dq, p) @ dqv - gravity_vector(q, p)
    return np.linalg.solve(mass_matrix(q, p), rhs).astype(np.float64)
