"""The attitude-lag plant in wind, with a rigid cable or one that can go slack.

``AttitudeCablePlant`` is ``core.cable.CablePlant`` (wind, turbulence, gusts, the hybrid cable, the thrust
cut) driven the way ``core.plant_attitude.AttitudeLagPlant`` drives the paper's model: the commanded force
becomes an attitude setpoint and a thrust (``attitude_from_force``, tilt and thrust limits, yaw ``yaw``), the
attitude follows the setpoint with the first-order lag ``tau`` (s) and the force on the plant is ``T b3(t)``
(N, world frame, z up) at each RK4 stage. The physics is the one kernel the engine flies,
``core.kernels.slack.hybrid_lag_advance``; the state adds the attitude (body FLU to world) and the thrust
applied over the last step to ``CableState``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core.attitude import AttitudeLimits, attitude_from_force
from core.cable import CablePlant, CableState, cable_plant_fields, floor_start
from core.frames import IDENTITY, Quat, level_attitude, thrust_axis
from core.kernels import slack as ks
from core.kernels.integrate import lag_force, lag_geodesic
from core.model import Vec5
from core.params import ParameterError
from core.plant_attitude import default_limits
from core.scenarios import Scenario

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class AttitudeCableState(CableState):
    """``CableState`` plus the attitude ``q`` (``[w, x, y, z]``) and the thrust ``thrust`` (N) applied over the
    last step (for reports; not a dynamic state)."""

    q: Quat = IDENTITY
    thrust: float = 0.0


@dataclass(frozen=True, slots=True, eq=False)
class AttitudeCablePlant(CablePlant):
    """``CablePlant`` behind an attitude lag ``tau`` (s) with the setpoint limits ``limits``, yaw ``yaw`` rad."""

    tau: float = 0.05
    limits: AttitudeLimits = AttitudeLimits()
    yaw: float = 0.0

    def __post_init__(self) -> None:
        CablePlant.__post_init__(self)
        if not (math.isfinite(self.tau) and 0.0 <= self.tau <= 5.0):
            raise ParameterError(f"attitude time constant tau={self.tau!r} s must lie in [0, 5]")

    def initial_state(self, q0: Vec5, dq0: Vec5) -> AttitudeCableState:
        """Level at yaw ``self.yaw``, taut with the generalised coordinates ``q0``, ``dq0`` (with a floor,
        maybe the payload lying on it: ``core.cable.floor_start``)."""
        x = floor_start(self.params, q0, dq0, self.ground_z, self.payload_start)
        return AttitudeCableState(x=x, q=level_attitude(self.yaw))

    def _setpoint(self, state: CableState, force: Vec3) -> tuple[Quat, float]:
        """The attitude and thrust (N) setpoint of ``force`` (N, world): hold the attitude, no thrust, when
        the force is not finite; no thrust in the thrust cut."""
        q = _attitude(state)
        sp = attitude_from_force(force, self.yaw, self.limits)
        q_sp, thrust = (sp.q, sp.thrust) if sp.valid else (q, self.limits.thrust_min)
        if self.thrust_cut is not None and ks.thrust_cut(state.t, *self.thrust_cut):
            thrust = 0.0
        return (float(q_sp[0]), float(q_sp[1]), float(q_sp[2]), float(q_sp[3])), float(thrust)

    def advance(self, state: CableState, force: Vec3, duration: float) -> AttitudeCableState:
        """Over ``duration`` s with the setpoint of the world force ``force`` (N) held."""
        q_sp, thrust = self._setpoint(state, force)
        return self.advance_setpoint(state, q_sp, thrust, duration)

    def advance_setpoint(
        self, state: CableState, q_sp: Quat, thrust: float, duration: float
    ) -> AttitudeCableState:
        """Over ``duration`` s with the attitude setpoint ``q_sp`` (body FLU to world) and the thrust ``thrust``
        (N, clipped to ``[0, limits.thrust_max]``) held: what an autopilot's attitude loop is given."""
        n = max(1, math.ceil(duration / self.physics_dt - 1e-9))
        x, q_end, t_cmd, impulse, loss, jerks = ks.hybrid_lag_advance(
            np.array(state.x),
            _attitude(state),
            (float(q_sp[0]), float(q_sp[1]), float(q_sp[2]), float(q_sp[3])),
            float(thrust),
            self.tau,
            self.limits.thrust_max,
            self._series(),
            self.wind_dt,
            state.t,
            self._record(),
            self.params.c_p,
            self.params.cable_e,
            self.cable == "hybrid",
            duration / n,
            n,
        )
        return AttitudeCableState(tuple(x.tolist()), state.t + duration, jerks, impulse, loss, q_end, t_cmd)

    def applied_force(self, state: CableState, force: Vec3) -> Vec3:
        """``T b3`` (N, world) at the start of a step toward the setpoint of ``force``: the thrust applied
        at once along the present attitude (what the cable's tension is read under)."""
        q_sp, thrust = self._setpoint(state, force)
        t_cmd, angle, axis, rot = lag_geodesic(_attitude(state), q_sp, thrust, self.limits.thrust_max)
        return lag_force(0.0, t_cmd, angle, axis, rot, self.tau)

    def attitude(self, state: AttitudeCableState) -> Quat:
        """The current attitude (body FLU to world)."""
        return state.q

    def thrust_vector(self, state: AttitudeCableState) -> Vec3:
        """``T b3`` (N, world) at the end of the last step."""
        b3 = thrust_axis(state.q)
        return (state.thrust * b3[0], state.thrust * b3[1], state.thrust * b3[2])


def _attitude(state: CableState) -> Quat:
    q = state.q if isinstance(state, AttitudeCableState) else IDENTITY
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def attitude_cable_plant(
    sc: Scenario, limits: AttitudeLimits | None = None, flight_seed: int = 0
) -> AttitudeCablePlant:
    """The richer plant of ``sc`` behind its attitude lag ``sc.attitude_tau`` (``core.cable.cable_plant`` for
    the attitude-lag plant); ``limits``: the setpoint limits (default ``default_limits(sc.plant)``)."""
    return AttitudeCablePlant(
        sc.plant,
        **cable_plant_fields(sc, flight_seed),
        tau=sc.attitude_tau,
        limits=limits if limits is not None else default_limits(sc.plant),
    )
