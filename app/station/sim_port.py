"""The simulated plant as a vehicle port of the station, with the mocap faults of ``core.faults``.

The port holds the plant (``app.flight.make_plant``: the scenario's model at its physics rate) and turns its
true state into what the station measures: without faults the true state itself (``TruthFeed``, age 0);
with faults mocap samples (quadrotor and payload positions, noisy, late or missing as the scenario says)
that go through the same gate, estimator and failsafes as live mocap (``MocapFeed``). The station's command
goes back into the plant (zero-order hold over one control period).

Like the vehicle on its stand in ``swingfree mocap-sim``, the plant stands still until the first command in a
mode other than ``idle``; its time (s, ``t_sim``) counts from then, and the fault windows and the scenario's
disturbance are on that clock. Capabilities: ``kick`` (a payload swing-rate jump) and ``set_plant``.

``fly_station`` flies one whole flight in simulated time (as fast as the machine allows, or paced by
``pace(t)``); the dashboard drives the same port tick by tick in real time, N x, or as fast as possible.
"""

from __future__ import annotations

import collections
import math
import random
from collections.abc import Callable
from typing import Any

from app.flight import FlightResult, flight_metadata, make_plant
from app.recording.recorder import FlightRecorder
from app.station.feed import Feed, MocapFeed, TruthFeed
from app.station.mailbox import Mailbox
from app.station.settings import LiveSettings
from app.station.station import NoMocapError, Station
from core.controllers.base import Measurement
from core.estimation import MocapSample
from core.model import payload_position
from core.params import PlantParams
from core.scenarios import Scenario

Vec3 = tuple[float, float, float]
NAN3: Vec3 = (math.nan, math.nan, math.nan)


class SimPlantPort:
    """The simulated plant behind the station (see the module docstring). One thread at a time."""

    source = "sim"

    def __init__(self, sc: Scenario, seed: int = 0) -> None:
        self.scenario = sc
        self._plant = make_plant(sc)
        self._state: Any = self._plant.initial_state(sc.q0, sc.dq0)
        self._rng = random.Random(seed)
        self._pending: collections.deque[tuple[float, MocapSample]] = collections.deque()
        self._seq = 0
        self.active = False
        self.t_sim = 0.0
        self._kicked = sc.disturbance is None
        self.frames_lost = 0

    # -- capabilities ---------------------------------------------------------------------------------
    @property
    def plant(self) -> PlantParams:
        return self._plant.params

    def kick(self, dgamma_x: float, dgamma_y: float) -> bool:
        """Jump the payload's swing rates by ``dgamma_x, dgamma_y`` (rad/s)."""
        self._state = self._plant.kick(self._state, dgamma_x, dgamma_y)
        return True

    def set_plant(self, params: PlantParams) -> bool:
        """Change the simulated plant (payload mass, cable length, drag) from now on."""
        self._plant = self._plant.with_params(params)
        return True

    def reset(self) -> None:
        """Back on the stand at the scenario's start."""
        sc = self.scenario
        self._state = self._plant.initial_state(sc.q0, sc.dq0)
        self._pending.clear()
        self.active, self.t_sim, self._kicked = False, 0.0, sc.disturbance is None

    # -- measurement in ---------------------------------------------------------------------------------
    def new_feed(self, settings: LiveSettings) -> Feed:
        """The station's feed for this port: mocap through the estimator when there are faults."""
        sc = self.scenario
        return MocapFeed(sc.plant.l, settings) if sc.faults.any else TruthFeed(sc.plant.l, settings)

    def truth(self) -> tuple[Measurement, float]:
        """The true state (m, rad, m/s, rad/s; world frame) and payload mass (kg)."""
        c = self._plant.coordinates(self._state)
        return Measurement(c.q, c.dq), self._plant.params.m_p

    def measure(self, station: Station, now: float) -> None:
        """Hand ``station`` what its vehicle measures at receiver time ``now`` (s)."""
        faults = self.scenario.faults
        if not faults.any:
            station.offer_truth(now, self.truth()[0])
            return
        t = self.t_sim
        if faults.mocap_lost(t) and self.active:
            self.frames_lost += 1
        else:
            self._pending.append((now + faults.mocap_latency, self._frame(now)))
        while self._pending and self._pending[0][0] <= now + 1e-12:
            arrival, sample = self._pending.popleft()
            station.offer_sample(arrival, sample, now)

    def _frame(self, now: float) -> MocapSample:
        faults = self.scenario.faults
        c = self._plant.coordinates(self._state)
        lost = faults.payload_lost(self.t_sim) and self.active
        sigma = faults.mocap_noise

        def noisy(p: Any) -> Vec3:
            if sigma <= 0.0:
                return (float(p[0]), float(p[1]), float(p[2]))
            g = self._rng.gauss
            return (p[0] + g(0.0, sigma), p[1] + g(0.0, sigma), p[2] + g(0.0, sigma))

        self._seq += 1
        return MocapSample(
            t=now,
            seq=self._seq,
            quad_p=noisy(c.q),
            quad_valid=True,
            payload_p=NAN3 if lost else noisy(payload_position(c.q, self._plant.params)),
            payload_valid=not lost,
        )

    # -- command out --------------------------------------------------------------------------------------
    def actuate(self, station: Station, dt: float) -> str | None:
        """Apply the station's last command for ``dt`` s; returns the disturbance applied, if one fell due."""
        tick = station.latest
        if tick is None:
            return None
        if tick.output.mode != "idle":
            self.active = True
        if not self.active:
            return None
        self._state = self._plant.advance(self._state, tick.output.force, dt)
        self.t_sim += dt
        d = self.scenario.disturbance
        if not self._kicked and d is not None and self.t_sim >= d.t - 1e-12:
            self._state = self._plant.kick(self._state, d.dgamma_x, d.dgamma_y)
            self._kicked = True
            return "disturbance"
        return None


def fly_station(
    sc: Scenario,
    controller_name: str,
    settings: LiveSettings,
    recorder: FlightRecorder,
    pace: Callable[[float], None] | None = None,
    seed: int = 0,
) -> Station:
    """Fly ``sc`` for ``sc.duration`` s of flight time on the simulated plant, supervised by the station.

    Simulated time: one tick per control period (``1 / sc.control_rate`` s), as fast as the machine allows
    unless ``pace(t)`` is given (called before the tick at station time ``t``, s; it may wait). The flight's
    ``t = 0`` is the first measurement the station accepts. Returns the station (counters, last tick).
    """
    port = SimPlantPort(sc, seed)
    dt = 1.0 / sc.control_rate
    clock = [0.0]
    station = Station(
        sc,
        controller_name,
        settings,
        mailbox=Mailbox(),
        publish_cmd=None,
        make_recorder=lambda first: recorder,
        clock=lambda: clock[0],
        feed=port.new_feed(settings),
        truth=port.truth,
    )
    # Ticks are counted, not summed, so the flight time lands on the control grid exactly.
    start: int | None = None
    n_ticks = math.floor(sc.duration * sc.control_rate + 1e-9)
    i = 0
    while start is None or i - start <= n_ticks:
        now = i * dt
        clock[0] = now
        if pace is not None:
            pace(now)
        port.measure(station, now)
        station.step(now)
        if start is None and station.recorder is not None:
            start = i
        if start is not None and i - start == n_ticks:
            break
        if port.actuate(station, dt) is not None and sc.disturbance is not None:
            d = sc.disturbance
            recorder.event(port.t_sim, "disturbance", {"dgamma_x": d.dgamma_x, "dgamma_y": d.dgamma_y})
        i += 1
        if start is None and now > settings.wait_for_mocap_s + sc.faults.mocap_latency:
            break  # never measured anything: the caller finds no recorder
    return station


def fly_supervised(
    sc: Scenario,
    controller_name: str,
    settings: LiveSettings,
    recorder: FlightRecorder | None = None,
    pace: Callable[[float], None] | None = None,
) -> FlightResult:
    """``fly_station`` as a ``fly_sim``: the flight's record and its metadata (with the supervision
    settings, the faults and the station's counters under ``live``). ``NoMocapError`` (a user's problem)
    when the faults leave the station nothing to measure before ``settings.wait_for_mocap_s``."""
    rec = recorder if recorder is not None else FlightRecorder(with_truth=True)
    station = fly_station(sc, controller_name, settings, rec, pace)
    if station.recorder is None:
        raise NoMocapError(f"no mocap reached the station within {settings.wait_for_mocap_s:g} s")
    meta = flight_metadata(sc, controller_name, "sim")
    meta["live"] = {
        "settings": settings.describe(),
        "faults": sc.faults.describe(),
        "counters": station.snapshot_counters(),
    }
    return FlightResult(recorder=rec, metadata=meta)
