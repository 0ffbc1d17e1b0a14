"""The simulated plant as a vehicle port of the station, with the mocap faults of ``core.faults``.

The port holds the plant (``core.plants.simulated_plant``: the scenario's model at its physics rate) and turns its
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
import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.recording.flight_result import FlightResult, flight_metadata
from app.recording.recorder import FlightRecorder
from app.sim.headless import EngineFlight, fly_engine
from app.sim.long_flight import CHUNK_TICKS, WrittenFlight, write_compiled_flight
from app.station.feed import Feed, MocapFeed, TruthFeed
from app.station.mailbox import Mailbox
from app.station.settings import LiveSettings
from app.station.station import NoMocapError, Station, StationTick
from app.station.ticks import COUNTERS, counter_snapshot
from core.cable import CablePlant, cable_reading, mocap_seed, payload_point
from core.compiled_flight import CompiledFlight
from core.controllers.base import Measurement
from core.estimation import MocapSample
from core.faults import parse_amount, parse_window
from core.flight_arrays import FlightArrays
from core.kernels.supervision import mocap_gauss
from core.model import payload_position
from core.params import ParameterError, PlantParams
from core.plants import simulated_plant
from core.safety import TRACKING, Transition, failsafe_details
from core.scenarios import FAULT_KEYS, Scenario

Vec3 = tuple[float, float, float]
NAN3: Vec3 = (math.nan, math.nan, math.nan)


class SimPlantPort:
    """The simulated plant behind the station (see the module docstring). One thread at a time."""

    source = "sim"

    def __init__(self, sc: Scenario, seed: int = 0, mocap: bool = False) -> None:
        self.scenario = sc
        #: Measure through mocap samples and the estimator (faults, or ``mocap``: a rehearsal as live).
        self.mocap = mocap or sc.faults.any
        #: The faults in force; ``inject`` changes them while flying (windows on the plant's clock).
        self.faults = sc.faults
        self._plant = simulated_plant(sc, seed)
        self._state: Any = self._plant.initial_state(sc.q0, sc.dq0)
        self._noise_seed = mocap_seed(sc.seed, seed)
        self._pending: collections.deque[tuple[float, MocapSample]] = collections.deque()
        self._seq = 0
        self.active = False
        self.t_sim = 0.0
        self._steps = 0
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

    def inject(self, kind: str, value: float) -> str:
        """Inject a fault now (``mocap_loss`` / ``payload_loss``: for ``value`` s from the plant's present
        time; ``mocap_noise``: sigma in m; ``mocap_latency``: s). Returns a line for the operator;
        ``ParameterError`` for an unknown kind, a bad value or a port that measures the true state."""
        if not self.mocap:
            raise ParameterError("this flight measures the true state: faults need a mocap rehearsal")
        if kind in ("mocap_loss", "payload_loss"):
            window = parse_window(f"scenario.{kind}", f"{self.t_sim}:{value}")
            self.faults = dataclasses.replace(self.faults, **{kind: window})
            what = "no mocap" if kind == "mocap_loss" else "no payload marker"
            return f"{what} for {value:g} s from t = {self.t_sim:.2f} s"
        if kind in ("mocap_noise", "mocap_latency"):
            amount = parse_amount(f"scenario.{kind}", value, 1.0)
            self.faults = dataclasses.replace(self.faults, **{kind: amount})
            unit = "m" if kind == "mocap_noise" else "s"
            return f"{kind.replace('_', ' ')} {amount:g} {unit} from t = {self.t_sim:.2f} s"
        raise ParameterError(f"unknown fault {kind!r} (known: {', '.join(FAULT_KEYS)})")

    def reset(self) -> None:
        """Back on the stand at the scenario's start."""
        sc = self.scenario
        self._state = self._plant.initial_state(sc.q0, sc.dq0)
        self._pending.clear()
        self.active, self.t_sim, self._steps, self._kicked = False, 0.0, 0, sc.disturbance is None

    # -- measurement in ---------------------------------------------------------------------------------
    def new_feed(self, settings: LiveSettings) -> Feed:
        """The station's feed for this port: mocap through the estimator when there are faults."""
        sc = self.scenario
        return MocapFeed(sc.plant.l, settings) if self.mocap else TruthFeed(sc.plant.l, settings)

    def truth(self) -> tuple[Measurement, float]:
        """The true state (m, rad, m/s, rad/s; world frame) and payload mass (kg)."""
        c = self._plant.coordinates(self._state)
        return Measurement(c.q, c.dq), self._plant.params.m_p

    def payload_truth(self) -> Vec3:
        """The payload's true position (m, world), taut or slack (taut: at ``l`` along the cable, computed as
        the compiled station computes it, so that its mocap frames agree bit for bit)."""
        plant = self._plant
        if isinstance(plant, CablePlant) and plant.ground_z is not None and self._state.slack:
            return payload_point(plant, self._state)[0]
        p = payload_position(self._plant.coordinates(self._state).q, self._plant.params)
        return (float(p[0]), float(p[1]), float(p[2]))

    def cable(self, force: Vec3) -> tuple[float, bool]:
        """The cable's tension (N) and slack under ``force`` (N, world) now (``core.cable.cable_reading``)."""
        return cable_reading(self._plant, self._state, force)

    def measure(self, station: Station, now: float) -> None:
        """Hand ``station`` what its vehicle measures at receiver time ``now`` (s)."""
        faults = self.faults
        if not self.mocap:
            station.offer_truth(now, self.truth()[0], self.payload_truth())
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
        faults = self.faults
        c = self._plant.coordinates(self._state)
        lost = faults.payload_lost(self.t_sim) and self.active
        sigma = faults.mocap_noise

        self._seq += 1
        seq, seed = self._seq, self._noise_seed

        def noisy(p: Any, first: int) -> Vec3:
            if sigma <= 0.0:
                return (float(p[0]), float(p[1]), float(p[2]))
            # Counter-based: the compiled engine draws the same noise for frame ``seq`` (core.kernels.supervision).
            return tuple(float(p[k]) + sigma * mocap_gauss(seed, seq, first + k) for k in range(3))  # type: ignore[return-value]

        return MocapSample(
            t=now,
            seq=seq,
            quad_p=noisy(c.q, 0),
            quad_valid=True,
            payload_p=NAN3 if lost else noisy(self.payload_truth(), 3),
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
        self._steps += 1
        self.t_sim = self._steps * dt  # counted, not summed: the disturbance falls on its tick exactly
        d = self.scenario.disturbance
        if not self._kicked and d is not None and self.t_sim >= d.t - 1e-12:
            self._state = self._plant.kick(self._state, d.dgamma_x, d.dgamma_y)
            self._kicked = True
            return "disturbance"
        return None


class SimStation:
    """A station on a simulated plant, ticked by its driver in simulated time: ``measure_and_step(now)``
    then ``actuate(dt)`` once per control period (``fly_station``, the dashboard's session).

    The station's clock is the driver's ``now`` (s); the flight's ``t = 0`` is the first measurement the
    station accepts, which it records into ``recorder``. ``supervised=False``: the paper's unlimited model
    (``scenario.limits=paper``; ``Station``); ``steady_kernel=False``: every tick by ``loop_step`` (tests
    compare the two). One thread at a time.
    """

    def __init__(
        self,
        sc: Scenario,
        controller_name: str,
        settings: LiveSettings,
        recorder: FlightRecorder,
        *,
        mocap: bool = False,
        seed: int = 0,
        supervised: bool = True,
        steady_kernel: bool = True,
    ) -> None:
        self.port = SimPlantPort(sc, seed, mocap=mocap)
        self.recorder = recorder
        self._now = 0.0
        self.station = Station(
            sc,
            controller_name,
            settings,
            mailbox=Mailbox(),
            publish_cmd=None,
            make_recorder=lambda first: recorder,
            clock=lambda: self._now,
            feed=self.port.new_feed(settings),
            truth=self.port.truth,
            cable=self.port.cable,
            supervised=supervised,
            steady_kernel=steady_kernel,
        )

    def measure_and_step(self, now: float) -> StationTick | None:
        """What the vehicle measures at ``now`` (s), then one station tick; the tick (None before any)."""
        self._now = now
        self.port.measure(self.station, now)
        self.station.step(now)
        return self.station.latest

    def actuate(self, dt: float) -> None:
        """The last command into the plant for ``dt`` s; the scenario's disturbance recorded when it falls."""
        port = self.port
        if port.actuate(self.station, dt) is not None and port.scenario.disturbance is not None:
            d = port.scenario.disturbance
            self.recorder.event(port.t_sim, "disturbance", {"dgamma_x": d.dgamma_x, "dgamma_y": d.dgamma_y})

    @property
    def recording(self) -> bool:
        """The station has started the flight's record (its first measurement was accepted)."""
        return self.station.recorder is not None


def fly_station(
    sc: Scenario,
    controller_name: str,
    settings: LiveSettings,
    recorder: FlightRecorder,
    pace: Callable[[float], None] | None = None,
    seed: int = 0,
    mocap: bool = False,
    on_station: Callable[[Station], None] | None = None,
) -> Station:
    """Fly ``sc`` for ``sc.duration`` s of flight time on the simulated plant, supervised by the station.

    Simulated time: one tick per control period (``1 / sc.control_rate`` s), as fast as the machine allows
    unless ``pace(t)`` is given (called before the tick at station time ``t``, s; it may wait). ``mocap``:
    measure through mocap samples and the estimator even without faults. ``on_station(station)``: called
    once before the first tick (``fly --foxglove`` watches it). Returns the station.
    """
    sim = SimStation(sc, controller_name, settings, recorder, mocap=mocap, seed=seed)
    if on_station is not None:
        on_station(sim.station)
    dt = 1.0 / sc.control_rate
    # Ticks are counted, not summed, so the flight time lands on the control grid exactly.
    start: int | None = None
    n_ticks = math.floor(sc.duration * sc.control_rate + 1e-9)
    i = 0
    done_at: int | None = None
    while True:
        now = i * dt
        if pace is not None:
            pace(now)
        sim.measure_and_step(now)
        if start is None and sim.recording:
            start = i
        if start is not None and i - start >= n_ticks:
            break
        if sim.station.mission_done:  # landed (or the last leg held): a second more on the record, then stop
            done_at = i if done_at is None else done_at
            if i - done_at >= round(sc.control_rate):
                break
        if start is None and now > settings.supervision.wait_for_mocap_s + sc.faults.mocap_latency:
            break  # never measured anything: the caller finds no recorder
        sim.actuate(dt)
        i += 1
    return sim.station


def fly_supervised(
    sc: Scenario,
    controller_name: str,
    settings: LiveSettings,
    recorder: FlightRecorder | None = None,
    pace: Callable[[float], None] | None = None,
    seed: int = 0,
    on_station: Callable[[Station], None] | None = None,
) -> FlightResult:
    """``fly_station`` as a ``fly_sim`` (``seed``: a sweep row's per-flight seed of the wind and the noise):
    the flight's record and its metadata (with the supervision settings, the faults and the station's
    counters under ``live``). ``NoMocapError`` (a user's problem)
    when the faults leave the station nothing to measure before ``settings.supervision.wait_for_mocap_s``."""
    rec = recorder if recorder is not None else FlightRecorder(with_truth=True)
    station = fly_station(sc, controller_name, settings, rec, pace, seed, on_station=on_station)
    if station.recorder is None:
        raise NoMocapError(f"no mocap reached the station within {settings.supervision.wait_for_mocap_s:g} s")
    meta = flight_metadata(sc, controller_name, "sim", None, seed)
    meta["live"] = {
        "settings": settings.describe(),
        "faults": sc.faults.describe(),
        "counters": station.snapshot_counters(),
    }
    return FlightResult(recorder=rec, metadata=meta)


def fly_supervised_compiled(
    sc: Scenario,
    controller_name: str,
    settings: LiveSettings,
    started_at: str | None = None,
    seed: int = 0,
) -> EngineFlight | None:
    """``fly_supervised`` in compiled code (``core.kernels.station_flight`` on the true state), with the
    log the station writes: the same ticks, modes and true state, its ``start`` and ``failsafe`` events and
    its counters under ``live``. None where only the station can write that log: a flight with mocap faults
    (the gate's and the estimator's counters), or one in which the supervision acted (a failsafe or a
    replaced force, whose events carry the station's reasons); ``swingfree fly`` then flies the station.
    ``write_supervised_compiled`` writes the same log as it flies, in bounded memory."""
    if not _compiled_flies(sc):
        return None
    flight = fly_engine(sc, controller_name, started_at, seed, settings.supervision, station=True)
    a = flight.arrays
    if not _untouched(a) or a.sanitized_ticks:
        return None
    meta = dict(flight.metadata)
    events = list(flight.events)
    _station_log(sc, settings, meta, events, int(a.t.size), tuple(float(v) for v in a.q[0]))
    return dataclasses.replace(flight, metadata=meta, events=events)


def write_supervised_compiled(
    folder: Path,
    sc: Scenario,
    controller_name: str,
    settings: LiveSettings,
    started_at: str | None = None,
    seed: int = 0,
    report: bool = True,
    chunk_ticks: int = CHUNK_TICKS,
) -> WrittenFlight | None:
    """``fly_supervised_compiled``'s log written into ``folder`` as the flight flies, chunk by chunk
    (``app.sim.long_flight``), with ``metrics.json`` and (``report``) ``report.html``: a flight of any length
    in bounded memory. None, and nothing written, where only the station can write the log (the
    supervision acted: found in the chunk where it did)."""
    if not _compiled_flies(sc):
        return None

    def accept(a: FlightArrays, flight: CompiledFlight) -> bool:
        return _untouched(a) and not flight.sanitized_ticks

    def finish(meta: dict[str, Any], events: list[dict[str, Any]], rows: int, q0: tuple[float, ...]) -> None:
        _station_log(sc, settings, meta, events, rows, q0)

    return write_compiled_flight(
        folder, sc, controller_name, started_at=started_at, seed=seed, supervision=settings.supervision,
        station=True, report=report, accept=accept, finish=finish, chunk_ticks=chunk_ticks,
    )  # fmt: skip


def _compiled_flies(sc: Scenario) -> bool:
    """The compiled station can write ``sc``'s log: no mocap faults, the vehicle limits, no mission (a
    mission's phases and legs are the Python station's alone, so far)."""
    return not sc.faults.any and sc.limits == "vehicle" and sc.mission is None


def _untouched(a: FlightArrays) -> bool:
    """The supervision did not act on the ticks ``a``: tracking throughout."""
    return a.modes is not None and all(m == "track" for m in a.modes)


def _station_log(
    sc: Scenario,
    settings: LiveSettings,
    meta: dict[str, Any],
    events: list[dict[str, Any]],
    rows: int,
    q0: tuple[float, ...],
) -> None:
    """Complete the compiled log of ``rows`` ticks (``q0``: its first ``q``, m and rad) as the station writes
    it: its own events of the first tick (the record starts, the mode goes from idle to track), its counters."""
    events[:0] = [
        {
            "t": 0.0,
            "kind": "start",
            "details": {"q0": list(q0), "target": list(sc.target)},
        },
        {
            "t": 0.0,
            "kind": "failsafe",
            "details": failsafe_details(Transition(0.0, "idle", "track", TRACKING), 0.0),
        },
    ]
    counts: dict[str, int] = dict.fromkeys(COUNTERS, 0)
    counts["cmd_sent"] = rows  # one command per tick, each tick recorded
    counters = counter_snapshot(counts, {}, 0)
    meta["live"] = {"settings": settings.describe(), "faults": sc.faults.describe(), "counters": counters}
