"""The LQR baseline of docs/paper-notes.md section 4: linearised at hover with zero drag and the nominal payload.

State ``[e_x, e_y, e_z, xdot, ydot, zdot, gamma_x, gamma_y, gxdot, gydot]`` (m, m/s, rad, rad/s),
``f = -K x + [0, 0, (m_q + m_p_nominal) g]`` in N, ``K`` from scipy's continuous algebraic Riccati equation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from core.controllers.base import NO_ESTIMATES, ControlOutput, Estimates, Measurement, Vec3
from core.kernels import laws as _laws
from core.kernels.jit import FastCall
from core.kernels.layout import N_LQR_K
from core.model import mass_matrix
from core.params import Gains, PlantParams

DEFAULT_Q: tuple[float, ...] = (25.0, 25.0, 256.0, 53.0, 53.0, 46.0, 10.0, 10.0, 1.0, 1.0)
DEFAULT_R: tuple[float, ...] = (1.0, 1.0, 1.0)
NOMINAL_M_P = 0.0761

Matrix = tuple[tuple[float, ...], ...]


def linearised_hover(p: PlantParams) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the model linearised at hover with zero drag, in the LQR state order above."""
    m0 = mass_matrix((0.0, 0.0, 0.0, 0.0, 0.0), p)
    k_grav = np.zeros((5, 5))
    k_grav[3, 3] = k_grav[4, 4] = p.m_p * p.g * p.l
    b_force = np.zeros((5, 3))
    b_force[:3, :] = np.eye(3)
    minv = np.linalg.inv(m0)
    # Generalised order [x y z gx gy]; LQR order [pos(3) vel(3) gamma(2) gamma_rate(2)].
    pos_idx, ang_idx = [0, 1, 2], [3, 4]
    acc_from_q = -minv @ k_grav
    acc_from_f = minv @ b_force
    a = np.zeros((10, 10))
    b = np.zeros((10, 3))
    a[0:3, 3:6] = np.eye(3)
    a[6:8, 8:10] = np.eye(2)
    a[3:6, 6:8] = acc_from_q[np.ix_(pos_idx, ang_idx)]
    a[8:10, 6:8] = acc_from_q[np.ix_(ang_idx, ang_idx)]
    b[3:6, :] = acc_from_f[pos_idx, :]
    b[8:10, :] = acc_from_f[ang_idx, :]
    return a, b


def lqr_gain(
    p: PlantParams, q_diag: tuple[float, ...] = DEFAULT_Q, r_diag: tuple[float, ...] = DEFAULT_R
) -> Matrix:
    """Optimal state feedback ``K`` (3x10) for ``Q = diag(q_diag)``, ``R = diag(r_diag)``."""
    a, b = linearised_hover(p)
    r = np.diag(r_diag)
    import scipy.linalg  # here, not at the top: a third of a second of start-up that most flights never use

    x = scipy.linalg.solve_continuous_are(a, b, np.diag(q_diag), r)
    k = np.linalg.solve(r, b.T @ x)
    return tuple(tuple(float(v) for v in row) for row in k)


@functools.cache
def _default_gain() -> Matrix:
    """K for the nominal payload without drag (a pure function of constants: solved once per process)."""
    return lqr_gain(PlantParams(m_p=NOMINAL_M_P, c_x=0.0, c_y=0.0, c_z=0.0, c_gx=0.0, c_gy=0.0))


_force = FastCall(_laws.lqr_force, (0.0,) * 5, (0.0,) * 5, (0.0, 0.0, 0.0), (0.0,) * N_LQR_K, 1.0)


@dataclass(frozen=True, slots=True)
class LQRController:
    """Hover LQR with feed-forward weight ``(m_q + m_p_nominal) g`` in N. Ignores the adaptive ``Gains``."""

    m_q: float = 1.0082
    g: float = 9.81
    m_p_nominal: float = NOMINAL_M_P
    k: Matrix = field(default_factory=_default_gain)
    #: ``k`` flattened row-major (30 floats): the gain record of ``core.kernels.laws.lqr_force``.
    k_flat: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        flat = tuple(float(v) for row in self.k for v in row)
        if len(flat) != N_LQR_K:
            raise ValueError(f"K must be 3x10, got {len(flat)} entries")
        object.__setattr__(self, "k_flat", flat)

    @property
    def name(self) -> str:
        return "lqr"

    def initial_state(self) -> None:
        return None

    def estimates(self, state: None) -> Estimates:
        return NO_ESTIMATES

    @property
    def weight(self) -> float:
        """The feed-forward weight ``(m_q + m_p_nominal) g`` in N."""
        return (self.m_q + self.m_p_nominal) * self.g

    def step(
        self, state: None, meas: Measurement, target: Vec3, gains: Gains, dt: float
    ) -> tuple[ControlOutput, None]:
        """``f = -K x + [0, 0, weight]`` by the kernel ``core.kernels.laws.lqr_force``."""
        q, dq = meas.q, meas.dq
        force = _force(
            (q[0], q[1], q[2], q[3], q[4]),
            (dq[0], dq[1], dq[2], dq[3], dq[4]),
            (target[0], target[1], target[2]),
            self.k_flat,
            self.weight,
        )
        return ControlOutput(force=force, estimates=NO_ESTIMATES), None
