"""The simulated plant of a scenario: the model a simulated flight, mocap-sim and the station's sim port fly."""

from __future__ import annotations

from typing import Any

from core.cable import cable_plant, is_richer
from core.engine import vehicle_limits
from core.plant import PayloadPlant, Plant
from core.plant_attitude import AttitudeLagPlant, default_limits
from core.plant_attitude_cable import attitude_cable_plant
from core.scenarios import Scenario


def simulated_plant(sc: Scenario, flight_seed: int = 0) -> Plant[Any]:
    """The simulated plant of ``sc`` (``sc.plant_model``: ``point`` or ``attitude``); ``flight_seed``: a
    sweep row's per-flight seed, mixed with ``scenario.seed`` for the wind (``core.cable.wind_seed``).

    The attitude plant tilts at most 35 deg, or ``sc.max_tilt_deg`` under ``scenario.limits=vehicle``.
    Wind, ``scenario.cable=hybrid`` or a thrust cut give the richer plant (``core.cable.cable_plant``; behind
    the attitude lag, ``core.plant_attitude_cable.attitude_cable_plant``).
    """
    tilt = vehicle_limits(sc).tilt_max if sc.limits == "vehicle" else None
    if is_richer(sc):
        if sc.plant_model == "attitude":
            return attitude_cable_plant(sc, default_limits(sc.plant, tilt), flight_seed)
        return cable_plant(sc, flight_seed)
    if sc.plant_model == "attitude":
        return AttitudeLagPlant(
            params=sc.plant,
            tau=sc.attitude_tau,
            limits=default_limits(sc.plant, tilt),
            physics_dt=1.0 / sc.physics_rate,
        )
    return PayloadPlant(params=sc.plant, physics_dt=1.0 / sc.physics_rate)
