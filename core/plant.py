"""Simulated plants behind one small protocol, so the control loop never knows which physics it drives.

A plant is a frozen value (its parameters); its state is a separate frozen value that ``advance`` returns
anew. Forces are world-frame newtons, held constant over ``advance``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Protocol, TypeVar

from core.kernels.integrate import payload_advance
from core.kernels.jit import FastCall
from core.kernels.layout import plant_record
from core.model import Vec5
from core.params import PlantParams

Vec3 = tuple[float, float, float]
S = TypeVar("S")

_advance = FastCall(payload_advance, (0.0,) * 10, (0.0, 0.0, 0.0), plant_record(PlantParams()), 1e-3, 1e-3)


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
        """RK4 substeps of at most ``physics_dt`` s over ``duration`` s (``core.kernels.integrate``)."""
        f = (force[0], force[1], force[2])
        x = _advance(state.q + state.dq, f, plant_record(self.params), duration, self.physics_dt)
        return PayloadState(q=x[:5], dq=x[5:])

    def coordinates(self, state: PayloadState) -> PayloadState:
        return state

    def kick(self, state: PayloadState, dgamma_x: float, dgamma_y: float) -> PayloadState:
        dq = state.dq
        return PayloadState(q=state.q, dq=(dq[0], dq[1], dq[2], dq[3] + dgamma_x, dq[4] + dgamma_y))

    def with_params(self, params: PlantParams) -> PayloadPlant:
        return dataclasses.replace(self, params=params)
