"""The ground station's real-time control loop: one thread that flies, records and saves flights.

Threads (docs/architecture.md "Threads"): the operator's commands (dashboard callbacks, later zenoh handlers) only
call the small methods of ``Session``, which put a message into a mailbox; the loop thread drains the mailbox
at the start of every tick and is the only writer of loop state. What the dashboard shows is published the
other way as an immutable ``Snapshot`` (an atomic reference swap, at most ``SNAPSHOT_RATE`` Hz of wall time)
and a queue of decimated ``Sample`` rows for the plots and trails. The loop thread never calls viser: a slow
browser cannot stretch a control tick, only compete for the interpreter.

The plant is ``SimPort`` (the simulated plant), paced here against the wall clock at the chosen speed (real
time, 2x, as fast as possible). A live vehicle is not flown by this loop: ``app.station.station.Station`` (driven by
mocap arrival) is, and ``app.live_station.LiveStation`` puts it behind the same operator port and snapshot.

Units: SI, world frame z up (docs/interfaces.md 1); times in s (flight time from the start of the flight, wall
time from ``clock``).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from app.flight import CONTROLLERS, FlightResult, flight_metadata, make_controller
from app.recording.recorder import FlightRecorder
from app.station.settings import LiveSettings
from app.station.sim_port import SimStation
from app.station.views import (
    FlightSummary,
    FlightWriter,
    FolderChooser,
    PlotSamples,
    Sample,
    Snapshot,
    TickStats,
)
from core.cable import cable_reading
from core.controllers.base import Controller, Measurement
from core.loop import LoopInput, LoopState, initial_loop_state, loop_step
from core.metrics import MetricsError
from core.model import Vec5, payload_position
from core.params import Gains, ParameterError, PlantParams, as_dict, check_value, with_values
from core.plant import PayloadPlant, Plant
from core.scenarios import CASES, Scenario, validate

Vec3 = tuple[float, float, float]

#: Simulation speeds offered to the operator: simulated seconds per wall second.
SPEEDS: dict[str, float] = {"real time": 1.0, "2x": 2.0, "as fast as possible": math.inf}


def _case4_kick() -> tuple[float, float]:
    d = CASES[4].disturbance
    if d is None:
        raise RuntimeError("case 4 has no disturbance")
    return d.dgamma_x, d.dgamma_y


#: The case-4 disturbance, applied on demand by "kick payload": swing-rate jump in rad/s.
KICK: tuple[float, float] = _case4_kick()
#: Plot and trail samples per simulated second.
SAMPLE_RATE = 50.0
#: Snapshots per wall second while flying.
SNAPSHOT_RATE = 60.0
#: Largest lag (s of wall time) the real-time pacer catches up on before it re-anchors and counts an overrun.
MAX_LAG = 0.25
#: Longest flight the operator may ask for, s.
MAX_DURATION = 3600.0
PHASES = ("ready", "flying", "finished")


class Reading(NamedTuple):
    """One tick's input: what the controller acts on, and (sim only) the true state and payload mass (kg)."""

    meas: Measurement
    truth: Measurement | None
    true_m_p: float


class SimPort:
    """The simulated plant the session flies: RK4 physics, perfect measurements, truth recorded.

    ``make_plant`` builds the plant of a scenario (``app.flight.make_plant``: the model it names, at its
    physics rate); the default is the paper's 5-DOF model.
    """

    def __init__(self, make_plant: Callable[[Scenario], Plant[Any]] | None = None) -> None:
        self._make_plant = make_plant if make_plant is not None else _payload_plant
        self._plant: Plant[Any] = self._make_plant(CASES[1])
        self._state: Any = self._plant.initial_state(CASES[1].q0, CASES[1].dq0)

    def configure(self, scenario: Scenario) -> None:
        self._plant = self._make_plant(scenario)
        self._state = self._plant.initial_state(scenario.q0, scenario.dq0)

    @property
    def source(self) -> str:
        return "sim"

    @property
    def plant(self) -> PlantParams | None:
        return self._plant.params

    def reset(self, q0: Vec5, dq0: Vec5) -> None:
        self._state = self._plant.initial_state(q0, dq0)

    def read(self, t: float) -> Reading:
        c = self._plant.coordinates(self._state)
        meas = Measurement(c.q, c.dq)
        return Reading(meas, meas, self._plant.params.m_p)

    def apply(self, force: Vec3, dt: float) -> None:
        self._state = self._plant.advance(self._state, force, dt)

    def cable(self, force: Vec3) -> tuple[float, bool]:
        """The cable's tension (N) and slack under ``force`` (N, world) now (``core.cable.cable_reading``)."""
        return cable_reading(self._plant, self._state, force)

    def kick(self, dgamma_x: float, dgamma_y: float) -> bool:
        self._state = self._plant.kick(self._state, dgamma_x, dgamma_y)
        return True

    def set_plant(self, params: PlantParams) -> bool:
        self._plant = self._plant.with_params(params)
        return True


def _payload_plant(sc: Scenario) -> Plant[Any]:
    return PayloadPlant(params=sc.plant, physics_dt=1.0 / sc.physics_rate)


# Mailbox messages: what the operator asks for. Each is applied at the start of the next tick.
@dataclass(frozen=True, slots=True)
class _Prepare:
    scenario: Scenario
    controller: str


@dataclass(frozen=True, slots=True)
class _Simple:
    what: str  # start, stop, reset, kick, revert_gains, default_gains


@dataclass(frozen=True, slots=True)
class _SetGains:
    changes: Mapping[str, float]
    source: str


@dataclass(frozen=True, slots=True)
class _SetPlant:
    changes: Mapping[str, float]


@dataclass(frozen=True, slots=True)
class _Inject:
    kind: str
    value: float


@dataclass(frozen=True, slots=True)
class _SetSpeed:
    speed: str


@dataclass(frozen=True, slots=True)
class _Saved:
    summary: FlightSummary


_Message = _Prepare | _Simple | _SetGains | _SetPlant | _SetSpeed | _Inject | _Saved


@dataclass(slots=True)
class _Flight:
    """A flight in the air: its scenario, law, loop state and record. Loop thread only."""

    number: int
    scenario: Scenario
    controller_name: str
    controller: Controller[Any]
    loop: LoopState
    recorder: FlightRecorder
    metadata: dict[str, Any]
    folder: Path
    dt: float
    n_ticks: int
    tick: int = 0
    kicked: bool = False
    sample_every: int = 1
    last: Reading | None = None
    force: Vec3 = (0.0, 0.0, 0.0)
    mp_hat: float = math.nan
    sim: SimStation | None = None

    @property
    def t(self) -> float:
        return self.tick * self.dt


class Session:
    """The control loop thread and its mailbox. Thread-safe methods: every public one.

    ``flights_root`` is the flight library; each finished flight goes into a new folder chosen by
    ``choose_folder`` and is written by ``write_flight`` on a background writer thread, so saving never stalls
    the loop. ``clock`` and ``sleep`` are injectable for tests.
    """

    def __init__(
        self,
        port: SimPort,
        flights_root: Path,
        write_flight: FlightWriter,
        choose_folder: FolderChooser,
        scenario: Scenario = CASES[1],
        controller: str = "adaptive",
        speed: str = "real time",
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        settings: LiveSettings | None = None,
    ) -> None:
        if controller not in CONTROLLERS:
            raise ParameterError(f"unknown controller {controller!r} (known: {', '.join(CONTROLLERS)})")
        if speed not in SPEEDS:
            raise ParameterError(f"unknown speed {speed!r} (known: {', '.join(SPEEDS)})")
        self._port = port
        self._settings = settings if settings is not None else LiveSettings()
        self._root = flights_root
        self._write_flight = write_flight
        self._choose_folder = choose_folder
        self._clock = clock
        self._sleep = sleep
        self._mailbox: queue.SimpleQueue[_Message] = queue.SimpleQueue()
        self._samples = PlotSamples()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="flight-writer"
        )
        # Loop-thread state below this line (written only by the loop thread once it runs).
        self._scenario = scenario
        self._controller = controller
        self._speed = speed
        self._gains = scenario.gains
        self._gains_seq = 0
        self._start_gains = scenario.gains
        self._flight: _Flight | None = None
        self._flight_count = 0
        self._phase = "ready"
        self._anchor = (0.0, 0.0)  # (wall s, flight s) the pacer measures from
        self._overruns = 0
        self._stats = TickStats()
        self._last: FlightSummary | None = None
        self._previous: FlightSummary | None = None
        self._saving = 0
        self._message = ""
        self._message_seq = 0
        self._next_snapshot = 0.0
        self._next_stats = 0.0
        self._stat_cache = (0.0, 0.0, 0.0)
        self._lateness = TickStats()
        self._snapshot = Snapshot()
        port.configure(scenario)
        self._snapshot = self._make_snapshot(0.0)

    # ----------------------------------------------------------------------------------------------
    # Thread control.
    def run_in_thread(self) -> Session:
        """Start the loop thread (once); returns ``self``."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="control-loop", daemon=True)
            self._thread.start()
        return self

    def close(self, timeout: float = 10.0) -> None:
        """Stop the loop (a flight in the air is ended and saved) and wait for pending saves."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        self._writer.shutdown(wait=True)

    def __enter__(self) -> Session:
        return self.run_in_thread()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------------------------
    # The operator port: each call only posts a message.
    def prepare(self, scenario: Scenario, controller: str) -> None:
        """Choose the next flight: scenario (start, target, plant, duration) and controller name."""
        self._mailbox.put(_Prepare(scenario, controller))

    def start_flight(self) -> None:
        """Take off: fly the prepared scenario with the gains and plant in force."""
        self._mailbox.put(_Simple("start"))

    def stop_flight(self) -> None:
        """End the flight in the air and save it."""
        self._mailbox.put(_Simple("stop"))

    def reset(self) -> None:
        """End any flight (saved) and put the vehicle back at the prepared start."""
        self._mailbox.put(_Simple("reset"))

    def kick(self) -> None:
        """Apply the case-4 swing-rate jump to the payload at the next tick."""
        self._mailbox.put(_Simple("kick"))

    def set_gains(self, changes: Mapping[str, float], source: str = "dashboard") -> None:
        """Change some gains; checked against their safe ranges, applied at the next tick, recorded."""
        self._mailbox.put(_SetGains(dict(changes), source))

    def revert_gains(self) -> None:
        """Back to the last good gains: those the current (or last) flight started with."""
        self._mailbox.put(_Simple("revert_gains"))

    def default_gains(self) -> None:
        """Back to the paper's gains (``core.params.Gains`` defaults)."""
        self._mailbox.put(_Simple("default_gains"))

    def set_plant(self, changes: Mapping[str, float]) -> None:
        """Change the simulated plant (payload mass, cable length, drag), live."""
        self._mailbox.put(_SetPlant(dict(changes)))

    def set_speed(self, speed: str) -> None:
        """Simulation speed, one of ``SPEEDS``."""
        self._mailbox.put(_SetSpeed(speed))

    def kill(self) -> None:
        """Operator kill of a supervised flight: zero thrust, latched until ``confirm()``."""
        self._mailbox.put(_Simple("kill"))

    def confirm(self) -> None:
        """Operator confirmation: leave hold, land or kill once the conditions are clear."""
        self._mailbox.put(_Simple("confirm"))

    def land(self) -> None:
        """Operator land of a supervised flight: hold where it is, then descend under position control."""
        self._mailbox.put(_Simple("land"))

    def inject_fault(self, kind: str, value: float) -> None:
        """Inject a mocap fault into the flight in the air (``app.station.sim_port.SimPlantPort.inject``)."""
        self._mailbox.put(_Inject(kind, float(value)))

    def arm(self) -> None:
        self._mailbox.put(_Simple("live_only"))

    def disarm(self) -> None:
        self._mailbox.put(_Simple("live_only"))

    def snapshot(self) -> Snapshot:
        """The latest published state."""
        return self._snapshot

    def drain_samples(self) -> list[Sample]:
        """The plot samples published since the last call (oldest first). One consumer at a time."""
        return self._samples.drain()

    def tick_durations(self) -> np.ndarray:
        """Compute time of the recent ticks in s, oldest first (for benchmarks). Any thread; approximate."""
        return self._stats.recent()

    def tick_lateness(self) -> np.ndarray:
        """How late (s) each recent paced tick started against its wall-clock schedule, oldest first."""
        return self._lateness.recent()

    @property
    def ticks(self) -> int:
        """Ticks flown since the session started."""
        return self._stats.count

    # ----------------------------------------------------------------------------------------------
    # The loop thread.
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                if self._flight is None:
                    self._idle()
                else:
                    self._fly_some()
        finally:
            if self._flight is not None:
                self._end_flight("session closed")
            self._publish(force=True)

    def _idle(self) -> None:
        """On the ground: wait for a message (at most 50 ms), then publish."""
        try:
            msg = self._mailbox.get(timeout=0.05)
        except queue.Empty:
            self._publish()
            return
        self._handle(msg)
        self._drain()
        self._publish(force=True)

    def _fly_some(self) -> None:
        """Tick while the pacer allows, then sleep until the next tick is due."""
        flight = self._flight
        assert flight is not None
        speed = SPEEDS[self._speed]
        paced = math.isfinite(speed)
        clock = self._clock
        budget_end = clock() + 0.02  # return to the outer loop (stop flag) at least every 20 ms
        while self._flight is flight:
            now = clock()
            if paced:
                wall0, t0 = self._anchor
                due = wall0 + (flight.t - t0) / speed
                if due > now:
                    self._publish()
                    self._sleep(min(due - now, 0.005))
                    return
                self._lateness.add(now - due)
                if now - due > MAX_LAG:
                    self._overruns += 1
                    self._anchor = (now, flight.t)
            self._tick(flight, now)
            if now >= budget_end:
                self._publish()
                return
        self._publish(force=True)

    def _drain(self) -> None:
        mailbox = self._mailbox
        while not mailbox.empty():
            try:
                msg = mailbox.get_nowait()
            except queue.Empty:
                return
            self._handle(msg)

    def _tick(self, flight: _Flight, wall: float) -> None:
        """One control tick: mailbox, disturbance, measurement, control law, record, actuate."""
        t_start = time.perf_counter()
        if not self._mailbox.empty():
            self._drain()
            if self._flight is not flight:
                return
        t = flight.t
        sc = flight.scenario
        port = self._port
        if not flight.kicked and sc.disturbance is not None and t >= sc.disturbance.t - 1e-12:
            d = sc.disturbance
            port.kick(d.dgamma_x, d.dgamma_y)
            flight.recorder.event(
                t, "disturbance", {"dgamma_x": d.dgamma_x, "dgamma_y": d.dgamma_y, "source": "scenario"}
            )
            flight.kicked = True
        if flight.sim is not None:
            self._supervised_tick(flight, t_start)
            return
        reading = port.read(t)
        out, flight.loop = loop_step(flight.controller, flight.loop, LoopInput(t, reading.meas), flight.dt)
        loop = flight.loop
        flight.recorder.append(
            t,
            reading.meas,
            loop.target,
            out.control,
            out.mode,
            loop.gains,
            reading.truth,
            reading.true_m_p,
            port.cable(out.force),  # the log's tension and slack, as fly records them
        )
        flight.last = reading
        flight.force = out.force
        flight.mp_hat = out.control.estimates.m_p_hat
        if flight.tick % flight.sample_every == 0:
            self._sample(flight, reading, out.force, out.control.estimates.m_p_hat)
        if flight.tick >= flight.n_ticks:
            self._stats.add(time.perf_counter() - t_start)
            self._end_flight("complete")
            return
        port.apply(out.force, flight.dt)
        flight.tick += 1
        self._stats.add(time.perf_counter() - t_start)

    def _supervised_tick(self, flight: _Flight, t_start: float) -> None:
        """One tick of a supervised flight: the station on the simulated plant (``SimStation``)."""
        sim = flight.sim
        assert sim is not None
        tick = sim.measure_and_step(flight.t)
        if tick is None:
            return
        truth, true_m_p = sim.port.truth()
        reading = Reading(tick.meas, truth, true_m_p)
        flight.loop = sim.station.loop_state
        flight.last = reading
        flight.force = tick.output.force
        flight.mp_hat = tick.estimates.m_p_hat
        if flight.tick % flight.sample_every == 0:
            self._sample(flight, reading, flight.force, flight.mp_hat)
        if flight.tick >= flight.n_ticks:
            self._stats.add(time.perf_counter() - t_start)
            self._end_flight("complete")
            return
        sim.actuate(flight.dt)
        flight.tick += 1
        self._stats.add(time.perf_counter() - t_start)

    def _sample(self, flight: _Flight, reading: Reading, force: Vec3, mp_hat: float) -> None:
        self._samples.add(
            flight.number,
            flight.t,
            reading.meas.q,
            flight.loop.target,
            force,
            mp_hat,
            reading.true_m_p,
            self._port.plant,
        )

    # ----------------------------------------------------------------------------------------------
    # Messages.
    def _notify(self, text: str) -> None:
        self._message = text
        self._message_seq += 1

    def _handle(self, msg: _Message) -> None:
        try:
            if isinstance(msg, _SetGains):
                self._apply_gains(msg.changes, msg.source)
            elif isinstance(msg, _Simple):
                self._simple(msg.what)
            elif isinstance(msg, _SetPlant):
                self._apply_plant(msg.changes)
            elif isinstance(msg, _SetSpeed):
                if msg.speed not in SPEEDS:
                    raise ParameterError(f"unknown speed {msg.speed!r} (known: {', '.join(SPEEDS)})")
                self._speed = msg.speed
                if self._flight is not None:
                    self._anchor = (self._clock(), self._flight.t)
            elif isinstance(msg, _Inject):
                flight = self._flight
                if flight is None or flight.sim is None:
                    raise ParameterError("faults are injected into a supervised flight in the air")
                what = flight.sim.port.inject(msg.kind, msg.value)
                flight.recorder.event(flight.t, "fault", {"kind": msg.kind, "value": msg.value})
                self._notify(f"fault injected: {what}")
            elif isinstance(msg, _Prepare):
                self._prepare(msg.scenario, msg.controller)
            else:
                self._saved(msg.summary)
        except ParameterError as exc:
            self._notify(f"refused: {exc}")
        self._next_snapshot = 0.0

    def _simple(self, what: str) -> None:
        flight = self._flight
        if what == "start":
            if flight is not None:
                raise ParameterError("a flight is already in the air")
            self._start()
        elif what == "stop":
            if flight is None:
                raise ParameterError("no flight in the air to stop")
            self._end_flight("operator stop")
        elif what == "reset":
            if flight is not None:
                self._end_flight("operator reset")
            self._port.reset(self._scenario.q0, self._scenario.dq0)
            self._phase = "ready"
        elif what in ("kill", "confirm", "land"):
            if flight is None or flight.sim is None:
                raise ParameterError(f"{what} needs a supervised flight in the air (scenario.limits=vehicle)")
            station = flight.sim.station
            {"kill": station.kill, "confirm": station.confirm, "land": station.land}[what]()
            self._notify(f"operator {what} at t = {flight.t:.2f} s")
        elif what == "kick":
            if flight is None:
                raise ParameterError("kick payload needs a flight in the air")
            if flight.sim is not None:
                flight.sim.port.kick(*KICK)
            if not self._port.kick(*KICK):
                raise ParameterError("this vehicle cannot be kicked (not a simulation)")
            flight.recorder.event(
                flight.t, "disturbance", {"dgamma_x": KICK[0], "dgamma_y": KICK[1], "source": "operator"}
            )
            self._notify(
                f"payload kicked at t = {flight.t:.2f} s: swing rates +{KICK[0]:g}, +{KICK[1]:g} rad/s"
            )
        elif what == "revert_gains":
            self._replace_gains(self._start_gains, "revert to last good")
        elif what == "default_gains":
            self._replace_gains(Gains(), "paper defaults")
        elif what == "live_only":
            raise ParameterError("arm and disarm are for a vehicle with an autopilot (serve --mavlink)")

    def _prepare(self, scenario: Scenario, controller: str) -> None:
        if self._flight is not None:
            raise ParameterError("stop the flight before choosing another scenario or controller")
        if controller not in CONTROLLERS:
            raise ParameterError(f"unknown controller {controller!r} (known: {', '.join(CONTROLLERS)})")
        if not 0.0 < scenario.duration <= MAX_DURATION:
            raise ParameterError(f"duration must be in (0, {MAX_DURATION:g}] s, got {scenario.duration:g}")
        self._scenario = scenario
        self._controller = controller
        self._port.configure(scenario)
        self._phase = "ready"

    def _check_barrier(self, gains: Gains) -> None:
        """Refuse an overshoot bound that the vehicle is already outside of (eq 17 while flying)."""
        flight = self._flight
        if flight is None or flight.last is None:
            return
        q, target = flight.last.meas.q, flight.loop.target
        for i, axis in enumerate("xyz"):
            eps = getattr(gains, f"eps_{axis}")
            e = abs(q[i] - target[i])
            if eps <= e:
                raise ParameterError(
                    f"eps_{axis}={eps:g} m would put the vehicle outside its barrier (|e_{axis}| = {e:.3g} m now)"
                )

    def _apply_gains(self, changes: Mapping[str, float], source: str) -> None:
        for name, value in changes.items():
            check_value(Gains, name, value)
        new = with_values(self._gains, dict(changes))
        self._replace_gains(new, source)

    def _replace_gains(self, new: Gains, source: str) -> None:
        if new == self._gains:
            return
        self._check_barrier(new)
        old = as_dict(self._gains)
        diff = {k: v for k, v in as_dict(new).items() if v != old[k]}
        self._gains = new
        self._gains_seq += 1
        flight = self._flight
        if flight is not None:
            # The recorder logs the change itself (a ``gain_change`` event and the gain_* columns) at the
            # next tick; the operator's action is recorded here with where it came from.
            flight.loop = dataclasses.replace(flight.loop, gains=new)
            if flight.sim is not None:  # the station applies them at its next tick, like any gains
                flight.sim.station.set_gains(as_dict(new))
            if source != "dashboard":
                flight.recorder.event(flight.t, "operator", {"action": source, "changes": diff})
        if source != "dashboard":
            self._notify(f"gains: {source}")

    def _apply_plant(self, changes: Mapping[str, float]) -> None:
        plant = self._port.plant
        if plant is None:
            raise ParameterError("the plant can only be changed in simulation")
        new = with_values(plant, dict(changes))
        if new == plant:
            return
        self._port.set_plant(new)
        flight = self._flight
        if flight is not None and flight.sim is not None:
            flight.sim.port.set_plant(new)
        if flight is not None:
            before = as_dict(plant)
            diff = {k: v for k, v in as_dict(new).items() if v != before[k]}
            flight.recorder.event(
                flight.t, "plant_change", {"changed": {k: [before[k], v] for k, v in diff.items()}}
            )

    def _start(self) -> None:
        plant = self._port.plant
        sc = dataclasses.replace(
            self._scenario, gains=self._gains, plant=plant if plant is not None else self._scenario.plant
        )
        validate(sc)
        controller = make_controller(self._controller, sc)
        self._port.reset(sc.q0, sc.dq0)
        self._flight_count += 1
        folder = self._choose_folder(self._root, sc.name, self._controller)
        metadata = flight_metadata(sc, self._controller, self._port.source)
        metadata["session_flight"] = self._flight_count
        recorder = FlightRecorder(with_truth=self._port.source == "sim", journal=folder, metadata=metadata)
        sim = None
        if sc.limits == "vehicle":  # supervised: the station flies it, mocap and estimator as live
            settings = self._settings
            sim = SimStation(sc, self._controller, settings, recorder, mocap=True)
            metadata["live"] = {"settings": settings.describe(), "faults": sc.faults.describe()}
        dt = 1.0 / sc.control_rate
        flight = _Flight(
            number=self._flight_count,
            scenario=sc,
            controller_name=self._controller,
            controller=controller,
            loop=initial_loop_state(controller, sc.gains, sc.target),
            recorder=recorder,
            metadata=metadata,
            folder=folder,
            dt=dt,
            n_ticks=math.floor(sc.duration * sc.control_rate + 1e-9),
            sample_every=max(1, round(sc.control_rate / SAMPLE_RATE)),
            sim=sim,
        )
        self._start_gains = sc.gains
        self._flight = flight
        self._phase = "flying"
        self._anchor = (self._clock(), 0.0)
        self._notify(f"flight {flight.number} started: {sc.name}, {self._controller}")

    def _end_flight(self, why: str) -> None:
        flight = self._flight
        assert flight is not None
        self._flight = None
        self._phase = "finished"
        metadata = dict(flight.metadata)
        metadata["ended"] = why
        metadata["t_end"] = flight.t
        result = FlightResult(recorder=flight.recorder, metadata=metadata)
        label = f"#{flight.number} {flight.scenario.name} {flight.controller_name}"
        if len(flight.recorder) == 0:
            flight.recorder.abort()
            self._notify(f"flight {flight.number} ended before its first tick: nothing recorded")
            return
        self._saving += 1
        self._notify(f"flight {flight.number} {why} at t = {flight.t:.2f} s; saving")
        self._writer.submit(self._save, flight.number, flight.folder, flight.controller_name, label, result)

    def _save(self, number: int, folder: Path, controller: str, label: str, result: FlightResult) -> None:
        """Writer thread: finish the flight folder (log, metrics, report), then tell the loop."""
        metrics: dict[str, Any] | None = None
        note = ""
        try:
            metrics = self._write_flight(folder, result, controller)
        except MetricsError as exc:
            note = f"no metrics: {exc}"
        except Exception as exc:  # the loop must hear about any failure; the operator sees it
            note = f"could not save the flight: {type(exc).__name__}: {exc}"
        self._mailbox.put(_Saved(FlightSummary(number, folder, label, metrics, note)))

    def _saved(self, summary: FlightSummary) -> None:
        self._saving -= 1
        if summary.metrics is not None:
            self._previous, self._last = self._last, summary
            self._notify(f"flight {summary.flight} saved to {summary.folder}")
        else:
            self._notify(f"flight {summary.flight}: {summary.note}")

    # ----------------------------------------------------------------------------------------------
    # Publishing.
    def _publish(self, force: bool = False) -> None:
        now = self._clock()
        if not force and now < self._next_snapshot:
            return
        self._next_snapshot = now + 1.0 / SNAPSHOT_RATE
        self._snapshot = self._make_snapshot(now)

    def _make_snapshot(self, now: float) -> Snapshot:
        flight = self._flight
        port = self._port
        if now >= self._next_stats:
            self._next_stats = now + 0.25
            p50, p99 = self._stats.percentiles_ms()
            rate = self._stats.rate(now)
            self._stat_cache = (rate, p50, p99)
        rate, p50, p99 = self._stat_cache
        sc = flight.scenario if flight is not None else self._scenario
        if flight is not None and flight.last is not None:
            reading = flight.last
            force, mp_hat, t = flight.force, flight.mp_hat, flight.t
        else:
            reading = port.read(0.0)
            prev = self._snapshot
            keep = self._phase == "finished"
            force = prev.force if keep else (0.0, 0.0, 0.0)
            mp_hat = prev.mp_hat if keep else math.nan
            t = prev.t if keep else 0.0
        q, dq = reading.meas.q, reading.meas.dq
        plant = port.plant
        payload = (
            tuple(float(v) for v in payload_position(q, plant)) if plant is not None else (math.nan,) * 3
        )
        flying = flight is not None
        tension, slack = math.nan, False
        if flight is not None and flight.last is not None:
            tension, slack = (flight.sim.port if flight.sim is not None else port).cable(force)
        return Snapshot(
            phase=self._phase,
            mode=flight.loop.mode if flight is not None else "idle",
            source=port.source,
            scenario=sc.name,
            scenario_notes=sc.notes,
            controller=flight.controller_name if flight is not None else self._controller,
            speed=self._speed,
            flight=flight.number if flight is not None else self._flight_count,
            t=t,
            duration=sc.duration,
            q=q,
            dq=dq,
            force=force,
            target=sc.target,
            start=(sc.q0[0], sc.q0[1], sc.q0[2]),
            payload=payload,  # type: ignore[arg-type]
            initial_error=sc.initial_error(),
            plant=plant,
            gains=self._gains,
            gains_seq=self._gains_seq,
            start_gains=self._start_gains,
            mp_hat=mp_hat,
            control_rate_hz=rate if flying else 0.0,
            sim_rate=rate / sc.control_rate if flying else 0.0,
            tick_p50_ms=p50,
            tick_p99_ms=p99,
            overruns=self._overruns,
            recording=flying,
            recorded_ticks=len(flight.recorder) if flight is not None else 0,
            saving=self._saving,
            last=self._last,
            previous=self._previous,
            message=self._message,
            message_seq=self._message_seq,
            cable_slack=slack,
            cable_tension=tension,
        )
