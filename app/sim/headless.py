"""Headless flights on the simulated plant: the scenario, the controller and the plant wired into one loop."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.recording.flight_result import FlightResult, flight_metadata
from app.recording.recorder import FlightRecorder
from core.attitude import attitude_from_force
from core.cable import cable_reading
from core.controllers.base import ControlOutput, Measurement
from core.engine import FlightArrays, FlightSpec, Supervision, controller_for, run_flight, vehicle_limits
from core.log_schema import ESTIMATE_COLUMNS, FORCE_COLUMNS, STATE_COLUMNS, TARGET_COLUMNS
from core.loop import LoopInput, initial_loop_state, loop_step
from core.params import GAIN_NAMES, as_dict
from core.plants import simulated_plant
from core.scenarios import Disturbance, Scenario, validate

__all__ = ["EngineEvents", "EngineFlight", "fly_engine", "fly_sim", "log_columns"]


def fly_sim(
    sc: Scenario,
    controller_name: str,
    recorder: FlightRecorder | None = None,
    pace: Callable[[float], None] | None = None,
    flight_seed: int = 0,
) -> FlightResult:
    """Fly ``sc`` on the simulated plant step by step through the public API and record every control tick.

    As fast as Python allows, unless ``pace(t)`` is given: it is called before the tick at flight time
    ``t`` (s) and may wait (``swingfree fly --realtime`` paces to the wall clock). Under
    ``scenario.limits=vehicle`` the law's force goes through the vehicle's tilt and thrust limits
    (``core.attitude.attitude_from_force``, as on the live command path) and the limited force is recorded.
    ``fly_engine`` flies the same flight in compiled code.
    """
    validate(sc)
    controller = controller_for(sc, controller_name)
    plant = simulated_plant(sc, flight_seed)
    limits = vehicle_limits(sc) if sc.limits == "vehicle" else None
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
            rec.event(t, "disturbance", _disturbance_details(sc.disturbance))
            kicked = True
        coords = plant.coordinates(state)
        meas = Measurement(coords.q, coords.dq)
        out, loop = loop_step(controller, loop, LoopInput(t, meas), dt_ctrl)
        control, force = out.control, out.force
        if limits is not None:
            sp = attitude_from_force(force, 0.0, limits)
            if sp.valid:
                force = sp.force
                control = ControlOutput(force=force, estimates=control.estimates)
        rec.append(
            t, meas, loop.target, control, out.mode, loop.gains, None, m_p, cable_reading(plant, state, force)
        )
        if i < n_ticks:
            state = plant.advance(state, force, dt_ctrl)
    return FlightResult(recorder=rec, metadata=flight_metadata(sc, controller_name, "sim", None, flight_seed))


def _disturbance_details(d: Disturbance) -> dict[str, float]:
    return {"dgamma_x": d.dgamma_x, "dgamma_y": d.dgamma_y}


def log_columns(a: FlightArrays, true_m_p: float) -> dict[str, np.ndarray]:
    """The numeric and ``true_*`` columns of ``flight.parquet`` (docs/interfaces.md 3.1) of the ticks ``a``,
    by name (``true_m_p``: the simulated payload's mass, kg)."""
    n = a.t.size
    state = np.hstack([a.q, a.dq])
    cols: dict[str, np.ndarray] = {"t": a.t}
    cols.update({name: state[:, j] for j, name in enumerate(STATE_COLUMNS)})
    cols.update({name: a.target[:, j] for j, name in enumerate(TARGET_COLUMNS)})
    cols.update({name: a.force[:, j] for j, name in enumerate(FORCE_COLUMNS)})
    cols.update({name: a.estimates[:, j] for j, name in enumerate(ESTIMATE_COLUMNS)})
    gains = as_dict(a.gains)
    cols.update({f"gain_{name}": np.full(n, gains[name]) for name in GAIN_NAMES})
    if a.true_q is not None and a.true_dq is not None:  # supervised: the log's q is the estimate
        state = np.hstack([a.true_q, a.true_dq])
    cols.update({f"true_{name}": state[:, j] for j, name in enumerate(STATE_COLUMNS)})
    cols["true_m_p"] = np.full(n, true_m_p)
    cols["tension"] = a.tension
    cols["slack"] = a.slack
    return cols


class EngineEvents:
    """The events of a compiled flight of ``sc``, gathered as its ticks come (``add``, a chunk at a time):
    the disturbance when it fell and, supervised, the mode changes as the station's recorder logs them."""

    def __init__(self, sc: Scenario) -> None:
        self._disturbance = sc.disturbance
        self._rate = sc.control_rate
        self._kick_t: float | None = None
        self._mode: str | None = None
        self._changes: list[dict[str, Any]] = []
        self._supervised = False
        self._t_last = math.nan

    def add(self, a: FlightArrays) -> None:
        """The next ticks ``a`` of the flight."""
        if not a.t.size:
            return
        self._t_last = float(a.t[-1])
        d = self._disturbance
        if a.modes is None:
            if d is not None and self._kick_t is None:
                at = np.flatnonzero(a.t >= d.t - 1e-12)
                self._kick_t = float(a.t[at[0]]) if at.size else None
            return
        self._supervised = True
        modes = a.modes
        before = self._mode
        for i in range(len(modes)):
            if before is not None and modes[i] != before:
                change = {"from": before, "to": modes[i]}
                self._changes.append({"t": float(a.t[i]), "kind": "mode_change", "details": change})
            before = modes[i]
        self._mode = before

    def events(self) -> list[dict[str, Any]]:
        """The flight's events so far, in time order (the disturbance first at a tie)."""
        events: list[dict[str, Any]] = []
        d = self._disturbance
        t_event = self._kick_t
        if d is not None and self._supervised:  # on the plant's clock: control periods from its first command
            period = 1.0 / self._rate
            steps = max(0, math.floor(d.t * self._rate) - 1)
            while steps * period < d.t - 1e-12:  # the station's test, on its counted clock
                steps += 1
            t_event = steps * period if steps * period <= self._t_last + 1e-12 else None
        if d is not None and t_event is not None:
            events.append({"t": t_event, "kind": "disturbance", "details": _disturbance_details(d)})
        events.extend(self._changes)
        events.sort(key=lambda e: e["t"])
        return events


@dataclass(frozen=True, slots=True)
class EngineFlight:
    """A flight computed by the compiled engine: its ticks, its log metadata and its events."""

    arrays: FlightArrays
    metadata: dict[str, Any]
    events: list[dict[str, Any]]
    true_m_p: float

    def columns(self) -> dict[str, np.ndarray]:
        """The numeric and ``true_*`` columns of ``flight.parquet`` (docs/interfaces.md 3.1), by name."""
        return log_columns(self.arrays, self.true_m_p)


def fly_engine(
    sc: Scenario,
    controller_name: str,
    started_at: str | None = None,
    seed: int = 0,
    supervision: Supervision | None = None,
    station: bool = False,
) -> EngineFlight:
    """Fly ``sc`` in compiled code (``core.engine.run_flight``): the same ticks ``fly_sim`` records (with mocap
    faults, those the station records under its default settings), with the true state, the log metadata
    (``started_at`` when given) and the disturbance event. ``seed``: the per-flight seed of a sweep's row;
    ``supervision``: the station settings of a flight with faults (default: ``LiveSettings()``'s).
    ``app.sim.long_flight`` writes the same flight's log chunk by chunk, in bounded memory."""
    validate(sc)
    used = supervision if supervision is not None else Supervision()
    arrays = run_flight(FlightSpec(sc, controller_name, seed, used, station))
    events = EngineEvents(sc)
    events.add(arrays)
    metadata = flight_metadata(sc, controller_name, "sim", started_at, seed)
    return EngineFlight(arrays=arrays, metadata=metadata, events=events.events(), true_m_p=sc.plant.m_p)
