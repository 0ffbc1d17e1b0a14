"""The station: the one supervised loop driver, whatever the vehicle port (simulated plant, zenoh, MAVLink).

Inputs: the ``Mailbox`` (transport sinks; ``kill()``, ``confirm()``, ``land()``, ``set_gains()``, ...) and
the clock. Outputs: ``publish_cmd`` / ``publish_state``, the ``FlightRecorder``, ``on_tick``, ``latest``.
Driven by ``run()`` (real time: a tick per accepted mocap sample, a watchdog tick at least every
``watchdog_s`` and when a failsafe threshold falls due, so ``cmd`` never stops) or tick by tick in simulated
time (``offer_sample`` / ``offer_truth`` then ``step``, ``app.station.sim_port``). One thread at a time owns
the loop state. Each tick is the pure ``core.loop.loop_step``, or, when it tracks with nothing for the
failsafes to decide, its compiled equal (``app.station.steady``: the command sent before any value is built);
bad messages are dropped, counted, logged (rate-limited) and recorded; so is every mode transition. Times:
``now`` the receiver's monotonic clock (s); loop ``t`` from ``run()``; flight ``t`` from the first sample.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from app.recording.recorder import FlightRecorder
from app.station.feed import DropCounter, Feed, MocapFeed, Offer, TruthFeed, offer_events
from app.station.gain_desk import GAIN_REQUESTS, GainDesk
from app.station.mailbox import Item, Mailbox
from app.station.operator_legs import accept_legs, from_the_floor
from app.station.requests import StationRequests
from app.station.settings import LiveSettings
from app.station.steady import SteadyTicks
from app.station.ticks import (
    COUNTERS,
    NoMocapError,
    RecorderFactory,
    StationTick,
    cable_length_line,
    command_of,
    counter_snapshot,
    first_sample_lines,
    flight_end,
    mission_events,
    next_deadline,
    state_message,
    station_tick,
    warm_kernels,
)
from core.controllers.base import Measurement
from core.engine import controller_for
from core.estimation import MocapSample
from core.loop import LoopState, initial_loop_state, loop_step
from core.mission import Leg
from core.params import ParameterError
from core.phases import NAN3
from core.safety import Transition, failsafe_details
from core.scenarios import Scenario
from transports.codec import (
    DecodeError,
    decode_gains_set,
    decode_operator,
    encode_cmd,
    encode_gains,
    encode_state,
)

log = logging.getLogger("swingfree.live")

Vec3 = tuple[float, float, float]


class Station(StationRequests, GainDesk):
    """The supervised control loop of one vehicle (see the module docstring).

    A recorded flight starts at the first accepted mocap sample if ``make_recorder`` is given (``fly``), or
    when ``begin_flight()`` asks for one (a dashboard): the factory is called with the measured start state
    at the flight's ``t = 0`` and returns its ``FlightRecorder``; ``end_flight()`` hands it back. The loop
    itself (and the commands) runs from ``run()`` to its end whether or not a flight is recorded.
    ``on_tick`` is called in the loop's thread after every tick; keep it short (decimate inside it).
    ``latest`` is the last ``StationTick`` (an immutable value, safe to read from any thread).
    ``autopilot_ok`` (optional) is asked at every tick whether the autopilot link is up (the MAVLink link's
    ``link_ok``); a lost link is a failsafe input (``core.safety``: hold, then land).
    ``supervised=False`` (only the simulated plant under ``scenario.limits=paper``): the law alone, without
    limits, modes or failsafes, ticked one control period at a time, as ``app.sim.headless.fly_sim`` flies it.
    ``steady_kernel=False``: every tick by ``loop_step`` (``tests/test_steady_tick.py`` compares the two).
    """

    def __init__(
        self,
        sc: Scenario,
        controller_name: str,
        settings: LiveSettings,
        *,
        mailbox: Mailbox,
        publish_cmd: Callable[[bytes], None] | None,
        publish_state: Callable[[bytes], None] | None = None,
        make_recorder: RecorderFactory | None = None,
        on_tick: Callable[[StationTick], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        autopilot_ok: Callable[[], bool] | None = None,
        feed: Feed | None = None,
        truth: Callable[[], tuple[Measurement, float]] | None = None,
        cable: Callable[[Vec3], tuple[float, bool]] | None = None,
        supervised: bool = True,
        steady_kernel: bool = True,
    ) -> None:
        self.scenario = sc
        self.supervised = supervised
        self._autopilot_ok = autopilot_ok
        self.controller_name = controller_name
        self.settings = settings
        self.mailbox = mailbox
        self.recorder: FlightRecorder | None = None
        self.on_tick = on_tick
        self._make_recorder = make_recorder
        self._publish_cmd = publish_cmd
        self._publish_state = publish_state
        self._clock = clock
        self._controller = controller_for(sc, controller_name)
        config = self.settings.loop_config(sc) if supervised else None
        self._loop: LoopState = initial_loop_state(self._controller, sc.gains, sc.target, config=config)
        warm_kernels(self._controller, self._loop)
        self.feed: Feed = feed if feed is not None else MocapFeed(sc.plant.l, settings)
        self._truth = truth
        self._cable = cable  # the simulated plant's (tension N, slack) under a force, for the record
        self._origin = clock()
        self._flight_t0: float | None = None  # loop time of t = 0 of the flight being recorded
        self._last_tick = self._last_state = -math.inf
        self._cmd_seq = 0
        self._kill = self._confirm = self._land = self._takeoff = self._setdown = False
        self._legs: tuple[Leg, ...] | None = None
        self._swing_exempt = False
        #: Flight time (s) at which the flight's end began (``[live] on_end``: its landing then); None before.
        self.ended_at: float | None = None
        self._drops = DropCounter()
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self._pending_seq: int | None = None
        self._stepping = False
        self._owner = threading.Lock()  # held by the one thread that runs a tick (see ``take_mocap``)
        self._running = False
        self.first_sample: Measurement | None = None
        self.latest: StationTick | None = None
        self.gains_payload: bytes = encode_gains(sc.gains)
        self.steady = SteadyTicks(steady_kernel and supervised)  # off only to compare it with loop_step
        self._init_gain_desk()

    @property
    def mission_done(self) -> bool:
        """The mission has ended (landed on the floor, or its last leg held without a set-down)."""
        phases = self._loop.phases
        return phases is not None and phases.done

    @property
    def loop_state(self) -> LoopState:
        """The loop state after the last tick (immutable)."""
        return self._loop

    def snapshot_counters(self) -> dict[str, Any]:
        """The counters, with the drops by reason and the mocap payloads the full mailbox dropped."""
        return counter_snapshot(self.counters, self._drops.counts, self.mailbox.dropped)

    def run(
        self,
        stop: threading.Event | None = None,
        duration: float | None = None,
        wait_for_mocap: float | None = None,
    ) -> None:
        """Run until ``stop`` is set, ``duration`` s of flight time have passed, or (``NoMocapError``) no
        valid mocap arrived within ``wait_for_mocap`` s."""
        with self._owner:
            self._origin = self._clock()
            self._tick(self._clock(), None)
            self._running = True
        try:
            self._run(stop, duration, wait_for_mocap)
        finally:
            with self._owner:
                self._running = False

    def take_mocap(self, arrival: float, payload: bytes) -> None:
        """Mocap sink that ticks in the caller's thread (the zenoh callback), for the least latency.

        The rule: exactly one thread at a time owns the loop state, by holding ``_owner`` for the whole of
        a sample's tick (this thread) or of a mailbox item and watchdog tick (``run``'s thread). Before
        ``run`` has started the sample goes through the mailbox instead."""
        with self._owner:
            if self._running:
                self._on_mocap(arrival, payload, self._clock())
                return
        self.mailbox.put_mocap(arrival, payload)

    def _run(
        self, stop: threading.Event | None, duration: float | None, wait_for_mocap: float | None
    ) -> None:
        watchdog = self.settings.watchdog_s
        while stop is None or not stop.is_set():
            now = self._clock()
            if self.first_sample is None:
                if wait_for_mocap is not None and now - self._origin > wait_for_mocap:
                    raise NoMocapError(f"no valid mocap arrived within {wait_for_mocap:g} s")
            elif self._flight_t0 is not None:  # the flight's end: [live] on_end, a mission's landing
                with self._owner:
                    t_loop, on_end = now - self._origin, self.settings.on_end
                    t, loop = t_loop - self._flight_t0, self._loop
                    over, self.ended_at, act = flight_end(t, t_loop, duration, loop, on_end, self.ended_at)
                    if act is not None:  # the station sets down and lands the vehicle itself
                        self._operator(act, "station: flight over", now)
                if over:
                    return
            with self._owner:
                deadline = self._deadline()
            item = self.mailbox.get(deadline - now)
            with self._owner:
                now = self._clock()
                if item is not None:
                    self._handle(item, now)
                if now - self._last_tick >= watchdog - 1e-4 or now >= self._deadline():
                    self.counters["watchdog_ticks"] += 1
                    self._tick(now, None)

    def _deadline(self) -> float:
        """Receiver time of the next watchdog tick: the watchdog period or a failsafe threshold due sooner."""
        return next_deadline(
            self._last_tick, self._origin, self.settings, self.feed.thresholds(), self._loop.safety
        )

    def _handle(self, item: Item, now: float) -> None:
        kind, arrival, payload = item
        if kind == "mocap":
            self._on_mocap(arrival, payload, now)
        elif kind == "gains":
            try:
                changes = decode_gains_set(payload)
            except DecodeError as exc:
                self._reject_gains(str(exc))
                return
            self._apply_gains(changes, "zenoh")
        elif kind == "operator":
            try:
                action = decode_operator(payload)
            except DecodeError as exc:
                self.counters["operator_rejected"] += 1
                log.warning("operator message dropped: %s", exc)
                return
            self._operator(action, "zenoh", now)
        else:
            request, value = payload
            if request in ("kill", "confirm", "land", "takeoff", "setdown"):
                self._operator(request, "local", now)
            elif request == "legs":
                self._operator_legs(value, now)
            elif request in GAIN_REQUESTS:
                self._gain_request(request, value)
            elif request == "begin":
                if self.recorder is not None:
                    log.warning("begin_flight ignored: a flight is being recorded (end_flight first)")
                else:
                    self._make_recorder = value
                    if self.feed.tracking:
                        self._start_flight(now)
            elif request == "end":
                rec, self.recorder, self._make_recorder, self._flight_t0 = self.recorder, None, None, None
                value.set_result(rec)
            elif request == "configure":
                self._configure(*value)
            elif request == "target":
                self._loop = dataclasses.replace(self._loop, target=value)
                log.info("target moved to (%.3f, %.3f, %.3f) m", *value)
                self._event("target", {"target": list(value)})

    def _configure(self, sc: Scenario, controller_name: str, done: Future[str | None]) -> None:
        if self.recorder is not None or self._make_recorder is not None:
            done.set_result("a flight is being recorded: end it first")
            return
        try:
            controller = controller_for(sc, controller_name)
            config = self.settings.loop_config(sc) if self.supervised else None
        except ParameterError as exc:
            done.set_result(str(exc))
            return
        self.scenario, self.controller_name, self._controller = sc, controller_name, controller
        self._loop = initial_loop_state(controller, sc.gains, sc.target, config=config)
        self.feed.cable_length = sc.plant.l
        self.gains_payload = encode_gains(sc.gains)
        log.info("flying %s with the %s controller from the next mocap sample", sc.name, controller_name)
        done.set_result(None)

    def _operator(self, action: str, source: str, now: float) -> None:
        log.warning("operator %s (%s)", action, source)
        self._event("operator", {"action": action, "source": source})
        if action == "kill":
            self._kill = True
        elif action == "land":
            self._land = True
        elif action == "legs":
            pass  # set by _operator_legs
        elif action in ("takeoff", "setdown"):
            self._takeoff, self._setdown = (
                self._takeoff or action == "takeoff",
                self._setdown or action == "setdown",
            )
        else:
            self._confirm = True
        if not self._stepping:
            self._tick(now, None)

    def _operator_legs(self, legs: tuple[Leg, ...], now: float) -> None:
        """The operator's legs, checked (``app.station.operator_legs``), flown from the next tick."""
        self._loop, why = accept_legs(legs, self._loop, self.scenario, self.settings.loop_config)
        if why is not None:
            log.warning("operator legs refused: %s", why)
            self._event("legs_refused", {"reason": why})
            return
        self._legs = legs
        self._operator("legs", "local", now)

    def offer_sample(self, arrival: float, sample: MocapSample, now: float) -> None:
        """Simulated-time drive (``app.station.sim_port``): take one decoded mocap sample that arrived at
        ``arrival`` (s), without a tick of its own (the port ticks with ``step``). Loop thread only."""
        self._on_mocap(arrival, sample, now, tick=False)

    def step(self, now: float) -> None:
        """Simulated-time drive: handle what waits in the mailbox, then run one tick at ``now`` (s)."""
        self._stepping = True  # operator actions wait for this step's tick instead of ticking at once
        try:
            while (item := self.mailbox.get(0.0)) is not None:
                self._handle(item, now)
        finally:
            self._stepping = False
        self._tick(now, self._pending_seq)
        self._pending_seq = None

    def _on_mocap(self, arrival: float, payload: bytes | MocapSample, now: float, tick: bool = True) -> None:
        self.counters["mocap_received"] += 1
        feed = self.feed
        if isinstance(payload, MocapSample) and isinstance(feed, MocapFeed):
            offer = feed.offer_sample(arrival, payload)
        else:
            offer = feed.offer(arrival, payload) if isinstance(payload, bytes) else Offer("source")
        for kind, details, line in offer_events(offer, self.counters, self._drops, now):
            log.warning(line)
            self._event(kind, details)
        if offer.reason is not None:
            return
        if offer.cable_changed:
            self._cable_warning()
        self._accepted(arrival)
        if tick:
            self._tick(now, offer.seq)
        else:
            self._pending_seq = offer.seq

    def offer_truth(self, now: float, meas: Measurement, payload: Vec3 = NAN3) -> None:
        """Simulated-time drive without mocap faults: the plant's true state at ``now`` (s) is the
        measurement, ``payload`` (m, world) the payload's true position (the feed is a ``TruthFeed``).
        Loop thread only."""
        feed = self.feed
        if not isinstance(feed, TruthFeed):
            raise TypeError("offer_truth needs a station built with a TruthFeed")
        feed.set(now, meas, payload)
        self._accepted(now)

    def _accepted(self, arrival: float) -> None:
        """After a sample with the quadrotor was taken: note the first one, start a pending record."""
        if self.first_sample is None and self.feed.tracking:
            self._first_sample(arrival)
        if self._make_recorder is not None and self.recorder is None and self.feed.tracking:
            self._start_flight(arrival)

    def _cable_warning(self) -> None:
        l_conf, est = self.scenario.plant.l, self.feed.estimate
        tolerance = self.settings.supervision.estimator.length_tolerance
        log.warning(cable_length_line(est.length, est.length_ok, l_conf, tolerance))
        self._event("cable_length", {"measured": est.length, "configured": l_conf, "ok": est.length_ok})

    def _start_flight(self, now: float) -> None:
        meas = self.feed.measurement(now)
        if meas is None or self._make_recorder is None:
            return
        self._flight_t0 = now - self._origin
        self.recorder = self._make_recorder(meas)
        self._make_recorder = None
        self._event("start", {"q0": list(meas.q), "target": list(self._loop.target)})
        est = self.feed.estimate
        if not est.length_ok:  # flagged before the flight began: put it in this flight's record too
            self._event(
                "cable_length", {"measured": est.length, "configured": self.scenario.plant.l, "ok": False}
            )

    def _first_sample(self, arrival: float) -> None:
        meas = self.feed.measurement(arrival)
        if meas is None:
            return
        self.first_sample = meas
        self._loop, lines = from_the_floor(self._loop, self.scenario, meas, self.settings)
        for level, line in lines or first_sample_lines(
            meas, self._loop.target, self._loop.gains, self.scenario
        ):
            log.log(level, line)

    def _tick(self, now: float, mocap_seq: int | None) -> None:
        t_start = time.perf_counter()
        t_loop = now - self._origin
        link_ok = self._autopilot_ok() if self._autopilot_ok is not None else True
        if self.supervised:
            dt = now - self._last_tick if math.isfinite(self._last_tick) else 0.0
            dt = min(max(dt, 0.0), 0.1)
        else:  # the paper's model in simulated time: every tick, the first too, is one control period
            dt = 1.0 / self.scenario.control_rate
        done = None
        actions = self._kill or self._confirm or self._land or self._takeoff or self._setdown or self._legs
        if self._loop is self.steady.loop and link_ok and not actions:
            seqs, publish = (mocap_seq, self._cmd_seq), self._publish_cmd
            done = self.steady.tick(self.feed, self._controller, self._loop, (now, t_loop, dt), seqs, publish)
        if done is None:
            inp = self.feed.loop_input(now, t_loop, self._kill, self._confirm, link_ok)
            if self._land or self._takeoff or self._setdown or self._legs:
                inp = dataclasses.replace(
                    inp, land=self._land, takeoff=self._takeoff, setdown=self._setdown, legs=self._legs
                )
            self._kill = self._confirm = self._land = self._takeoff = self._setdown = False
            self._legs = None
            mode_before = self._loop.mode
            out, self._loop = loop_step(self._controller, self._loop, inp, dt)
            if out.phase_reason or out.swing_exempt != self._swing_exempt:
                for kind, details in mission_events(mode_before, out, self._swing_exempt):
                    log.info("%s: %s", kind.replace("_", " "), details["reason"])
                    self._event(kind, details)
                self._swing_exempt = out.swing_exempt
            cmd = command_of(out, t_loop, self._cmd_seq, mocap_seq)
            if self._publish_cmd is not None:  # None: the port takes the command from ``latest``
                self._publish_cmd(encode_cmd(cmd))
        else:
            inp, out, self._loop, cmd = done
        self._last_tick = now
        self._cmd_seq += 1
        self.counters["cmd_sent"] += 1
        t_flight = t_loop - self._flight_t0 if self._flight_t0 is not None else -math.inf
        rec = self.recorder
        if rec is not None:
            truth, true_m_p = self._truth() if self._truth is not None else (None, math.nan)
            cable = self._cable(out.force) if self._cable is not None else (math.nan, False)
            loop = self._loop
            rec.append(
                t_flight,
                inp.meas,
                loop.target,
                out.control,
                out.mode,
                loop.gains,
                truth,
                true_m_p,
                cable,
                out.leg,
            )
        if out.sanitized:
            self.counters["sanitized"] += 1
            log.error("the controller's force was not finite; the hold force was sent instead")
        if out.transition is not None:
            self._transition(out.transition, inp.mocap_age)
        compute_s = time.perf_counter() - t_start
        tick = station_tick(t_flight, inp, out, cmd, self._loop, self.feed.cable, rec is not None, compute_s)
        self.latest = tick
        if self._gain_watch is not None or out.leg != self._history_leg:
            self._watch_gains(tick, t_loop)
        if self._publish_state is not None and now - self._last_state >= self.settings.state_period_s:
            self._last_state = now
            self._publish_state(encode_state(self.state_message(tick)))
        if self.on_tick is not None:
            self.on_tick(tick)
        self.steady.note(self._controller, self._loop)

    def state_message(self, tick: StationTick) -> dict[str, Any]:
        """The ``state`` message of ``tick`` (docs/interfaces.md section 4; non-finite numbers become null)."""
        msg = state_message(tick, self.controller_name, self.snapshot_counters())
        decision = self.gain_decision
        msg["gain_decision"] = None if decision is None else decision.message()
        return msg

    def _transition(self, tr: Transition, mocap_age: float) -> None:
        calm = tr.to_mode in ("track", "degraded") and tr.from_mode != "kill"
        level = logging.INFO if calm else logging.WARNING
        log.log(level, "mode %s -> %s: %s", tr.from_mode, tr.to_mode, tr.reason)
        self._event("failsafe", failsafe_details(tr, mocap_age), t_loop=tr.t)

    def _event(self, kind: str, details: dict[str, Any], t_loop: float | None = None) -> None:
        if self.recorder is None or self._flight_t0 is None:
            return
        t = (t_loop if t_loop is not None else self._clock() - self._origin) - self._flight_t0
        self.recorder.event(max(t, 0.0), kind, details)
