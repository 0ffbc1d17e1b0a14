"""The nonlinear adaptive anti-swing controller of Xian, Wang & Yang (2019), eqs 16-22.

Read as in docs/paper-notes.md section 2: ``delta_x = xdot``, ``delta_y = ydot``, ``delta_z = [1, zdot]``; estimates
``xi_x = c_x_hat``, ``xi_y = c_y_hat``, ``xi_z = [(m_q + m_p_hat) g, c_z_hat]`` updated by eq (21) with the
saturation ``rho`` of eq (22). The overshoot barrier defaults to the error form
``s_i = 2 eps_i^2 / (eps_i^2 - e_i^2)^2``; ``barrier="literal"`` gives the printed form. ``Delta_z`` includes
``s_z`` by default (``barrier_in_z=False`` gives the printed ``Delta_z = kappa_z e_z``).

The law itself is the compiled kernel ``core.kernels.laws.adaptive_step`` (``rho``, ``error_barrier`` and
``literal_barrier`` are its kernels too); this module is its readable, frozen-dataclass face.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from core.controllers.base import ControlOutput, Estimates, Measurement, Vec3
from core.kernels import laws as _laws
from core.kernels.jit import FastCall
from core.kernels.laws import error_barrier, literal_barrier, rho
from core.kernels.layout import gain_record
from core.params import Gains

__all__ = ["AdaptiveController", "AdaptiveState", "error_barrier", "literal_barrier", "rho"]

_step = FastCall(
    _laws.adaptive_step,
    (0.0, 0.0, 0.0, 0.0),
    (0.0,) * 5,
    (0.0,) * 5,
    (0.0, 0.0, 0.0),
    gain_record(Gains()),
    1.0,
    9.81,
    False,
    True,
    1e-3,
)


@dataclass(frozen=True, slots=True)
class AdaptiveState:
    """Adaptive estimates: ``m_p_hat`` in kg, ``c_x_hat, c_y_hat, c_z_hat`` in N s/m."""

    m_p_hat: float = 0.0
    c_x_hat: float = 0.0
    c_y_hat: float = 0.0
    c_z_hat: float = 0.0


@dataclass(frozen=True, slots=True)
class AdaptiveController:
    """Eqs 16-22 for a quadrotor of known mass ``m_q`` (kg) under gravity ``g`` (m/s^2)."""

    m_q: float = 1.0082
    g: float = 9.81
    barrier: Literal["error", "literal"] = "error"
    barrier_in_z: bool = True
    initial: AdaptiveState = AdaptiveState()

    @property
    def name(self) -> str:
        return "adaptive"

    def initial_state(self) -> AdaptiveState:
        return self.initial

    def estimates(self, state: AdaptiveState) -> Estimates:
        return Estimates(state.m_p_hat, state.c_x_hat, state.c_y_hat, state.c_z_hat)

    def step(
        self, state: AdaptiveState, meas: Measurement, target: Vec3, gains: Gains, dt: float
    ) -> tuple[ControlOutput, AdaptiveState]:
        """Force of eq (16) from the estimates in ``state``, then one Euler step of eq (21) over ``dt`` s."""
        est = (state.m_p_hat, state.c_x_hat, state.c_y_hat, state.c_z_hat)
        q, dq = meas.q, meas.dq
        force, new = _step(
            est,
            (q[0], q[1], q[2], q[3], q[4]),
            (dq[0], dq[1], dq[2], dq[3], dq[4]),
            (target[0], target[1], target[2]),
            gain_record(gains),
            self.m_q,
            self.g,
            self.barrier != "error",
            self.barrier_in_z,
            dt,
        )
        new_state = AdaptiveState(new[0], new[1], new[2], new[3])
        out = ControlOutput(force=force, estimates=Estimates(*est))
        return out, new_state
