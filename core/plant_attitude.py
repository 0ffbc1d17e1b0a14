"""A plant that knows it has an attitude: the paper's Remark 3 assumption made explicit.

The paper (Remark 3) treats the commanded force as applied instantly. A real multirotor turns the force into
an attitude and a thrust (``core.attitude``), and its attitude loop follows the setpoint with some lag. Here
the attitude follows the setpoint as a first-order lag on the rotation (time constant ``tau``, s): with the
setpoint ``q_sp`` held over a control tick, the attitude moves along the geodesic from ``q`` to ``q_sp``
and the remaining angle decays as ``exp(-t / tau)``, i.e. the body rate is ``Log(q^-1 q_sp) / tau``. The
thrust is applied at once but saturates at ``limits.thrust_max``; the force on the 5-DOF model is
``T b3(q(t))`` (N, world frame, z up), integrated by RK4 at ``physics_dt`` with ``b3`` exact at each stage
(the compiled kernel ``core.kernels.integrate.attitude_lag_advance``).

``advance(state, force, dt)`` keeps the ``Plant`` protocol of ``core.plant``: the force becomes a setpoint
through ``attitude_from_force`` (tilt and thrust limits, yaw ``yaw``). ``advance_setpoint`` takes an attitude
and a thrust directly (what an autopilot receives over MAVLink).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from core.attitude import AttitudeLimits, attitude_from_force
from core.frames import IDENTITY, Quat, level_attitude, thrust_axis
from core.kernels.integrate import attitude_lag_advance
from core.kernels.jit import FastCall
from core.kernels.layout import plant_record
from core.model import Vec5
from core.params import ParameterError, PlantParams
from core.plant import PayloadState

Vec3 = tuple[float, float, float]

_advance = FastCall(
    attitude_lag_advance,
    (0.0,) * 10,
    IDENTITY,
    IDENTITY,
    1.0,
    0.05,
    2.0,
    plant_record(PlantParams()),
    1e-3,
    1e-3,
)


@dataclass(frozen=True, slots=True)
class AttitudeState:
    """The 5-DOF state ``payload`` plus the attitude ``q`` (body FLU to world, ``[w, x, y, z]``) and the
    thrust ``thrust`` (N) applied over the last step (for reports; not a dynamic state)."""

    payload: PayloadState
    q: Quat = IDENTITY
    thrust: float = 0.0


def default_limits(params: PlantParams, tilt_max: float | None = None) -> AttitudeLimits:
    """Limits of a vehicle that hovers at half throttle: ``thrust_max = 2 (m_q + m_p) g``; tilt ``tilt_max``
    rad (35 deg when None)."""
    t_max = 2.0 * (params.m_q + params.m_p) * params.g
    if tilt_max is None:
        return AttitudeLimits(thrust_max=t_max)
    return AttitudeLimits(tilt_max=tilt_max, thrust_max=t_max)


@dataclass(frozen=True, slots=True)
class AttitudeLagPlant:
    """The paper's model driven by ``T b3``, with a first-order attitude lag ``tau`` (s) and saturated thrust.

    ``tau = 0`` makes the attitude follow the setpoint at once (the point plant plus the tilt and thrust
    limits). ``yaw`` (rad, world) is the yaw setpoint used when ``advance`` receives a force.
    """

    params: PlantParams = PlantParams()
    tau: float = 0.05
    limits: AttitudeLimits = AttitudeLimits()
    yaw: float = 0.0
    physics_dt: float = 1e-3

    def __post_init__(self) -> None:
        if not (math.isfinite(self.tau) and 0.0 <= self.tau <= 5.0):
            raise ParameterError(f"attitude time constant tau={self.tau!r} s must lie in [0, 5]")
        if not (math.isfinite(self.physics_dt) and self.physics_dt > 0.0):
            raise ParameterError("physics_dt must be positive")

    @staticmethod
    def for_params(params: PlantParams, tau: float = 0.05, physics_dt: float = 1e-3) -> AttitudeLagPlant:
        """The plant for ``params`` with ``default_limits(params)``."""
        return AttitudeLagPlant(params=params, tau=tau, limits=default_limits(params), physics_dt=physics_dt)

    def initial_state(self, q0: Vec5, dq0: Vec5) -> AttitudeState:
        """Start level at yaw ``self.yaw`` with the generalised coordinates ``q0``, ``dq0``."""
        payload = PayloadState(q=tuple(map(float, q0)), dq=tuple(map(float, dq0)))  # type: ignore[arg-type]
        return AttitudeState(payload=payload, q=level_attitude(self.yaw), thrust=0.0)

    def advance(self, state: AttitudeState, force: Vec3, duration: float) -> AttitudeState:
        """Integrate over ``duration`` s with the setpoint derived from the world force ``force`` (N)."""
        sp = attitude_from_force(force, self.yaw, self.limits)
        if not sp.valid:  # a non-finite force: hold the attitude, no thrust
            return self.advance_setpoint(state, state.q, self.limits.thrust_min, duration)
        return self.advance_setpoint(state, sp.q, sp.thrust, duration)

    def advance_setpoint(
        self, state: AttitudeState, q_sp: Sequence[float], thrust: float, duration: float
    ) -> AttitudeState:
        """Integrate over ``duration`` s with the attitude setpoint ``q_sp`` (body FLU to world) and the
        thrust setpoint ``thrust`` (N, clipped to ``[0, limits.thrust_max]``) held constant."""
        x, q_end, t_cmd = _advance(
            (*state.payload.q, *state.payload.dq),
            (state.q[0], state.q[1], state.q[2], state.q[3]),
            (float(q_sp[0]), float(q_sp[1]), float(q_sp[2]), float(q_sp[3])),
            float(thrust),
            self.tau,
            self.limits.thrust_max,
            plant_record(self.params),
            duration,
            self.physics_dt,
        )
        payload = PayloadState(q=x[:5], dq=x[5:10])
        return AttitudeState(payload=payload, q=q_end, thrust=t_cmd)

    def coordinates(self, state: AttitudeState) -> PayloadState:
        return state.payload

    def kick(self, state: AttitudeState, dgamma_x: float, dgamma_y: float) -> AttitudeState:
        dq = state.payload.dq
        payload = PayloadState(
            q=state.payload.q, dq=(dq[0], dq[1], dq[2], dq[3] + dgamma_x, dq[4] + dgamma_y)
        )
        return dataclasses.replace(state, payload=payload)

    def with_params(self, params: PlantParams) -> AttitudeLagPlant:
        return dataclasses.replace(self, params=params)

    def attitude(self, state: AttitudeState) -> Quat:
        """The current attitude (body FLU to world)."""
        return state.q

    def applied_force(self, state: AttitudeState) -> Vec3:
        """``T b3`` (N, world) at the end of the last step."""
        b3 = thrust_axis(state.q)
        return (state.thrust * b3[0], state.thrust * b3[1], state.thrust * b3[2])
