"""A plant that knows it has an attitude: the paper's Remark 3 assumption made explicit.

The paper (Remark 3) treats the commanded force as applied instantly. A real multirotor turns the force into
an attitude and a thrust (``core.attitude``), and its attitude loop follows the setpoint with some lag. Here
the attitude follows the setpoint as a first-order lag on the rotation (time constant ``tau``, s): with the
setpoint ``q_sp`` held over a control tick, the attitude moves along the geodesic from ``q`` to ``q_sp``
and the remaining angle decays as ``exp(-t / tau)``, i.e. the body rate is ``Log(q^-1 q_sp) / tau``. The
thrust is applied at once but saturates at ``limits.thrust_max``; the force on the 5-DOF model is
``T b3(q(t))`` (N, world frame, z up), integrated by RK4 at ``physics_dt`` with ``b3`` exact at each stage.

``advance(state, force, dt)`` keeps the ``Plant`` protocol of ``core.plant``: the force becomes a setpoint
through ``attitude_from_force`` (tilt and thrust limits, yaw ``yaw``). ``advance_setpoint`` takes an attitude
and a thrust directly (what an autopilot receives over MAVLink).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

from core.attitude import (
    IDENTITY,
    AttitudeLimits,
    Quat,
    attitude_from_force,
    level_attitude,
    matrix_from_quat,
    quat_conjugate,
    quat_from_axis_angle,
    quat_multiply,
    quat_normalize,
    quat_to_rotvec,
    thrust_axis,
)
from core.integrate import State, rk4_step
from core.model import Vec5, accelerations
from core.params import ParameterError, PlantParams
from core.plant import PayloadState

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class AttitudeState:
    """The 5-DOF state ``payload`` plus the attitude ``q`` (body FLU to world, ``[w, x, y, z]``) and the
    thrust ``thrust`` (N) applied over the last step (for reports; not a dynamic state)."""

    payload: PayloadState
    q: Quat = IDENTITY
    thrust: float = 0.0


def default_limits(params: PlantParams, tilt_max: float | None = None) -> AttitudeLimits:
    """Limits of a vehicle that hovers at half throttle: ``thrust_max = 2 (m_q + m_p) g``; tilt 35 deg."""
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
        t_cmd = min(self.limits.thrust_max, max(0.0, thrust)) if math.isfinite(thrust) else 0.0
        q0 = state.q
        q_target = quat_normalize(q_sp)
        # The geodesic from q0 to q_target, as a rotation vector in the body frame of q0.
        rv = quat_to_rotvec(quat_multiply(quat_conjugate(q0), q_target))
        angle = math.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2])
        if angle > 1e-12:
            ux, uy, uz = rv[0] / angle, rv[1] / angle, rv[2] / angle
        else:
            ux, uy, uz = 0.0, 0.0, 1.0
        tau = self.tau
        # Body z rotated about u by phi (Rodrigues): v = e_z cos + (u x e_z) sin + u u_z (1 - cos).
        # u x e_z = (uy, -ux, 0). b3(phi) = R(q0) v.
        r = matrix_from_quat(q0)

        def fraction(s: float) -> float:
            if tau <= 0.0:
                return 1.0
            return 1.0 - math.exp(-s / tau)

        def force_at(s: float) -> Vec3:
            phi = angle * fraction(s)
            c, sn = math.cos(phi), math.sin(phi)
            k = uz * (1.0 - c)
            vx, vy, vz = uy * sn + ux * k, -ux * sn + uy * k, c + uz * k
            return (
                t_cmd * (r[0][0] * vx + r[0][1] * vy + r[0][2] * vz),
                t_cmd * (r[1][0] * vx + r[1][1] * vy + r[1][2] * vz),
                t_cmd * (r[2][0] * vx + r[2][1] * vy + r[2][2] * vz),
            )

        p = self.params

        def deriv(x: State) -> State:
            q, dq = x[:5], x[5:10]
            return (*dq, *accelerations(q, dq, force_at(x[10]), p), 1.0)

        n = max(1, math.ceil(duration / self.physics_dt - 1e-9))
        h = duration / n
        x: State = (*state.payload.q, *state.payload.dq, 0.0)
        for _ in range(n):
            x = rk4_step(deriv, x, h)
        q_end = quat_normalize(
            quat_multiply(q0, quat_from_axis_angle((ux, uy, uz), angle * fraction(duration)))
        )
        payload = PayloadState(q=x[:5], dq=x[5:10])  # type: ignore[arg-type]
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
