"""Headless flights on the simulated plant: the scenario, the controller and the plant wired into one loop."""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.recording.recorder import FlightRecorder
from core.controllers.adaptive import AdaptiveController
from core.controllers.base import Controller, Measurement
from core.controllers.lqr import LQRController
from core.log_schema import LOG_VERSION
from core.loop import LoopInput, initial_loop_state, loop_step
from core.metrics import THRESHOLDS
from core.params import ParameterError, as_dict
from core.plant import PayloadPlant, Plant
from core.plant_attitude import AttitudeLagPlant
from core.scenarios import Scenario, validate

CONTROLLERS = ("adaptive", "lqr")


def make_controller(name: str, sc: Scenario) -> Controller[Any]:
    """The controller called ``name`` for scenario ``sc`` (the quad mass and g are known to it)."""
    if name == "adaptive":
        return AdaptiveController(
            m_q=sc.plant.m_q,
            g=sc.plant.g,
            barrier="literal" if sc.barrier == "literal" else "error",
            barrier_in_z=sc.barrier_in_z,
        )
    if name == "lqr":
        return LQRController(m_q=sc.plant.m_q, g=sc.plant.g)
    raise ParameterError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")


def make_plant(sc: Scenario) -> Plant[Any]:
    """The simulated plant of ``sc`` (``sc.plant_model``: ``point`` or ``attitude``)."""
    if sc.plant_model == "attitude":
        return AttitudeLagPlant.for_params(sc.plant, tau=sc.attitude_tau, physics_dt=1.0 / sc.physics_rate)
    return PayloadPlant(params=sc.plant, physics_dt=1.0 / sc.physics_rate)


@dataclass(frozen=True, slots=True)
class FlightResult:
    recorder: FlightRecorder
    metadata: dict[str, Any]


def flight_metadata(
    sc: Scenario, controller: str, source: str, started_at: str | None = None
) -> dict[str, Any]:
    """The ``swingfree`` Parquet metadata object of INTERFACES.md 3.1."""
    return {
        "version": LOG_VERSION,
        "controller": controller,
        "scenario": sc.name,
        "plant": as_dict(sc.plant),
        "gains": as_dict(sc.gains),
        "thresholds": dict(THRESHOLDS),
        "t0": sc.t0,
        "source": source,
        "started_at": started_at or dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "target": list(sc.target),
        "q0": list(sc.q0),
        "barrier": sc.barrier,
        "barrier_in_z": sc.barrier_in_z,
        "control_rate": sc.control_rate,
        "physics_rate": sc.physics_rate,
        "plant_model": sc.plant_model,
        "attitude_tau": sc.attitude_tau if sc.plant_model == "attitude" else None,
        "duration": sc.duration,
        "disturbance": None
        if sc.disturbance is None
        else {
            "t": sc.disturbance.t,
            "dgamma_x": sc.disturbance.dgamma_x,
            "dgamma_y": sc.disturbance.dgamma_y,
        },
    }


def fly_sim(
    sc: Scenario,
    controller_name: str,
    recorder: FlightRecorder | None = None,
    pace: Callable[[float], None] | None = None,
) -> FlightResult:
    """Fly ``sc`` on the simulated plant and record every control tick.

    As fast as the machine allows, unless ``pace(t)`` is given: it is called before the tick at flight time
    ``t`` (s) and may wait (``swingfree fly --realtime`` paces to the wall clock).
    """
    validate(sc)
    controller = make_controller(controller_name, sc)
    plant = make_plant(sc)
    rec = recorder if recorder is not None else FlightRecorder(with_truth=True)
    dt_ctrl = 1.0 / sc.control_rate
    n_ticks = math.floor(sc.duration * sc.control_rate + 1e-9)
    state = plant.initial_state(sc.q0, sc.dq0)
    loop = initial_loop_state(controller, sc.gains, sc.target)
    m_p = sc.plant.m_p
    kicked = sc.disturbance is None
    for i in range(n_ticks + 1):
        t = i * dt_ctrl
        if pace is not None:
            pace(t)
        if not kicked and sc.disturbance is not None and t >= sc.disturbance.t - 1e-12:
            state = plant.kick(state, sc.disturbance.dgamma_x, sc.disturbance.dgamma_y)
            rec.event(
                t, "disturbance", {"dgamma_x": sc.disturbance.dgamma_x, "dgamma_y": sc.disturbance.dgamma_y}
            )
            kicked = True
        coords = plant.coordinates(state)
        meas = Measurement(coords.q, coords.dq)
        out, loop = loop_step(controller, loop, LoopInput(t, meas), dt_ctrl)
        rec.append(t, meas, loop.target, out.control, out.mode, loop.gains, None, m_p)
        if i < n_ticks:
            state = plant.advance(state, out.force, dt_ctrl)
    return FlightResult(recorder=rec, metadata=flight_metadata(sc, controller_name, "sim"))
