"""Simulated plants behind one small protocol, so the control loop never knows which physics it drives.

A plant is a frozen value (its parameters); its state is a separate frozen value that ``advance`` returns
anew. Forces are world-frame newtons, held constant over ``advance``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Protocol, TypeVar

from core.integrate import State, rk4_step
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
        p = self.params

        def deriv(x: State) -> State:
            q, dq = x[:5], x[5:]
            return dq + accelerations(q, dq, force, p)

        n = max(1, math.ceil(duration / self.physics_dt - 1e-9))
        dt = duration / n
        x: State = state.q + state.dq
        for _ in range(n):
            x = rk4_step(deriv, x, dt)
        return PayloadState(q=x[:5], dq=x[5:])  # type: ignore[arg-type]

    def coordinates(self, state: PayloadState) -> PayloadState:
        return state

    def kick(self, state: PayloadState, dgamma_x: float, dgamma_y: float) -> PayloadState:
        dq = state.dq
        return PayloadState(q=state.q, dq=(dq[0], dq[1], dq[2], dq[3] + dgamma_x, dq[4] + dgamma_y))

    def with_params(self, params: PlantParams) -> PayloadPlant:
        return dataclasses.replace(self, params=params)
