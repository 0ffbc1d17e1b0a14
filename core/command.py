"""The live loop's view of Remark 1: a commanded world force -> limited force, attitude and normalised thrust.

A thin adapter over ``core/attitude.py`` (the one implementation of the force-to-attitude conversion, with
the vertical component kept first when saturating), phrased in the loop's terms: limits given as a
normalised hover thrust that holds ``total_mass`` kg, and a total function that never returns NaN.

World frame z up, body frame FLU, quaternions ``[w, x, y, z]`` body to world (docs/interfaces.md section 1).
Forces in N, masses in kg, angles in rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.attitude import DEFAULT_TILT_MAX, AttitudeLimits, force_to_attitude_thrust, quat_rotate
from core.attitude import limit_force as limit_force_vertical_first

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

LEVEL: Quat = (1.0, 0.0, 0.0, 0.0)

__all__ = ["LEVEL", "CommandLimits", "Quat", "force_to_attitude_thrust", "limit_force", "quat_rotate"]


@dataclass(frozen=True, slots=True)
class CommandLimits:
    """What the vehicle may be asked for.

    ``max_tilt_rad``: largest angle between the body z axis and world up (default 35 deg); ``hover_thrust``:
    the normalised thrust (0-1) that holds ``total_mass`` kg in hover under gravity ``g`` (m/s^2);
    ``max_thrust``: the largest normalised thrust commanded. The largest force is therefore
    ``max_thrust / hover_thrust * total_mass * g`` N.
    """

    total_mass: float
    g: float = 9.81
    hover_thrust: float = 0.5
    max_tilt_rad: float = DEFAULT_TILT_MAX
    max_thrust: float = 1.0

    @property
    def max_force(self) -> float:
        """The force in N that ``max_thrust`` produces."""
        return self.max_thrust / self.hover_thrust * self.total_mass * self.g


def limit_force(force: Vec3, limits: CommandLimits) -> Vec3:
    """``force`` (N, world) clipped to what the vehicle can produce, vertical component first
    (``core.attitude.limit_force``). A non-finite force gives the hover force."""
    if not all(math.isfinite(c) for c in force):
        return (0.0, 0.0, limits.total_mass * limits.g)
    bounds = AttitudeLimits(tilt_max=limits.max_tilt_rad, thrust_max=limits.max_force)
    return limit_force_vertical_first(force, bounds)[0]
