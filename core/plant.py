"""Simulated plants behind one small protocol, so the control loop never knows which physics it drives.

A plant is a frozen value (its parameters); its state is a separate frozen value that ``advance`` returns
anew. Forces are world-frame newtons, held constant over ``advance``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol, TypeVar

from core.integrate import State
from core.model import Vec5, accelerations
from core.params import PlantParams

Vec3 = tuple[float, float, float]
S = TypeVar("S")


@dataclass(frozen=True, slots=True)
class PayloadState:
    """State of the 5-DOF model: ``q = [x, y, z, gamma_x, gamma_y]`` (m, rad) and ``dq`` (m/s, rad/s)."""

    q: Vec5
    dq: Vec5


class Plant(Protocol[S]):
    """What the control loop needs of a simulated plant."""

    @property
    def params(self) -> PlantParams: ...

    def initial_state(self, q0: Vec5, dq0: Vec5) -> S: ...

    def advance(self, state: S, force: Vec3, duration: float) -> S:
        """Integrate over ``duration`` s with the world force ``force`` (N) held constant."""
        ...

    def coordinates(self, state: S) -> PayloadState:
        """The generalised coordinates and rates of ``state``."""
        ...

    def kick(self, state: S, dgamma_x: float, dgamma_y: float) -> S:
        """Add ``(dgamma_x, dgamma_y)`` rad/s to the swing rates (the case-4 disturbance)."""
        ...

    def with_params(self, params: PlantParams) -> Plant[S]: ...


@dataclass(frozen=True, slots=True)
class PayloadPlant:
    """The paper's model (eqs 1-6, corrected) integrated by fixed-step RK4 at ``physics_dt`` s (1 kHz)."""

    params: PlantParams = PlantParams()
    physics_dt: float = 1e-3

    def initial_state(self, q0: Vec5, dq0: Vec5) -> PayloadState:
        return PayloadState(q=tuple(map(float, q0)), dq=tuple(map(float, dq0)))  # type: ignore[arg-type]

    def advance(self, state: PayloadState, force: Vec3, duration: float) -> PayloadState:
        n = max(1, math.ceil(duration / self.physics_dt - 1e-9))
        x = _rk4_payload(state.q + state.dq, force, self.params, duration / n, n)
        return PayloadState(q=x[:5], dq=x[5:])  # type: ignore[arg-type]

    def coordinates(self, state: PayloadState) -> PayloadState:
        return state

    def kick(self, state: PayloadState, dgamma_x: float, dgamma_y: float) -> PayloadState:
        dq = state.dq
        return PayloadState(q=state.q, dq=(dq[0], dq[1], dq[2], dq[3] + dgamma_x, dq[4] + dgamma_y))

    def with_params(self, params: PlantParams) -> PayloadPlant:
        return dataclasses.replace(self, params=params)


def _rk4_payload(x: State, force: Vec3, p: PlantParams, dt: float, n: int) -> State:
    """``n`` classical RK4 steps of ``dt`` s on ``x = q + dq`` with ``force`` held.

    The same arithmetic as ``core.integrate.rk4_step`` on ``dq + accelerations``, unrolled over the ten
    state entries because this is the simulator's hot path (tests check the two agree to rounding).
    """
    h2, h6 = 0.5 * dt, dt / 6.0
    x0, x1, x2, x3, x4, v0, v1, v2, v3, v4 = x
    for _ in range(n):
        a1 = accelerations((x0, x1, x2, x3, x4), (v0, v1, v2, v3, v4), force, p)
        b0, b1, b2, b3, b4 = (
            v0 + h2 * a1[0],
            v1 + h2 * a1[1],
            v2 + h2 * a1[2],
            v3 + h2 * a1[3],
            v4 + h2 * a1[4],
        )
        a2 = accelerations(
            (x0 + h2 * v0, x1 + h2 * v1, x2 + h2 * v2, x3 + h2 * v3, x4 + h2 * v4),
            (b0, b1, b2, b3, b4),
            force,
            p,
        )
        c0, c1, c2, c3, c4 = (
            v0 + h2 * a2[0],
            v1 + h2 * a2[1],
            v2 + h2 * a2[2],
            v3 + h2 * a2[3],
            v4 + h2 * a2[4],
        )
        a3 = accelerations(
            (x0 + h2 * b0, x1 + h2 * b1, x2 + h2 * b2, x3 + h2 * b3, x4 + h2 * b4),
            (c0, c1, c2, c3, c4),
            force,
            p,
        )
        d0, d1, d2, d3, d4 = (
            v0 + dt * a3[0],
            v1 + dt * a3[1],
            v2 + dt * a3[2],
            v3 + dt * a3[3],
            v4 + dt * a3[4],
        )
        a4 = accelerations(
            (x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3, x4 + dt * c4),
            (d0, d1, d2, d3, d4),
            force,
            p,
        )
        x0 += h6 * (v0 + 2.0 * (b0 + c0) + d0)
        x1 += h6 * (v1 + 2.0 * (b1 + c1) + d1)
        x2 += h6 * (v2 + 2.0 * (b2 + c2) + d2)
        x3 += h6 * (v3 + 2.0 * (b3 + c3) + d3)
        x4 += h6 * (v4 + 2.0 * (b4 + c4) + d4)
        v0 += h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0])
        v1 += h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1])
        v2 += h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2])
        v3 += h6 * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3])
        v4 += h6 * (a1[4] + 2.0 * (a2[4] + a3[4]) + a4[4])
    return (x0, x1, x2, x3, x4, v0, v1, v2, v3, v4)
