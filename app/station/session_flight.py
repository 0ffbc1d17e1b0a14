"""The flight in the air of the dashboard session: its station on the simulated plant, its record, and
what the dashboard shows of it (loop thread only). Units: SI, world frame z up; times in s."""

from __future__ import annotations

import concurrent.futures
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.config import with_mission
from app.recording.flight_result import flight_metadata
from app.recording.recorder import FlightRecorder
from app.station.operator_legs import check_operator_legs, go_to_legs, step_test_legs
from app.station.session_requests import (
    GO_TO_SPEED,
    SAMPLE_RATE,
    GoTo,
    StepTest,
    check_step,
    mission_fields,
    setdown_refusal,
    takeoff_refusal,
)
from app.station.settings import LiveSettings, check_mission
from app.station.sim_port import SimStation
from app.station.views import LegWatch, PlotSamples
from core.controllers.base import Measurement
from core.mission import Mission
from core.model import payload_position
from core.params import ParameterError, PlantParams
from core.scenarios import Scenario

Vec3 = tuple[float, float, float]


@dataclass(slots=True)
class Flight:
    """A flight in the air: its scenario, its station on the simulated plant, its record. Loop thread only.

    ``meas`` is what the station measured at the last tick (m, rad; world frame), ``truth`` the plant's true
    state then and ``true_m_p`` its payload mass (kg); ``force`` the command (N, world); ``mp_hat`` the law's
    mass estimate (kg). ``tick`` counts control periods of ``dt`` s from the flight's start.
    """

    number: int
    scenario: Scenario
    controller_name: str
    sim: SimStation
    recorder: FlightRecorder
    metadata: dict[str, Any]
    folder: Path
    dt: float
    n_ticks: int
    tick: int = 0
    sample_every: int = 1
    meas: Measurement | None = None
    truth: Measurement | None = None
    true_m_p: float = math.nan
    force: Vec3 = (0.0, 0.0, 0.0)
    mp_hat: float = math.nan
    legs: LegWatch | None = None
    done_at: float | None = None  # flight time (s) at which the mission ended (landed); None before
    payload: Vec3 = field(default=(math.nan, math.nan, math.nan))

    @property
    def t(self) -> float:
        """Flight time, s."""
        return self.tick * self.dt

    @property
    def supervised(self) -> bool:
        """Limits, modes and failsafes act (``scenario.limits=vehicle``)."""
        return self.sim.station.supervised

    def step(self, samples: PlotSamples) -> bool:
        """The station's tick at the flight's time: measure, law, record, command; a plot sample every
        ``sample_every`` ticks into ``samples``. False while the station has no tick to show."""
        sim = self.sim
        tick = sim.measure_and_step(self.t)
        if tick is None:
            return False
        self.meas = tick.meas
        self.truth, self.true_m_p = sim.port.truth()
        self.force = tick.output.force
        self.mp_hat = tick.estimates.m_p_hat
        if self.scenario.ground_z is not None:  # on a floor the payload may lie slack: its true place
            self.payload = tuple(float(v) for v in sim.port.payload_truth())  # type: ignore[assignment]
        if self.legs is not None:
            self.legs.add(self.t, tick.meas.q, tick.target, tick.output.leg, tick.gains)
        if self.done_at is None and sim.station.mission_done:
            self.done_at = self.t
        if self.tick % self.sample_every == 0:
            target = sim.station.loop_state.target
            samples.add(
                self.number,
                self.t,
                tick.meas.q,
                target,
                self.force,
                self.mp_hat,
                self.true_m_p,
                sim.port.plant,
            )
        return True


def new_flight(
    number: int,
    sc: Scenario,
    controller: str,
    settings: LiveSettings,
    folder: Path,
    pool: concurrent.futures.Executor | None = None,
) -> Flight:
    """Flight ``number`` of a session: ``sc`` (its gains and plant final) flown by ``controller`` into a
    crash-safe journal in ``folder``; supervised by ``settings`` under ``scenario.limits=vehicle`` (mocap and
    estimator as live), the paper's model (the law alone, as ``app.sim.headless.fly_sim``) under ``paper``.
    ``pool``: where the legs' metrics are computed as each leg ends (None: not computed)."""
    metadata = flight_metadata(sc, controller, "sim")
    metadata["session_flight"] = number
    recorder = FlightRecorder(with_truth=True, journal=folder, metadata=metadata)
    supervised = sc.limits == "vehicle"
    sim = SimStation(sc, controller, settings, recorder, mocap=supervised, supervised=supervised)
    if supervised:
        metadata["live"] = {"settings": settings.describe(), "faults": sc.faults.describe()}
    return Flight(
        number=number,
        scenario=sc,
        controller_name=controller,
        sim=sim,
        recorder=recorder,
        metadata=metadata,
        folder=folder,
        dt=1.0 / sc.control_rate,
        n_ticks=math.floor(sc.duration * sc.control_rate + 1e-9),
        sample_every=max(1, round(sc.control_rate / SAMPLE_RATE)),
        legs=LegWatch(pool) if pool is not None and supervised else None,
    )


def _reason(flight: Flight | None) -> str:
    """Why the flight in the air is in its mode (the failsafes' reason; none for the paper's model)."""
    safety = flight.sim.station.loop_state.safety if flight is not None else None
    return safety.reason if safety is not None else ""


def vehicle_fields(
    flight: Flight | None, ended: Flight | None, sc: Scenario, plant: PlantParams
) -> dict[str, Any]:
    """The ``Snapshot`` fields of the vehicle: the ``flight`` in the air, else where the ``ended`` one
    stopped, else on the stand at the start of the prepared ``sc`` with ``plant``."""
    shown = flight if flight is not None else ended
    tension, slack = math.nan, False
    if shown is not None and shown.meas is not None:
        meas, force, mp_hat, t = shown.meas, shown.force, shown.mp_hat, shown.t
        plant = shown.sim.port.plant
        if flight is not None:
            tension, slack = flight.sim.port.cable(force)
    else:
        meas, force, mp_hat, t = Measurement(sc.q0, sc.dq0), (0.0, 0.0, 0.0), math.nan, 0.0
    payload = tuple(float(v) for v in payload_position(meas.q, plant))
    if shown is not None and all(map(math.isfinite, shown.payload)):
        payload = shown.payload
    elif shown is None and sc.ground_z is not None and meas.q[2] - plant.l < sc.ground_z:
        # On the stand: lying on the floor where the flight will find it (core.cable.floor_start's default:
        # beside the quadrotor along +x, 0.7 l away).
        x, y = sc.payload_start if sc.payload_start is not None else (meas.q[0] + 0.7 * plant.l, meas.q[1])
        payload = (x, y, sc.ground_z)
    return {
        "mode": flight.sim.station.loop_state.mode if flight is not None else "idle",
        "reason": _reason(flight),
        "scenario": sc.name,
        "scenario_notes": sc.notes,
        "t": t,
        "duration": sc.duration,
        "q": meas.q,
        "dq": meas.dq,
        "force": force,
        "target": sc.target,
        "start": (sc.q0[0], sc.q0[1], sc.q0[2]),
        "payload": payload,
        "initial_error": sc.initial_error(),
        "plant": plant,
        "mp_hat": mp_hat,
        "recording": flight is not None,
        "recorded_ticks": len(flight.recorder) if flight is not None else 0,
        "cable_slack": slack,
        "cable_tension": tension,
        **_mission_fields(shown, sc),
    }


def _mission_fields(shown: Flight | None, sc: Scenario) -> dict[str, Any]:
    """The ``Snapshot`` fields of the mission (``session_requests.mission_fields``) of the flight ``shown``,
    or of the prepared ``sc`` on the ground."""
    if shown is None:
        return mission_fields(None, sc, sc.ground_z, None, 0.0)
    sc = shown.scenario
    return mission_fields(shown.sim.station.loop_state, sc, sc.ground_z, shown.legs, shown.t)


def operator_request(flight: Flight | None, what: str, msg: GoTo | StepTest | None = None) -> str:
    """Hand the operator's *Take off* (``what`` = ``takeoff``), *Set down and land* (``setdown``), *Go to* or
    *Step test* (``legs``, ``msg``) to the station of ``flight`` (loop thread: the station is this thread's), or
    raise ``ParameterError`` with why not; the notice for the operator."""
    if flight is None or not flight.supervised:
        raise ParameterError(f"{what} needs a supervised flight in the air (scenario.limits=vehicle)")
    station = flight.sim.station
    loop = station.loop_state
    if what == "takeoff":
        why = takeoff_refusal(loop)
        if why is not None:
            raise ParameterError(why)
        station.takeoff()
        return f"operator take off at t = {flight.t:.2f} s"
    if what == "setdown":
        why = setdown_refusal(loop)
        if why is not None:
            raise ParameterError(why)
        station.setdown()
        return f"operator set down and land at t = {flight.t:.2f} s"
    if isinstance(msg, GoTo):
        legs = go_to_legs(msg.target, GO_TO_SPEED)
        said = "go to ({:.2f}, {:.2f}, {:.2f}) m".format(*msg.target)
    elif isinstance(msg, StepTest):
        why = check_step(msg.axis, msg.step_m, msg.hold_s)
        if why is not None:
            raise ParameterError(why)
        legs = step_test_legs(loop.target, msg.axis, msg.step_m, msg.hold_s)
        said = f"step test {msg.step_m:+g} m in {msg.axis}, held {msg.hold_s:g} s, and back"
    else:
        raise ParameterError(f"unknown operator request {what!r}")
    why = check_operator_legs(legs, loop, flight.scenario, loop.target)
    if why is not None:
        raise ParameterError(why)
    station.fly_legs(legs)
    return f"{said} from t = {flight.t:.2f} s"


def mission_scenario(sc: Scenario, mission: Mission, settings: LiveSettings) -> Scenario:
    """``sc`` flying ``mission`` (``app.config.with_mission``), checked flyable under ``settings``."""
    out = with_mission(sc, mission, None)
    if out.limits != "vehicle":
        raise ParameterError("a mission flies through the station: it needs scenario.limits=vehicle")
    check_mission(out, settings, guard=True)
    return out
