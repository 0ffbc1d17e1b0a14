"""The dashboard's session on the simulated plant: one thread that flies, records and saves flights.

Every flight is the station on the simulated plant (``app.station.sim_port.SimStation``): supervised
(limits, modes, failsafes, mocap and estimator as live) under ``scenario.limits=vehicle``, the paper's
unlimited model under ``scenario.limits=paper``. This module only paces it against the wall clock at the
chosen speed (real time, 2x, as fast as possible), applies the operator's requests and publishes what the
dashboard shows. A live vehicle is flown by the same ``Station`` behind ``app.station.live_station.LiveStation``.

Threads (docs/architecture.md "Threads"): the operator's commands (dashboard callbacks) only call the small
methods of ``Session``, which put a message into a mailbox; the loop thread drains the mailbox at the start of
every tick and is the only writer of loop state. What the dashboard shows is published the other way as an
immutable ``Snapshot`` (an atomic reference swap, at most ``SNAPSHOT_RATE`` Hz of wall time) and a queue of
decimated ``Sample`` rows for the plots and trails. The loop thread never calls viser.

Units: SI, world frame z up (docs/interfaces.md 1); times in s (flight time from the start of the flight, wall
time from ``clock``).
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from app.recording.flight_result import FlightResult
from app.station.session_flight import Flight, mission_scenario, new_flight, operator_request, vehicle_fields
from app.station.session_gains import (
    GainMessage,
    OperatorGainRequests,
    SessionGains,
    Suggester,
    check_barrier,
)
from app.station.session_requests import (
    KICK,
    MAX_DURATION,
    MAX_LAG,
    SNAPSHOT_RATE,
    SPEEDS,
    GoTo,
    Inject,
    LoadMission,
    Message,
    OperatorRequests,
    Prepare,
    Saved,
    SetGains,
    SetPlant,
    SetSpeed,
    Simple,
    StepTest,
    operator_takeoff,
)
from app.station.settings import LiveSettings
from app.station.station import Station
from app.station.views import (
    FlightSummary,
    FlightWriter,
    FolderChooser,
    PlotSamples,
    Sample,
    Snapshot,
    TickStats,
    write_summary,
)
from core.engine import CONTROLLERS
from core.params import Gains, ParameterError, PlantParams, as_dict, check_value, with_values
from core.scenarios import CASES, Scenario, validate

Vec3 = tuple[float, float, float]


class Session(OperatorRequests, OperatorGainRequests):
    """The control loop thread behind its operator port (``OperatorRequests``); public methods thread-safe.

    ``flights_root`` is the flight library; each finished flight goes into a new folder chosen by
    ``choose_folder`` and is written by ``write_flight`` on a background writer thread, so saving never stalls
    the loop. ``settings`` is the supervision of ``scenario.limits=vehicle`` flights. ``clock`` and ``sleep``
    are injectable for tests. ``on_station``: called in the loop's thread with each flight's ``Station``
    before its first tick (``serve --foxglove`` chains its ``on_tick``).
    """

    def __init__(
        self,
        flights_root: Path,
        write_flight: FlightWriter,
        choose_folder: FolderChooser,
        scenario: Scenario = CASES[1],
        controller: str = "adaptive",
        speed: str = "real time",
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        settings: LiveSettings | None = None,
        suggest: Suggester | None = None,
    ) -> None:
        if controller not in CONTROLLERS:
            raise ParameterError(f"unknown controller {controller!r} (known: {', '.join(CONTROLLERS)})")
        if speed not in SPEEDS:
            raise ParameterError(f"unknown speed {speed!r} (known: {', '.join(SPEEDS)})")
        self._settings = settings if settings is not None else LiveSettings()
        self._root = flights_root
        self._write_flight = write_flight
        self._choose_folder = choose_folder
        self._clock = clock
        self._sleep = sleep
        super().__init__(queue.SimpleQueue())
        self._samples = PlotSamples()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="flight-writer")
        self._leg_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="leg-metrics")
        self.on_station: Callable[[Station], None] | None = None
        # Loop-thread state below this line (written only by the loop thread once it runs).
        self._scenario = scenario
        self._plant: PlantParams = scenario.plant  # the plant the next flight flies (edited on the ground)
        self._controller = controller
        self._speed = speed
        self._desk = SessionGains(scenario, controller, self._settings, paced=math.isfinite(SPEEDS[speed]))
        self._suggest = suggest
        self._start_gains = scenario.gains
        self._flight: Flight | None = None
        self._ended: Flight | None = None  # the last flight, shown where it ended until the next one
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
        self._leg_pool.shutdown(wait=True)

    def __enter__(self) -> Session:
        return self.run_in_thread()

    def __exit__(self, *exc: object) -> None:
        self.close()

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
            self._tick(flight)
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

    def _tick(self, flight: Flight) -> None:
        """One control tick: the operator's messages, then the station's measure, law, record and command."""
        t_start = time.perf_counter()
        if not self._mailbox.empty():
            self._drain()
            if self._flight is not flight:
                return
        if not flight.step(self._samples):
            return
        over = flight.done_at is not None and flight.t >= flight.done_at + 1.0  # landed: a second more
        if flight.tick >= flight.n_ticks or over:
            self._stats.add(time.perf_counter() - t_start)
            self._end_flight("mission complete" if over else "complete")
            return
        flight.sim.actuate(flight.dt)
        flight.tick += 1
        self._stats.add(time.perf_counter() - t_start)

    # ----------------------------------------------------------------------------------------------
    # Messages.
    def _notify(self, text: str) -> None:
        self._message = text
        self._message_seq += 1

    def _handle(self, msg: Message) -> None:
        try:
            if isinstance(msg, SetGains):
                self._apply_gains(msg.changes, msg.source)
            elif isinstance(msg, GainMessage):
                last = self._last.folder if self._last is not None else None
                line = self._desk.handle(msg, last, self._suggest)
                if line is not None:
                    self._notify(line)
            elif isinstance(msg, Simple):
                self._simple(msg.what)
            elif isinstance(msg, SetPlant):
                self._apply_plant(msg.changes)
            elif isinstance(msg, SetSpeed):
                if msg.speed not in SPEEDS:
                    raise ParameterError(f"unknown speed {msg.speed!r} (known: {', '.join(SPEEDS)})")
                self._speed = msg.speed
                self._desk.paced(math.isfinite(SPEEDS[msg.speed]))
                if self._flight is not None:
                    self._anchor = (self._clock(), self._flight.t)
            elif isinstance(msg, Inject):
                flight = self._flight
                if flight is None or not flight.supervised:
                    raise ParameterError("faults are injected into a supervised flight in the air")
                what = flight.sim.port.inject(msg.kind, msg.value)
                flight.recorder.event(flight.t, "fault", {"kind": msg.kind, "value": msg.value})
                self._notify(f"fault injected: {what}")
            elif isinstance(msg, Prepare):
                self._prepare(msg.scenario, msg.controller)
            elif isinstance(msg, GoTo | StepTest):
                self._notify(operator_request(self._flight, "legs", msg))
            elif isinstance(msg, LoadMission):
                self._load_mission(msg)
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
            self._ended = None
            self._phase = "ready"
        elif what in ("kill", "confirm", "land"):
            if flight is None or not flight.supervised:
                raise ParameterError(f"{what} needs a supervised flight in the air (scenario.limits=vehicle)")
            station = flight.sim.station
            {"kill": station.kill, "confirm": station.confirm, "land": station.land}[what]()
            self._notify(f"operator {what} at t = {flight.t:.2f} s")
        elif what in ("takeoff", "setdown"):
            self._notify(operator_request(flight, what))
        elif what == "kick":
            if flight is None:
                raise ParameterError("kick payload needs a flight in the air")
            flight.sim.port.kick(*KICK)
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
        self._plant = scenario.plant
        self._controller = controller
        self._desk.prepared(scenario, controller)
        self._ended = None
        self._phase = "ready"

    def _load_mission(self, msg: LoadMission) -> None:
        if self._flight is not None:
            raise ParameterError("stop the flight before loading a mission")
        self._prepare(mission_scenario(self._scenario, msg.mission, self._settings), self._controller)
        self._notify(f"mission {msg.mission.name} loaded: {len(msg.mission.legs)} legs; Start to fly it")

    def _apply_gains(self, changes: Mapping[str, float], source: str) -> None:
        for name, value in changes.items():
            check_value(Gains, name, value)
        self._replace_gains(with_values(self._desk.gains, dict(changes)), source)

    def _replace_gains(self, new: Gains, source: str) -> None:
        """Ask for ``new`` through the guard (the flight's station decides; on the ground, the session)."""
        flight = self._flight
        if flight is not None and flight.meas is not None:
            check_barrier(new, flight.meas.q, flight.sim.station.loop_state.target)
        old = as_dict(self._desk.gains)
        diff = {k: v for k, v in as_dict(new).items() if v != old[k]}
        if flight is not None and source not in ("dashboard", "preview"):
            flight.recorder.event(flight.t, "operator", {"action": source, "changes": diff})
        line = self._desk.request(diff, source)
        if line is not None:
            self._notify(line)
        elif source != "dashboard":
            self._notify(f"gains: {source}")

    def _apply_plant(self, changes: Mapping[str, float]) -> None:
        plant = self._plant
        new = with_values(plant, dict(changes))
        if new == plant:
            return
        self._plant = new
        flight = self._flight
        if flight is not None:
            flight.sim.port.set_plant(new)
            before = as_dict(plant)
            diff = {k: v for k, v in as_dict(new).items() if v != before[k]}
            flight.recorder.event(
                flight.t, "plant_change", {"changed": {k: [before[k], v] for k, v in diff.items()}}
            )

    def _start(self) -> None:
        sc = operator_takeoff(dataclasses.replace(self._scenario, gains=self._desk.gains, plant=self._plant))
        validate(sc)
        self._flight_count += 1
        folder = self._choose_folder(self._root, sc.name, self._controller)
        flight = new_flight(self._flight_count, sc, self._controller, self._settings, folder, self._leg_pool)
        self._start_gains = sc.gains
        self._desk.attach(flight.sim.station)
        if self.on_station is not None:
            self.on_station(flight.sim.station)
        self._flight, self._ended, self._phase = flight, None, "flying"
        self._anchor = (self._clock(), 0.0)
        self._notify(f"flight {flight.number} started: {sc.name}, {self._controller}")

    def _end_flight(self, why: str) -> None:
        flight = self._flight
        assert flight is not None
        self._flight = None
        self._desk.detach()
        self._ended = flight
        self._phase = "finished"
        if flight.legs is not None:
            flight.legs.finish()
        metadata = dict(flight.metadata)
        metadata["ended"] = why
        metadata["t_end"] = flight.t
        if flight.supervised:
            metadata["live"]["counters"] = flight.sim.station.snapshot_counters()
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
        self._mailbox.put(Saved(write_summary(self._write_flight, number, folder, controller, label, result)))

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
        if now >= self._next_stats:
            self._next_stats = now + 0.25
            p50, p99 = self._stats.percentiles_ms()
            self._stat_cache = (self._stats.rate(now), p50, p99)
        rate, p50, p99 = self._stat_cache
        flight = self._flight
        self._desk.follow()
        sc = flight.scenario if flight is not None else self._scenario
        flying = flight is not None
        return Snapshot(
            **vehicle_fields(flight, self._ended, sc, self._plant),
            phase=self._phase,
            source="sim",
            controller=flight.controller_name if flight is not None else self._controller,
            speed=self._speed,
            flight=flight.number if flight is not None else self._flight_count,
            **self._desk.view(),
            start_gains=self._start_gains,
            control_rate_hz=rate if flying else 0.0,
            sim_rate=rate / sc.control_rate if flying else 0.0,
            tick_p50_ms=p50,
            tick_p99_ms=p99,
            overruns=self._overruns,
            saving=self._saving,
            last=self._last,
            previous=self._previous,
            message=self._message,
            message_seq=self._message_seq,
        )
