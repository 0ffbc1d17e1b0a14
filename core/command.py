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
from core.kernels import attitude as _k
from core.kernels.jit import FastCall
from core.params import ParameterError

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

    def __post_init__(self) -> None:
        # Checked once here, so that the loop's tick, which uses them every time, need not.
        for name in ("total_mass", "g", "hover_thrust", "max_thrust"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ParameterError(f"command limit {name} = {v!r} must be a positive number")
        AttitudeLimits(tilt_max=self.max_tilt_rad, thrust_max=self.max_force)  # the tilt in (0, 89) deg

    @property
    def max_force(self) -> float:
        """The force in N that ``max_thrust`` produces."""
        return self.max_thrust / self.hover_thrust * self.total_mass * self.g


def limit_force(force: Vec3, limits: CommandLimits) -> Vec3:
    """``force`` (N, world) clipped to what the vehicle can produce, vertical component first
    (``core.attitude.limit_force``). A non-finite force gives the hover force."""
    fx, fy, fz = force
    if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(fz)):
        return (0.0, 0.0, limits.total_mass * limits.g)
    lx, ly, lz, _changed = _limit_vertical_first(
        float(fx), float(fy), float(fz), limits.max_tilt_rad, 0.0, limits.max_force
    )
    return (lx, ly, lz)


#: ``core.kernels.attitude.limit_force`` (``core.attitude.limit_force`` without its ``AttitudeLimits``, whose
#: checks ``CommandLimits`` made once).
_limit_vertical_first = FastCall(_k.limit_force, 0.0, 0.0, 1.0, 0.6, 0.0, 2.0)
