"""World force to body attitude and thrust (paper Remark 1), the thrust models, and the hover-throttle fit.

The controller outputs a world-frame force ``f`` (N, world frame z up). A multirotor realises a force only
along its thrust axis ``b3`` (body z, FLU), so ``f`` becomes an attitude whose ``b3`` points along ``f`` and a
thrust magnitude ``T = |f|``, after the tilt and thrust limits. The yaw is free and comes from a setpoint.

Conventions as in ``core.frames`` (docs/interfaces.md sections 1 and 5): quaternions ``[w, x, y, z]`` body
(FLU) to world (z up); MAVLink's NED/FRD is the rotation by pi about x. The quaternion and frame algebra
lives in ``core.frames`` and is re-exported here. The force limit and the force-to-attitude conversion are
the compiled kernels of ``core.kernels.attitude``, the one implementation the live command path, the
attitude-lag plant and the engine's vehicle limits share.

Everything here is pure and total: functions never return NaN for finite input, and the force conversion
returns a flagged safe setpoint (``valid=False``) for a non-finite force instead of raising.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from core.frames import (
    IDENTITY,
    Mat3,
    Quat,
    Vec3,
    euler_from_quat,
    level_attitude,
    matrix_from_quat,
    quat_angle_between,
    quat_conjugate,
    quat_from_axis_angle,
    quat_from_euler,
    quat_from_matrix,
    quat_is_valid,
    quat_multiply,
    quat_ned_to_world,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_to_rotvec,
    quat_world_to_ned,
    thrust_axis,
    tilt_angle,
    vector_flu_to_frd,
    vector_frd_to_flu,
    vector_ned_to_world,
    vector_world_to_ned,
    yaw_ned_to_world,
    yaw_world_to_ned,
)
from core.kernels import attitude as _k
from core.kernels.jit import FastCall
from core.params import ParameterError

__all__ = [  # the frame algebra lives in core.frames; re-exported for the modules that import it from here
    "IDENTITY",
    "AttitudeError",
    "AttitudeLimits",
    "AttitudeSetpoint",
    "HoverEstimator",
    "HoverFit",
    "Mat3",
    "Quat",
    "ThrustModel",
    "Vec3",
    "attitude_from_force",
    "attitude_from_yaw_and_axis",
    "estimate_hover_throttle",
    "euler_from_quat",
    "force_from_attitude",
    "force_to_attitude_thrust",
    "level_attitude",
    "limit_force",
    "matrix_from_quat",
    "quat_angle_between",
    "quat_conjugate",
    "quat_from_axis_angle",
    "quat_from_euler",
    "quat_from_matrix",
    "quat_is_valid",
    "quat_multiply",
    "quat_ned_to_world",
    "quat_normalize",
    "quat_rotate",
    "quat_slerp",
    "quat_to_rotvec",
    "quat_world_to_ned",
    "thrust_axis",
    "tilt_angle",
    "vector_flu_to_frd",
    "vector_frd_to_flu",
    "vector_ned_to_world",
    "vector_world_to_ned",
    "yaw_ned_to_world",
    "yaw_world_to_ned",
]

_limit = FastCall(_k.limit_force, 0.0, 0.0, 1.0, 0.6, 0.0, 2.0)
_from_force = FastCall(_k.attitude_from_force, 0.0, 0.0, 1.0, 0.0, 0.6, 0.0, 2.0)
_from_axis = FastCall(_k.attitude_from_yaw_and_axis, (0.0, 0.0, 1.0), 0.0)
DEFAULT_TILT_MAX = math.radians(35.0)
#: Hover weight of the paper's vehicle with the nominal payload, ``(m_q + m_p) g`` in N.
NOMINAL_HOVER_THRUST = (1.0082 + 0.0761) * 9.81


class AttitudeError(ValueError):
    """Data that cannot give an estimate (too few or degenerate samples)."""


# --------------------------------------------------------------------------------------------------------
# Thrust models: normalised throttle in [0, 1] <-> thrust in N.


@dataclass(frozen=True, slots=True)
class ThrustModel:
    """Map between collective thrust ``T`` (N) and the normalised thrust ``u`` in ``[0, 1]`` of MAVLink.

    ``kind="linear"``: ``T = T_h u / u_h`` (PX4 with its thrust curve ``THR_MDL_FAC`` set, ArduPilot with
    ``MOT_THST_EXPO`` linearising thrust). ``kind="quadratic"``: ``T = T_h (u / u_h)^2`` (thrust of an
    un-linearised propeller grows with the square of the command). ``hover_throttle`` ``u_h`` is the
    normalised thrust that holds ``hover_thrust`` ``T_h`` (N), e.g. PX4 ``MPC_THR_HOVER`` or ArduPilot
    ``MOT_THST_HOVER`` measured with the payload on.
    """

    kind: Literal["linear", "quadratic"] = "linear"
    hover_throttle: float = 0.5
    hover_thrust: float = NOMINAL_HOVER_THRUST

    def __post_init__(self) -> None:
        if self.kind not in ("linear", "quadratic"):
            raise ParameterError(f"thrust model must be 'linear' or 'quadratic', got {self.kind!r}")
        if not (math.isfinite(self.hover_throttle) and 0.05 <= self.hover_throttle <= 0.95):
            raise ParameterError(f"hover throttle {self.hover_throttle!r} must lie in [0.05, 0.95]")
        if not (math.isfinite(self.hover_thrust) and self.hover_thrust > 0.0):
            raise ParameterError(f"hover thrust {self.hover_thrust!r} N must be positive")

    @property
    def max_thrust(self) -> float:
        """Thrust at full throttle ``u = 1``, N."""
        r = 1.0 / self.hover_throttle
        return self.hover_thrust * (r if self.kind == "linear" else r * r)

    def throttle(self, thrust: float) -> float:
        """Normalised thrust in ``[0, 1]`` for ``thrust`` N (clipped; 0 for a non-finite value)."""
        if not math.isfinite(thrust) or thrust <= 0.0:
            return 0.0
        ratio = thrust / self.hover_thrust
        u = self.hover_throttle * (ratio if self.kind == "linear" else math.sqrt(ratio))
        return min(1.0, u)

    def thrust(self, throttle: float) -> float:
        """Thrust in N for the normalised ``throttle`` (clipped to ``[0, 1]``; 0 for a non-finite value)."""
        if not math.isfinite(throttle):
            return 0.0
        r = min(1.0, max(0.0, throttle)) / self.hover_throttle
        return self.hover_thrust * (r if self.kind == "linear" else r * r)


# --------------------------------------------------------------------------------------------------------
# Force -> attitude and thrust.


@dataclass(frozen=True, slots=True)
class AttitudeLimits:
    """Limits on the attitude setpoint: ``tilt_max`` in rad (angle of ``b3`` from up), thrust in N.

    ``thrust_max`` defaults to twice the nominal hover weight, matching ``ThrustModel()``'s full throttle.
    """

    tilt_max: float = DEFAULT_TILT_MAX
    thrust_min: float = 0.0
    thrust_max: float = 2.0 * NOMINAL_HOVER_THRUST

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tilt_max) and 0.0 < self.tilt_max < math.radians(89.0)):
            raise ParameterError(f"tilt limit {math.degrees(self.tilt_max):g} deg must lie in (0, 89)")
        if not (math.isfinite(self.thrust_min) and self.thrust_min >= 0.0):
            raise ParameterError(f"minimum thrust {self.thrust_min!r} N must be >= 0")
        if not (math.isfinite(self.thrust_max) and self.thrust_max > self.thrust_min):
            raise ParameterError(f"maximum thrust {self.thrust_max!r} N must exceed the minimum thrust")

    @staticmethod
    def for_model(
        model: ThrustModel, tilt_max: float = DEFAULT_TILT_MAX, thrust_min: float = 0.0
    ) -> AttitudeLimits:
        """Limits whose maximum thrust is the full throttle of ``model``."""
        return AttitudeLimits(tilt_max=tilt_max, thrust_min=thrust_min, thrust_max=model.max_thrust)


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """An attitude and thrust setpoint derived from a world force.

    ``q``: body (FLU) to world attitude; ``thrust``: N along ``b3``; ``force``: the force the setpoint
    realises, ``thrust * b3`` (N, world), equal to the requested force unless a limit acted
    (``saturated``). ``valid`` is False when the requested force was not finite: the setpoint is then level
    at the minimum thrust and the caller must decide what to send instead.
    """

    q: Quat
    thrust: float
    force: Vec3
    saturated: bool = False
    valid: bool = True
    tilt: float = field(default=0.0, compare=False)


def attitude_from_yaw_and_axis(b3: Sequence[float], yaw: float) -> Quat:
    """The attitude whose thrust axis is the unit vector ``b3`` (world) and whose ZYX yaw is ``yaw`` rad.

    ``b1 = normalize(y_c x b3)``, ``b2 = b3 x b1`` with ``y_c = (-sin yaw, cos yaw, 0)``: ``b1`` stays in the
    vertical plane of heading ``yaw``, so the Euler yaw of the result is exactly ``yaw``.
    """
    return _from_axis((float(b3[0]), float(b3[1]), float(b3[2])), float(yaw))


def limit_force(force: Sequence[float], limits: AttitudeLimits) -> tuple[Vec3, bool]:
    """The force (N, world) nearest to ``force`` that the limits allow, vertical component first.

    1. ``f_z`` is clipped to ``[thrust_min, thrust_max]`` (a multirotor cannot push down);
    2. the horizontal part keeps its direction and is shortened to the smaller of ``f_z tan(tilt_max)``
       (tilt limit) and ``sqrt(thrust_max^2 - f_z^2)`` (what thrust is left after holding ``f_z``).
    Returns the force and whether it changed (``core.kernels.attitude.limit_force``).
    """
    fx, fy, fz, changed = _limit(
        float(force[0]),
        float(force[1]),
        float(force[2]),
        limits.tilt_max,
        limits.thrust_min,
        limits.thrust_max,
    )
    return (fx, fy, fz), changed


def attitude_from_force(
    force: Sequence[float], yaw: float = 0.0, limits: AttitudeLimits = AttitudeLimits()
) -> AttitudeSetpoint:
    """Attitude (thrust axis along the limited force) and thrust for the world force ``force`` (N).

    ``yaw`` in rad (world frame, from x toward y). Non-finite ``force`` gives ``valid=False`` and a level
    attitude at ``limits.thrust_min``; a non-finite yaw is taken as 0 (``core.kernels.attitude``).
    """
    if len(force) != 3:
        t = limits.thrust_min
        return AttitudeSetpoint(level_attitude(yaw), t, (0.0, 0.0, t), saturated=True, valid=False)
    valid, q, thrust, f, saturated, tilt = _from_force(
        float(force[0]),
        float(force[1]),
        float(force[2]),
        float(yaw),
        limits.tilt_max,
        limits.thrust_min,
        limits.thrust_max,
    )
    return AttitudeSetpoint(q, thrust, f, saturated=saturated, valid=valid, tilt=tilt)


def force_from_attitude(q: Sequence[float], thrust: float) -> Vec3:
    """The world force ``thrust * b3(q)`` (N) of an attitude and a thrust."""
    b3 = thrust_axis(q)
    return (thrust * b3[0], thrust * b3[1], thrust * b3[2])


# --------------------------------------------------------------------------------------------------------
# Hover throttle from flight data.


@dataclass(frozen=True, slots=True)
class HoverFit:
    """A least-squares thrust gain and the hover throttle it implies.

    ``gain``: N per unit throttle (linear) or per unit throttle squared (quadratic); ``hover_throttle``:
    the throttle that holds ``mass * g``; ``rms_residual``: N; ``samples``: how many samples were used.
    """

    kind: str
    gain: float
    hover_throttle: float
    rms_residual: float
    samples: int

    def model(self, hover_thrust: float) -> ThrustModel:
        """The thrust model of this fit, for the weight ``hover_thrust`` (N) it was estimated at."""
        return ThrustModel(
            kind="linear" if self.kind == "linear" else "quadratic",
            hover_throttle=self.hover_throttle,
            hover_thrust=hover_thrust,
        )


def estimate_hover_throttle(
    throttle: ArrayLike,
    b3_z: ArrayLike,
    accel_z: ArrayLike,
    mass: float,
    g: float = 9.81,
    kind: Literal["linear", "quadratic"] = "linear",
    vel_z: ArrayLike | None = None,
    c_z: float = 0.0,
    min_samples: int = 20,
) -> HoverFit:
    """Hover throttle from flight data, by least squares on the vertical force balance.

    Each sample gives ``m (a_z + g) + c_z v_z = k phi(u) b3_z`` with ``phi(u) = u`` (linear) or ``u^2``
    (quadratic): ``throttle`` the normalised thrust sent, ``b3_z`` the z component of the thrust axis (cosine
    of the tilt, from the autopilot's attitude), ``accel_z`` the vertical acceleration in m/s^2 (z up) of the
    centre of mass of everything the rotors carry, ``mass`` that total mass in kg (quad plus payload),
    ``vel_z`` the vertical velocity (m/s) when a drag ``c_z`` (N s/m) is to be accounted for. The fit gives
    ``k`` and the hover throttle ``phi^-1(m g / k)``. Non-finite samples and samples at zero throttle are
    dropped. Raises ``AttitudeError`` when fewer than ``min_samples`` remain.
    """
    u = np.asarray(throttle, dtype=float).ravel()
    c = np.asarray(b3_z, dtype=float).ravel()
    a = np.asarray(accel_z, dtype=float).ravel()
    v = np.zeros_like(a) if vel_z is None else np.asarray(vel_z, dtype=float).ravel()
    if not (u.size == c.size == a.size == v.size):
        raise AttitudeError("throttle, b3_z, accel_z (and vel_z) must have the same length")
    if not (math.isfinite(mass) and mass > 0.0 and math.isfinite(g) and g > 0.0):
        raise AttitudeError("mass and g must be positive")
    if kind not in ("linear", "quadratic"):
        raise AttitudeError(f"thrust model must be 'linear' or 'quadratic', got {kind!r}")
    ok = np.isfinite(u) & np.isfinite(c) & np.isfinite(a) & np.isfinite(v) & (u > 1e-3) & (c > 0.2)
    if int(ok.sum()) < min_samples:
        raise AttitudeError(f"only {int(ok.sum())} usable samples (need {min_samples})")
    phi = u[ok] if kind == "linear" else u[ok] ** 2
    x = phi * c[ok]
    y = mass * (a[ok] + g) + c_z * v[ok]
    k = float(np.dot(x, y) / np.dot(x, x))
    if not k > 0.0:
        raise AttitudeError("the data do not give a positive thrust gain")
    hover_phi = mass * g / k
    hover = hover_phi if kind == "linear" else math.sqrt(hover_phi)
    rms = float(np.sqrt(np.mean((y - k * x) ** 2)))
    return HoverFit(kind=kind, gain=k, hover_throttle=hover, rms_residual=rms, samples=int(ok.sum()))


@dataclass(frozen=True, slots=True)
class HoverEstimator:
    """Recursive form of ``estimate_hover_throttle`` for the live loop, with exponential forgetting.

    ``sxx``, ``sxy`` are the discounted sums of the regression; ``forgetting`` in ``(0, 1]`` per sample
    (0.999 at 100 Hz forgets with a 10 s time constant). ``update`` returns a new value.
    """

    kind: Literal["linear", "quadratic"] = "linear"
    forgetting: float = 0.999
    sxx: float = 0.0
    sxy: float = 0.0
    samples: int = 0

    def update(
        self, throttle: float, b3_z: float, accel_z: float, mass: float, g: float = 9.81
    ) -> HoverEstimator:
        """Add one sample (same meaning as in ``estimate_hover_throttle``); bad samples are ignored."""
        vals = (throttle, b3_z, accel_z, mass, g)
        if not all(math.isfinite(x) for x in vals) or throttle <= 1e-3 or b3_z <= 0.2 or mass <= 0.0:
            return self
        x = (throttle if self.kind == "linear" else throttle * throttle) * b3_z
        y = mass * (accel_z + g)
        lam = self.forgetting
        return HoverEstimator(
            kind=self.kind,
            forgetting=lam,
            sxx=lam * self.sxx + x * x,
            sxy=lam * self.sxy + x * y,
            samples=self.samples + 1,
        )

    def hover_throttle(self, mass: float, g: float = 9.81) -> float | None:
        """The current estimate for total mass ``mass`` kg, or None before any usable sample."""
        if self.samples == 0 or self.sxx <= 0.0 or self.sxy <= 0.0:
            return None
        hover_phi = mass * g * self.sxx / self.sxy
        return hover_phi if self.kind == "linear" else math.sqrt(hover_phi)


def force_to_attitude_thrust(
    force_world: Vec3,
    yaw: float,
    total_mass_estimate: float,
    g: float,
    hover_thrust: float,
    max_tilt_rad: float = DEFAULT_TILT_MAX,
    max_thrust: float = 1.0,
) -> tuple[Quat, float]:
    """Attitude (``[w, x, y, z]``, FLU body to world) and normalised thrust for ``force_world`` (N).

    The signature of ``core.command.force_to_attitude_thrust`` (the live loop's entry point), computed with
    this module's limits: the linear thrust model in which the normalised ``hover_thrust`` holds
    ``total_mass_estimate * g`` N, a tilt limit ``max_tilt_rad`` and a thrust limit ``max_thrust`` (0-1),
    the vertical component kept first. Total: a non-finite force or yaw gives a level attitude at the hover
    thrust; parameters no vehicle has (non-positive weight, hover thrust outside (0, 1)) give the level
    attitude and the hover thrust clipped to ``[0, max_thrust]``.
    """
    u_max = min(1.0, max(0.0, max_thrust)) if math.isfinite(max_thrust) else 0.0
    hover = min(max(hover_thrust, 0.0), u_max) if math.isfinite(hover_thrust) else 0.0
    weight = total_mass_estimate * g
    tilt = max_tilt_rad if math.isfinite(max_tilt_rad) else DEFAULT_TILT_MAX
    tilt = min(max(tilt, math.radians(1.0)), math.radians(80.0))
    usable = math.isfinite(weight) and weight > 0.0 and 0.0 < hover_thrust < 1.0 and u_max > 0.0
    if not usable or not math.isfinite(yaw) or not all(math.isfinite(c) for c in force_world):
        return level_attitude(yaw), hover
    t_max = weight * u_max / hover_thrust
    # ``attitude_from_force`` without its two dataclasses (this runs once per command): the limits are
    # valid by construction (tilt in [1, 80] deg, 0 < t_max < inf) and the force is finite.
    _valid, q, thrust, _f, _saturated, _tilt = _from_force(
        float(force_world[0]), float(force_world[1]), float(force_world[2]), float(yaw), tilt, 0.0, t_max
    )
    return q, min(u_max, hover_thrust * thrust / weight)
