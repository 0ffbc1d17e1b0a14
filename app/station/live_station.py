"""The dashboard's operator port on a live vehicle: ``LiveStation`` drives ``app.station.station.Station``.

``swingfree serve --mocap zenoh`` and ``serve --mavlink URL`` fly the same ``Station`` as ``fly --mocap
zenoh`` / ``fly --mavlink`` (estimator, failsafes, recorder, events), run in a thread of its own. This module
is only the adapter between that loop and ``web.ports.Operator``: every operator command becomes one of the
loop's thread-safe requests (``begin_flight``, ``end_flight``, ``set_gains``, ``configure``, ``kill``,
``confirm``: each only posts to the loop's mailbox), and ``snapshot()`` builds the dashboard's view from the
loop's latest immutable ``StationTick`` (``app.station.live_view``). ``on_tick`` (the loop's thread) only
appends decimated plot samples, counts, and turns mode transitions into operator notices; it never blocks.

Flights: Start opens the mocap gate (zenoh: before it the loop sees no mocap, stays ``idle`` and commands
zero thrust, so ``mocap-sim`` stays on its stand; MAVLink: the bridge opens it once the autopilot is armed in
offboard) and asks the loop to record from the next measurement; Stop, the scenario's duration or closing
the station end the record, which a writer thread saves into the flight library (``flight.parquet``,
metrics, report) like a simulated flight. After Stop the loop goes on flying the vehicle at the target (a
real vehicle cannot vanish); KILL (hold to confirm) latches zero thrust, Confirm leaves kill / a failsafe
when ``[live] resume = "confirm"``.

Units: SI, world frame z up; times in s.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import datetime as dt
import logging
import math
import threading
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from pathlib import Path
from typing import Any

from app.recording.flight_result import FlightResult, flight_metadata
from app.recording.recorder import FlightRecorder
from app.station.live_view import LiveFacts, live_snapshot, mocap_preview
from app.station.mailbox import GatedMailbox
from app.station.session_gains import LiveGainRequests, Suggester, SuggestRunner, check_barrier
from app.station.session_requests import StationLegRequests, mission_fields, operator_takeoff
from app.station.settings import LiveSettings, check_mission
from app.station.station import Station, StationTick
from app.station.views import (
    FlightSummary,
    FlightWriter,
    FolderChooser,
    LegWatch,
    PlotSamples,
    Sample,
    Snapshot,
    TickStats,
    write_summary,
)
from core.autopilot import AutopilotStatus
from core.controllers.base import Measurement
from core.engine import CONTROLLERS
from core.mission import Mission
from core.params import Gains, ParameterError, as_dict, check_value, with_values
from core.scenarios import Scenario

log = logging.getLogger("swingfree.live")

Vec3 = tuple[float, float, float]
#: Plot samples per second of flight time.
SAMPLE_RATE = 50.0


@dataclasses.dataclass(frozen=True, slots=True)
class AutopilotHooks:
    """The autopilot side of a MAVLink link: its status and the panel's actions (all thread-safe)."""

    status: Callable[[], AutopilotStatus]
    arm: Callable[[], Any]
    disarm: Callable[[], Any]
    kill: Callable[[], Any]


class LiveStation(StationLegRequests, LiveGainRequests):
    """``web.ports.Operator`` over a running ``Station`` (see the module docstring).

    ``mailbox`` is the loop's gated mailbox; ``open_gate`` says whether Start opens it (zenoh) or someone
    else does (the MAVLink bridge). ``source`` is the logs' ``source``; ``metadata`` is merged into every
    flight's metadata; ``autopilot`` the MAVLink hooks (None without a link); ``close_link`` closes the
    transports after the loop stopped.
    """

    def __init__(
        self,
        loop: Station,
        mailbox: GatedMailbox,
        *,
        settings: LiveSettings,
        source: str,
        open_gate: bool,
        flights_root: Path,
        write_flight: FlightWriter,
        choose_folder: FolderChooser,
        metadata: Mapping[str, Any] | None = None,
        autopilot: AutopilotHooks | None = None,
        close_link: Callable[[], None] | None = None,
        suggest: Suggester | None = None,
    ) -> None:
        self.loop = loop
        self.suggester, self._suggest = SuggestRunner(), suggest
        self.mailbox = mailbox
        self.settings = settings
        self.source = source
        self.autopilot = autopilot
        self._open_gate = open_gate
        self._root = flights_root
        self._write_flight = write_flight
        self._choose_folder = choose_folder
        self._extra = dict(metadata or {})
        self._close_link = close_link
        self._lock = threading.Lock()
        self._samples = PlotSamples()
        self._writer = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="flight-writer"
        )
        self._leg_pool = concurrent.futures.ThreadPoolExecutor(
            max_workers=1, thread_name_prefix="leg-metrics"
        )
        self._legs = LegWatch(self._leg_pool)  # the flight's legs (replaced at each Start)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: str | None = None
        # Shared state below: written under ``_lock``.
        self._scenario: Scenario = loop.scenario
        self._controller = loop.controller_name
        self._flight_count = 0
        self._flying = False  # Start pressed, the record not yet ended
        self._ending = False
        self._flight_number = 0
        self._start_q: Vec3 | None = None
        self._start_gains: Gains = loop.scenario.gains
        self._last: FlightSummary | None = None
        self._previous: FlightSummary | None = None
        self._saving = 0
        self._message = ""
        self._message_seq = 0
        self._ever_flown = False
        self._folders: dict[int, tuple[Path, str, str]] = {}
        # Loop-thread state (``on_tick``).
        self._stats = TickStats()
        self._rate = 0.0
        self._next_rate = 0.0
        self._recorded = 0
        self._next_sample = -math.inf
        self._gains_seq = 0
        self._gains_seen: Gains | None = None
        self._t_shown = 0.0

    # --------------------------------------------------------------------------------------- threads

    def run_in_thread(self) -> LiveStation:
        """Run the loop in its own thread (once)."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="live-loop", daemon=True)
            self._thread.start()
        return self

    def _run(self) -> None:
        try:
            self.loop.run(stop=self._stop)
        except Exception as exc:  # never silently: the operator sees it, the log says it
            self.error = f"{type(exc).__name__}: {exc}"
            log.error("the live loop stopped: %s", self.error)
            self._notify(f"could not go on flying: {self.error}")

    def close(self, timeout: float = 10.0) -> None:
        """End and save a flight being recorded, stop the loop, close the link, wait for the saves."""
        if self._thread is not None and self._thread.is_alive():
            with self._lock:
                flying = self._flying
            if flying:
                self._end("session closed").result(timeout)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        if self._close_link is not None:
            self._close_link()
        self._writer.shutdown(wait=True)
        self._leg_pool.shutdown(wait=True)

    # ------------------------------------------------------------------------------- loop callback

    def on_tick(self, tick: StationTick) -> None:
        """The loop's thread, after every tick: stats, plot samples, notices, end of the flight's time."""
        now = tick.cmd.t
        self._stats.add(tick.compute_s)
        if now >= self._next_rate:
            self._next_rate = now + 0.25
            self._rate = self._stats.rate(now)
        if tick.gains != self._gains_seen:
            self._gains_seen = tick.gains
            self._gains_seq += 1
        tr = tick.output.transition
        if tr is not None:
            self._notify(f"mode {tr.from_mode} -> {tr.to_mode}: {tr.reason}")
        if not tick.recorded:
            return
        self._recorded += 1
        self._t_shown = tick.t
        self._legs.add(tick.t, tick.meas.q, tick.target, tick.output.leg, tick.gains)
        if tick.t >= self._next_sample:
            self._next_sample = tick.t + 1.0 / SAMPLE_RATE
            self._sample(tick)
        with self._lock:
            due = self._flying and not self._ending and tick.t >= self._scenario.duration
        if due:
            self._end("complete")

    def _sample(self, tick: StationTick) -> None:
        # The true payload mass is unknown on a live vehicle.
        self._samples.add(
            self._flight_number, tick.t, tick.meas.q, tick.target, tick.cmd.force, tick.estimates.m_p_hat,
            math.nan, self.loop.scenario.plant,
        )  # fmt: skip

    # ----------------------------------------------------------------------------- operator commands

    def _notify(self, text: str) -> None:
        with self._lock:
            self._message = text
            self._message_seq += 1

    def prepare(self, scenario: Scenario, controller: str) -> None:
        """Fly ``scenario``'s target and the plant the controller knows with ``controller``, keeping the gains
        in force (the start is wherever the vehicle is)."""
        with self._lock:
            flying = self._flying
        if flying:
            self._notify("refused: stop the flight before choosing another scenario or controller")
            return
        if controller not in CONTROLLERS:
            self._notify(f"refused: unknown controller {controller!r}")
            return
        latest = self.loop.latest
        gains = latest.gains if latest is not None else self._scenario.gains
        sc = operator_takeoff(dataclasses.replace(scenario, gains=gains))

        def done(fut: Future[str | None]) -> None:
            why = fut.result()
            if why is not None:
                self._notify(f"refused: {why}")
                return
            with self._lock:
                self._scenario, self._controller = sc, controller

        self.loop.configure(sc, controller).add_done_callback(done)

    def start_flight(self) -> None:
        """Record a flight from the next measurement; opens the mocap gate (zenoh)."""
        with self._lock:
            if self._flying:
                self._message, self._message_seq = (
                    "refused: a flight is already in the air",
                    self._message_seq + 1,
                )
                return
            self._flying, self._ending = True, False
            self._flight_count += 1
            number = self._flight_count
            sc, controller = self._scenario, self._controller
            self._start_q = None
        folder = self._choose_folder(self._root, sc.name, controller)
        latest = self.loop.latest
        gains = latest.gains if latest is not None else sc.gains
        with self._lock:
            self._start_gains = gains
        self._recorded = 0
        self._next_sample = -math.inf
        self._legs = LegWatch(self._leg_pool)
        self.loop.begin_flight(self._recorder_factory(number, sc, controller, folder))
        if self._open_gate:
            self.mailbox.gate.set()
        waiting = (
            ""
            if self.mailbox.gate.is_set()
            else " (recording starts once the autopilot is armed in offboard)"
        )
        self._notify(f"flight {number} started: {sc.name}, {controller}{waiting}")

    def _recorder_factory(
        self, number: int, sc: Scenario, controller: str, folder: Path
    ) -> Callable[[Measurement], FlightRecorder]:
        def make(first: Measurement) -> FlightRecorder:  # the loop's thread, at the flight's t = 0
            started_at = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
            meta = flight_metadata(
                dataclasses.replace(sc, gains=self.loop.loop_state.gains), controller, self.source, started_at
            )
            meta.update(q0=list(first.q), session_flight=number, **self._extra)
            meta["live"] = {"settings": self.settings.describe()}
            with self._lock:
                self._start_q = (first.q[0], first.q[1], first.q[2])
                self._flight_number = number
            return FlightRecorder(with_truth=False, journal=folder, metadata=meta)

        self._folders[number] = (folder, controller, f"#{number} {sc.name} {controller}")
        return make

    def stop_flight(self) -> None:
        with self._lock:
            flying = self._flying and not self._ending
        if not flying:
            self._notify("refused: no flight in the air to stop")
            return
        self._end("operator stop")

    def _end(self, why: str) -> Future[FlightRecorder | None]:
        with self._lock:
            self._ending = True
            number = self._flight_count
        fut = self.loop.end_flight()
        fut.add_done_callback(lambda f: self._ended(number, why, f.result()))
        return fut

    def _ended(self, number: int, why: str, rec: FlightRecorder | None) -> None:
        """The loop's thread: the record is handed back; save it on the writer thread."""
        with self._lock:
            self._flying = self._ending = False
            self._ever_flown = True
        self._legs.finish()
        if rec is None or len(rec) == 0:
            if rec is not None:
                rec.abort()
            self._notify(f"flight {number} ended before its first measurement: nothing recorded")
            return
        folder, controller, label = self._folders[number]
        meta = dict(rec.metadata)
        meta["live"] = {"settings": self.settings.describe(), "counters": self.loop.snapshot_counters()}
        meta["ended"] = why
        meta["t_end"] = rec.t_last
        with self._lock:
            self._saving += 1
        self._notify(f"flight {number} {why} at t = {rec.t_last:.2f} s; saving")
        self._writer.submit(
            self._save, number, folder, controller, label, FlightResult(recorder=rec, metadata=meta)
        )

    def _save(self, number: int, folder: Path, controller: str, label: str, result: FlightResult) -> None:
        summary = write_summary(self._write_flight, number, folder, controller, label, result)
        metrics = summary.metrics
        with self._lock:
            self._saving -= 1
            if metrics is not None:
                self._previous, self._last = self._last, summary
        self._notify(
            f"flight {number} saved to {folder}"
            if metrics is not None
            else f"flight {number}: {summary.note}"
        )

    def reset(self) -> None:
        """End a flight being recorded (saved); the vehicle stays where it is (it is real)."""
        with self._lock:
            flying = self._flying and not self._ending
        if flying:
            self._end("operator reset")
        else:
            self._notify("a live vehicle cannot be put back at the start: it stays where it is")

    def kick(self) -> None:
        self._notify("refused: this vehicle cannot be kicked (not a simulation)")

    def set_gains(self, changes: Mapping[str, float], source: str = "dashboard") -> None:
        try:
            for name, value in changes.items():
                check_value(Gains, name, value)
            self._check_barrier(changes)
        except ParameterError as exc:
            self._notify(f"refused: {exc}")
            return
        self.loop.set_gains(dict(changes), source)
        if source != "dashboard":
            self._notify(f"gains: {source}")

    def _check_barrier(self, changes: Mapping[str, float]) -> None:
        """Refuse an overshoot bound the vehicle is already outside of (eq 17 while flying)."""
        latest = self.loop.latest
        if latest is not None and math.isfinite(latest.mocap_age):
            check_barrier(with_values(latest.gains, dict(changes)), latest.meas.q, latest.target)

    def _replace_gains(self, new: Gains, what: str) -> None:
        latest = self.loop.latest
        old = latest.gains if latest is not None else self._scenario.gains
        diff = {k: v for k, v in as_dict(new).items() if v != as_dict(old)[k]}
        if diff:
            self.set_gains(diff, what)

    def revert_gains(self) -> None:
        with self._lock:
            start = self._start_gains
        self._replace_gains(start, "revert to last good")

    def default_gains(self) -> None:
        self._replace_gains(Gains(), "paper defaults")

    def set_plant(self, changes: Mapping[str, float]) -> None:
        self._notify("refused: the plant can only be changed in simulation")

    def set_speed(self, speed: str) -> None:
        if speed != "real time":
            self._notify("refused: a live vehicle flies in real time")

    def kill(self) -> None:
        """Operator kill: zero thrust, latched (and a forced disarm through MAVLink)."""
        if self.autopilot is not None:
            self.autopilot.kill()
        else:
            self.loop.kill()
        self._notify("KILL: zero thrust (Confirm to resume)")

    def confirm(self) -> None:
        """Leave kill, land, or a failsafe under ``resume = "confirm"``, once the conditions are clear."""
        self.loop.confirm()

    def land(self) -> None:
        """Operator land: a closed-loop descent from where the vehicle is (``core.loop``), latched."""
        self.loop.land()
        self._notify("LAND: descending under position control (Confirm to resume)")

    def load_mission(self, mission: Mission) -> None:
        """Fly ``mission`` from the next Start (the vehicle starts where it is)."""
        with self._lock:
            sc = self._scenario
        try:
            sc = dataclasses.replace(sc, mission=mission, name=mission.name)
            check_mission(sc, self.settings, guard=True)
        except ParameterError as exc:
            self._notify(f"refused: {exc}")
            return
        self.prepare(sc, self._controller)

    def inject_fault(self, kind: str, value: float) -> None:
        self._notify("refused: faults are injected into the simulated plant only")

    def arm(self) -> None:
        if self.autopilot is None:
            self._notify("refused: no autopilot link (start with --mavlink URL)")
            return
        self.autopilot.arm()
        self._notify("arming: switching to offboard, then arming")

    def disarm(self) -> None:
        if self.autopilot is None:
            self._notify("refused: no autopilot link (start with --mavlink URL)")
            return
        self.autopilot.disarm()
        self._notify("disarm requested")

    # -------------------------------------------------------------------------------------- views

    def drain_samples(self) -> list[Sample]:
        return self._samples.drain()

    def snapshot(self) -> Snapshot:
        """The dashboard's view (``app.station.live_view.live_snapshot``); any thread."""
        tick = self.loop.latest
        # The loop thread's figures and the autopilot's status are read outside the lock the loop takes.
        tick_ms = self._stats.percentiles_ms()
        autopilot = self.autopilot.status() if self.autopilot is not None else None
        with self._lock:
            facts = LiveFacts(
                scenario=self._scenario, controller=self._controller, flying=self._flying,
                flight_number=self._flight_number, flight_count=self._flight_count,
                ever_flown=self._ever_flown, start_q=self._start_q, start_gains=self._start_gains,
                last=self._last, previous=self._previous, saving=self._saving, message=self._message,
                message_seq=self._message_seq, plant=self.loop.scenario.plant, source=self.source,
                tick_ms=tick_ms, rate_hz=self._rate, recorded=self._recorded, gains_seq=self._gains_seq,
                t_shown=self._t_shown, autopilot=autopilot,
            )  # fmt: skip
        tracked = tick is not None and math.isfinite(tick.mocap_age)
        preview = mocap_preview(self.mailbox.latest)
        snap = live_snapshot(tick, facts, None if tracked else preview)
        sc = facts.scenario
        ground_z = sc.ground_z if sc.ground_z is not None else self.settings.supervision.ground_z
        fields = mission_fields(self.loop.loop_state, sc, ground_z, self._legs, self._t_shown)
        if preview is not None and all(map(math.isfinite, preview[1])):  # the payload where mocap sees it
            fields["payload"] = tuple(float(v) for v in preview[1])
        return dataclasses.replace(snap, **fields, **self.gain_fields())

    def _last_folder(self) -> Path | None:
        with self._lock:
            return self._last.folder if self._last is not None else None
