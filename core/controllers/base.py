"""What every controller consumes and produces: one tick's measurement in, a world force out."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, TypeVar

from core.model import Vec5
from core.params import Gains

Vec3 = tuple[float, float, float]
S = TypeVar("S")


@dataclass(frozen=True, slots=True)
class Measurement:
    """Generalised coordinates the controller acts on: ``q`` (m, rad) and ``dq`` (m/s, rad/s), world frame."""

    q: Vec5
    dq: Vec5


@dataclass(frozen=True, slots=True)
class Estimates:
    """Adaptive estimates: payload mass in kg, drag coefficients in N s/m."""

    m_p_hat: float
    c_x_hat: float
    c_y_hat: float
    c_z_hat: float


NO_ESTIMATES = Estimates(math.nan, math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """Commanded world force ``force`` in N (z up) and the estimates in force (NaN for non-adaptive laws)."""

    force: Vec3
    estimates: Estimates


class Controller(Protocol[S]):
    """A control law as a pure step: ``step(state, measurement, target, gains, dt) -> (output, state)``."""

    @property
    def name(self) -> str: ...

    def initial_state(self) -> S: ...

    def step(
        self, state: S, meas: Measurement, target: Vec3, gains: Gains, dt: float
    ) -> tuple[ControlOutput, S]:
        """One control tick; ``target`` is ``[x_d, y_d, z_d]`` in m, ``dt`` the tick length in s."""
        ...

    def estimates(self, state: S) -> Estimates: ...
