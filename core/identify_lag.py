"""The attitude lag in plant identification: the force a lagging attitude applies for a logged command.

A vehicle with an attitude loop (``core.plant_attitude``) does not apply the commanded force ``f`` at once:
``f`` becomes an attitude setpoint and a thrust (``attitude_from_force``, within the tilt and thrust limits),
and the attitude follows the setpoint as a first-order lag of time constant ``tau`` (s). The force on eq 1 is
``T b3(t)`` (N, world frame, z up), which the plant's own kernel computes
(``core.kernels.integrate.lag_force_series``); ``core.identify`` fits ``tau`` through it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.kernels.integrate import lag_force_series

Array = NDArray[np.float64]

#: The attitude lag's name (a ``scenario`` key), its search range in s, and when its iteration stops (s).
LAG_NAME = "attitude_tau"
LAG_RANGE = (0.0, 1.0)
LAG_TOL = 1e-5
LAG_ITERATIONS = 6


@dataclass(frozen=True, slots=True)
class LagModel:
    """How the vehicle turned the commanded force into an attitude (``core.plant_attitude``): the tilt limit
    ``tilt_max`` (rad), the thrust limit ``thrust_max`` (N), the yaw ``yaw`` (rad) and the lag ``tau`` (s)
    the search starts from."""

    tilt_max: float
    thrust_max: float
    tau: float = 0.05
    yaw: float = 0.0


def lag_force_and_slope(force: Array, h: float, lag: LagModel, tau: float) -> tuple[Array, Array]:
    """The mean force (N) the lag ``tau`` s applies over each interval of ``h`` s for the commanded ``force``
    (``(n, 3)``, N, held from sample to sample), and its derivative in ``tau`` (N/s, central differences,
    one-sided at ``tau = 0``)."""
    tau = max(tau, 0.0)
    d = 1e-3 * max(tau, 1e-2)
    lo, hi = max(tau - d, 0.0), tau + d

    def series(t: float) -> Array:
        return lag_force_series(force, h, t, lag.yaw, lag.tilt_max, lag.thrust_max)

    return series(tau), (series(hi) - series(lo)) / (hi - lo)
