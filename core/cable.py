"""The richer simulated plant: the 5-DOF model in wind, with a rigid cable or one that can go slack.

``CablePlant`` keeps the ``core.plant.Plant`` protocol over the kernels of ``core.kernels.slack`` (the physics,
its switching rules and the drag model are described there) and ``core.kernels.wind``. Its state is a frozen
``CableState``: the flat hybrid state (``x``), the flight time ``t`` (s, for the wind) and what the last
``advance`` did to the cable (jerks, impulse N s, energy lost J). Positions in m, velocities in m/s, forces in
N, world frame, z up.

``plant.c_p`` (kg/m) defaults to a sphere of water (1000 kg/m^3) of the default payload's mass, 0.0761 kg,
i.e. 5.26 cm across, with drag coefficient 0.47 in air of 1.225 kg/m^3: ``c_p = 1/2 rho C_d A``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from core.estimation import EstimatorConfig
from core.kernels import slack as ks
from core.kernels.layout import plant_record
from core.params import ParameterError, PlantParams
from core.plant import PayloadState, Plant
from core.scenarios import CABLE_MODELS, Scenario
from core.wind import WIND_RATE, WindSpec, dryden_low_altitude, wind_series

Array = NDArray[np.float64]
Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]

AIR_DENSITY = 1.225  # kg/m^3, sea level
SPHERE_DRAG_COEFFICIENT = 0.47
PAYLOAD_DENSITY = 1000.0  # kg/m^3
#: A measured quad-payload distance shorter than ``l`` by more than this fraction counts as slack (live; the
#: estimator's ``EstimatorConfig.slack_fraction``).
LIVE_SLACK_FRACTION = EstimatorConfig().slack_fraction
_STILL_AIR = np.zeros((1, 3))


def sphere_drag_coefficient(
    mass: float, density: float = PAYLOAD_DENSITY, c_d: float = SPHERE_DRAG_COEFFICIENT
) -> float:
    """``c_p = 1/2 rho_air C_d A`` (kg/m) of a sphere of ``mass`` kg and ``density`` kg/m^3."""
    diameter = (6.0 * mass / (math.pi * density)) ** (1.0 / 3.0)
    return 0.5 * AIR_DENSITY * c_d * math.pi * diameter * diameter / 4.0


DEFAULT_C_P = sphere_drag_coefficient(0.0761)


@dataclass(frozen=True, slots=True)
class CableState:
    """The hybrid state ``x`` (``core.kernels.slack`` layout), flight time ``t`` (s) and the last step's jerks."""

    x: tuple[float, ...]
    t: float = 0.0
    jerks: int = 0
    impulse: float = 0.0
    energy_lost: float = 0.0

    @property
    def slack(self) -> bool:
        return self.x[ks.X_MODE] != ks.TAUT


@dataclass(frozen=True, slots=True, eq=False)
class CablePlant:
    """The 5-DOF model in the wind ``wind`` (m/s, world, sampled every ``wind_dt`` s from t = 0; None: still
    air), with a ``rigid`` or ``hybrid`` cable; payload drag ``params.c_p`` (kg/m), restitution
    ``params.cable_e``."""

    params: PlantParams = PlantParams()
    cable: str = "hybrid"
    wind: Array | None = field(default=None, repr=False)
    wind_dt: float = 1.0 / WIND_RATE
    physics_dt: float = 1e-3
    #: ``(start, duration)`` s in which the plant loses its thrust (whatever the command), or None.
    thrust_cut: tuple[float, float] | None = None
    #: The floor's height (m, world z) or None (no floor; the floor needs ``cable="hybrid"``), and where the
    #: payload lies on it at the start (``floor_start``).
    ground_z: float | None = None
    payload_start: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.cable not in CABLE_MODELS:
            raise ParameterError(
                f"scenario.cable must be one of {', '.join(CABLE_MODELS)}, got {self.cable!r}"
            )
        if self.ground_z is not None and self.cable != "hybrid":
            raise ParameterError("a floor (scenario.ground_z) needs the hybrid cable: it goes slack on it")

    def _record(self) -> Array:
        return np.array(plant_record(self.params, self.ground_z), dtype=np.float64)

    def _series(self) -> Array:
        return _STILL_AIR if self.wind is None else self.wind

    def initial_state(self, q0: Vec5, dq0: Vec5) -> CableState:
        """Taut at ``q0``, ``dq0``; with a floor, maybe the payload lying on it (``floor_start``)."""
        return CableState(x=floor_start(self.params, q0, dq0, self.ground_z, self.payload_start))

    def advance(self, state: CableState, force: Vec3, duration: float) -> CableState:
        n = max(1, math.ceil(duration / self.physics_dt - 1e-9))
        f = self.applied_force(state, force)
        x, impulse, loss, jerks = ks.hybrid_advance(
            np.array(state.x),
            f,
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
        return CableState(tuple(x.tolist()), state.t + duration, jerks, impulse, loss)

    def applied_force(self, state: CableState, force: Vec3) -> Vec3:
        """The force (N) the plant applies at ``state`` for the command ``force``: none in the thrust cut."""
        if self.thrust_cut is not None and ks.thrust_cut(state.t, *self.thrust_cut):
            return (0.0, 0.0, 0.0)
        return (float(force[0]), float(force[1]), float(force[2]))

    def coordinates(self, state: CableState) -> PayloadState:
        c = ks.hybrid_coordinates(np.array(state.x))
        return PayloadState(q=c[:5], dq=c[5:])

    def kick(self, state: CableState, dgamma_x: float, dgamma_y: float) -> CableState:
        x = np.array(state.x)
        ks.hybrid_kick(x, dgamma_x, dgamma_y)
        return dataclasses.replace(state, x=tuple(x.tolist()))

    def with_params(self, params: PlantParams) -> CablePlant:
        return dataclasses.replace(self, params=params)

    def wind_at(self, t: float) -> Vec3:
        """The wind (m/s, world) at flight time ``t`` s."""
        from core.kernels.wind import wind_at

        return wind_at(self._series(), self.wind_dt, t)

    def tension(self, state: CableState, force: Vec3) -> float:
        """The cable tension (N) under ``force`` (N) at ``state``: the model's when taut, 0 when slack."""
        f = self.applied_force(state, force)
        return ks.cable_tension(np.array(state.x), f, self.wind_at(state.t), self._record(), self.params.c_p)

    def bodies(self, state: CableState) -> tuple[Vec3, Vec3, Vec3, Vec3]:
        """Quadrotor position and velocity, payload position and velocity (m, m/s, world)."""
        x = np.array(state.x)
        if state.slack:
            return (tuple(x[0:3]), tuple(x[3:6]), tuple(x[6:9]), tuple(x[9:12]))  # type: ignore[return-value]
        free = x.copy()
        ks.taut_to_free(free, self.params.l)
        return (tuple(free[0:3]), tuple(free[3:6]), tuple(free[6:9]), tuple(free[9:12]))  # type: ignore[return-value]


def floor_start(
    p: PlantParams,
    q0: Sequence[float],
    dq0: Sequence[float],
    ground_z: float | None = None,
    payload_start: tuple[float, float] | None = None,
) -> tuple[float, ...]:
    """The hybrid state (``core.kernels.slack`` layout) a flight starts from at ``q0``, ``dq0`` (m, rad, m/s,
    rad/s) over the floor at ``ground_z`` m (None: none).

    Without a floor, or with the payload hanging at ``q0`` above it and no ``payload_start``: taut at ``q0``,
    ``dq0``. Otherwise both at rest in the slack layout: the quadrotor at ``q0``'s position (not below the
    floor), the payload lying on the floor at ``payload_start`` (x, y m), by default beside the quadrotor
    along +x, 0.7 l away or, for a quadrotor too high for that, where the cable just reaches.
    """
    taut = (*map(float, q0), *map(float, dq0), 0.0, 0.0, ks.TAUT)
    if ground_z is None:
        return taut
    ground = float(ground_z)
    x0, y0, z0 = float(q0[0]), float(q0[1]), max(float(q0[2]), ground)
    hanging = z0 - p.l * math.cos(q0[3]) * math.cos(q0[4])
    if payload_start is None and hanging >= ground and z0 == float(q0[2]):
        return taut
    if payload_start is None:
        height = z0 - ground
        reach = math.sqrt(max(0.0, p.l * p.l - height * height))
        px, py = x0 + min(0.7 * p.l, reach), y0
    else:
        px, py = float(payload_start[0]), float(payload_start[1])
    return (x0, y0, z0, 0.0, 0.0, 0.0, px, py, ground, 0.0, 0.0, 0.0, ks.SLACK)


def payload_point(plant: CablePlant, state: CableState) -> tuple[Vec3, Vec3, float]:
    """The payload's true position (m) and velocity (m/s), world frame, and the quad-payload distance (m):
    taut, at ``l`` along the cable; slack, where the free payload is (on the floor, say)."""
    pq, _, pp, vp = plant.bodies(state)
    d = math.sqrt(sum((a - b) * (a - b) for a, b in zip(pp, pq, strict=True)))
    return pp, vp, d


def on_floor(plant: CablePlant, state: CableState) -> tuple[bool, bool]:
    """Whether the quadrotor and the payload lie on the plant's floor (False, False without one)."""
    if plant.ground_z is None:
        return False, False
    pq, _, pp, _ = plant.bodies(state)
    return pq[2] <= plant.ground_z, pp[2] <= plant.ground_z


def momentum(plant: CablePlant, state: CableState) -> Vec3:
    """Linear momentum of quadrotor and payload, kg m/s (world)."""
    _, vq, _, vp = plant.bodies(state)
    m_q, m_p = plant.params.m_q, plant.params.m_p
    return (m_q * vq[0] + m_p * vp[0], m_q * vq[1] + m_p * vp[1], m_q * vq[2] + m_p * vp[2])


def mechanical_energy(plant: CablePlant, state: CableState) -> float:
    """Kinetic plus gravitational potential energy of both bodies, J (potential zero at z = 0)."""
    pq, vq, pp, vp = plant.bodies(state)
    m_q, m_p, g = plant.params.m_q, plant.params.m_p, plant.params.g
    kinetic = 0.5 * m_q * sum(v * v for v in vq) + 0.5 * m_p * sum(v * v for v in vp)
    return kinetic + g * (m_q * pq[2] + m_p * pp[2])


def measured_slack(distance: float, length: float) -> bool:
    """The live path's reading: a measured quad-payload ``distance`` (m) shorter than ``l`` by > 5 %."""
    return distance < (1.0 - LIVE_SLACK_FRACTION) * length


def scenario_wind(sc: Scenario) -> WindSpec:
    """The air of scenario ``sc``: its mean wind, Dryden turbulence and gusts."""
    return WindSpec(mean=sc.wind, turbulence=dryden_low_altitude(sc.turbulence), gusts=sc.gusts)


def is_richer(sc: Scenario) -> bool:
    """True when ``sc`` needs the richer plant: any wind, a cable that can go slack, a thrust cut, a floor."""
    return (
        sc.cable == "hybrid"
        or sc.thrust_cut is not None
        or sc.ground_z is not None
        or not scenario_wind(sc).still
    )


def cable_model(sc: Scenario) -> str:
    """The cable the plant of ``sc`` flies: ``scenario.cable``, but always ``hybrid`` over a floor (a payload
    lying on it hangs from a slack cable; ``scenario.cable=rigid`` with a floor flies the hybrid cable)."""
    return "hybrid" if sc.ground_z is not None else sc.cable


def wind_seed(scenario_seed: int, flight_seed: int = 0) -> int:
    """The wind's seed (below 2^32) of a flight: ``scenario.seed`` mixed with the batch's per-flight seed."""
    return int(np.random.SeedSequence([int(scenario_seed), int(flight_seed)]).generate_state(1)[0])


def mocap_seed(scenario_seed: int, flight_seed: int = 0) -> int:
    """The mocap noise's seed (below 2^32) of a flight (``core.kernels.supervision.mocap_gauss``): like
    ``wind_seed``, with a third word so that noise and wind are drawn independently."""
    return int(np.random.SeedSequence([int(scenario_seed), int(flight_seed), 1]).generate_state(1)[0])


def cable_plant(sc: Scenario, flight_seed: int = 0) -> CablePlant:
    """The richer point plant of ``sc``; the attitude-lag plant's is ``core.plant_attitude_cable``
    (``ParameterError`` for that model here)."""
    if sc.plant_model != "point":
        raise ParameterError(
            "cable_plant builds the point plant: use attitude_cable_plant for plant_model=attitude"
        )
    return CablePlant(sc.plant, **cable_plant_fields(sc, flight_seed))


def cable_plant_fields(sc: Scenario, flight_seed: int = 0) -> dict[str, Any]:
    """The fields of a ``CablePlant`` (or a subclass) that ``sc`` sets: the cable, the wind of ``flight_seed``
    mixed with ``scenario.seed``, the physics step, the thrust cut, the floor."""
    return {
        "cable": cable_model(sc),
        "wind": wind_series(scenario_wind(sc), wind_seed(sc.seed, flight_seed), sc.duration),
        "physics_dt": 1.0 / sc.physics_rate,
        "thrust_cut": sc.thrust_cut,
        "ground_z": sc.ground_z,
        "payload_start": sc.payload_start,
    }


def cable_reading(plant: Plant[Any], state: Any, force: Vec3) -> tuple[float, bool]:
    """The log's ``tension`` (N) and ``slack`` of any simulated plant at ``state`` under the command ``force``.

    ``CablePlant``: its tension (hybrid: 0 and slack when the cable is or goes slack in this tick). Any other
    plant is the paper's rigid model in still air: the tension it needs, slack when that is negative.
    """
    if isinstance(plant, CablePlant):
        tension = plant.tension(state, force)
        if plant.cable == "hybrid":
            if tension <= 0.0:
                tension = 0.0
            return tension, state.slack or tension == 0.0
        return tension, tension < 0.0
    c = plant.coordinates(state)
    f = (float(force[0]), float(force[1]), float(force[2]))
    tension = ks.taut_rates(c.q + c.dq, f, (0.0, 0.0, 0.0), np.array(plant_record(plant.params)), 0.0)[1]
    return tension, tension < 0.0
