"""The nonlinear adaptive anti-swing controller of Xian, Wang & Yang (2019), eqs 16-22.

Read as in PAPER-NOTES section 2: ``delta_x = xdot``, ``delta_y = ydot``, ``delta_z = [1, zdot]``; estimates
``xi_x = c_x_hat``, ``xi_y = c_y_hat``, ``xi_z = [(m_q + m_p_hat) g, c_z_hat]`` updated by eq (21) with the
saturation ``rho`` of eq (22). The overshoot barrier defaults to the error form
``s_i = 2 eps_i^2 / (eps_i^2 - e_i^2)^2``; ``barrier="literal"`` gives the printed form. ``Delta_z`` includes
``s_z`` by default (``barrier_in_z=False`` gives the printed ``Delta_z = kappa_z e_z``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from core.controllers.base import ControlOutput, Estimates, Measurement, Vec3
from core.params import Gains

#: Fraction of the barrier width beyond which the error barrier is evaluated as if at its edge, so a state
#: outside the barrier (a live glitch, a shrunken ``eps``) gives a large finite push back instead of inf/NaN.
_BARRIER_EDGE = 0.999


def rho(s: float) -> float:
    """The differentiable saturation of eq (22): ``sin(s)`` inside ``|s| <= pi/2``, ``+-1`` outside."""
    if s > 0.5 * math.pi:
        return 1.0
    if s < -0.5 * math.pi:
        return -1.0
    return math.sin(s)


def error_barrier(e: float, eps: float) -> float:
    """``s = 2 eps^2 / (eps^2 - e^2)^2`` in 1/m^2, the gradient weight of ``e^2 / (eps^2 - e^2)``."""
    e_eff = min(abs(e), _BARRIER_EDGE * eps)
    gap = eps * eps - e_eff * e_eff
    return 2.0 * eps * eps / (gap * gap)


def literal_barrier(pos: float, target: float, eps: float) -> float:
    """The printed ``s = [sqrt(2) (x_d + eps) / ((x_d + eps)^2 - x^2)]^2`` (bounds ``|x|`` about the origin)."""
    b = target + eps
    gap = b * b - pos * pos
    if abs(gap) < 1e-9:
        gap = math.copysign(1e-9, gap if gap != 0.0 else 1.0)
    r = math.sqrt(2.0) * b / gap
    return r * r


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
        x, y, z, _gx, _gy = meas.q
        xd, yd, zd, gxd, gyd = meas.dq
        e_x, e_y, e_z = x - target[0], y - target[1], z - target[2]
        k = gains
        if self.barrier == "error":
            s_x = error_barrier(e_x, k.eps_x)
            s_y = error_barrier(e_y, k.eps_y)
            s_z = error_barrier(e_z, k.eps_z)
        else:
            s_x = literal_barrier(x, target[0], k.eps_x)
            s_y = literal_barrier(y, target[1], k.eps_y)
            s_z = literal_barrier(z, target[2], k.eps_z)
        delta_x = k.kappa_x * s_x * e_x
        delta_y = k.kappa_y * s_y * e_y
        delta_z = k.kappa_z * (s_z if self.barrier_in_z else 1.0) * e_z
        weight_hat = (self.m_q + state.m_p_hat) * self.g
        f_x = -k.k_px * e_x - k.k_dx * xd - delta_x + k.k_dgx * gxd + xd * state.c_x_hat
        f_y = -k.k_py * e_y - k.k_dy * yd - delta_y + k.k_dgy * gyd + yd * state.c_y_hat
        f_z = -k.k_pz * e_z - k.k_dz * zd - delta_z + weight_hat + zd * state.c_z_hat
        # Eq (21): xi_hat_dot = -Gamma delta (alpha qdot + rho(e/2)).
        w_x = k.alpha * xd + rho(0.5 * e_x)
        w_y = k.alpha * yd + rho(0.5 * e_y)
        w_z = k.alpha * zd + rho(0.5 * e_z)
        new_state = AdaptiveState(
            m_p_hat=state.m_p_hat - dt * k.mu_mp * w_z / self.g,
            c_x_hat=state.c_x_hat - dt * k.mu_x * xd * w_x,
            c_y_hat=state.c_y_hat - dt * k.mu_y * yd * w_y,
            c_z_hat=state.c_z_hat - dt * k.mu_z * zd * w_z,
        )
        out = ControlOutput(force=(f_x, f_y, f_z), estimates=self.estimates(state))
        return out, new_state
