"""Live mode: the control loop driven by mocap arriving over zenoh, guarded by a watchdog.

``LiveLoop`` is the driver, independent of where it runs (``fly --mocap zenoh`` in the main thread, the
dashboard's ``serve --mocap zenoh`` in a thread of its own). Its only inputs are its ``Mailbox``, fed by the
zenoh handlers (or by in-process callers: ``kill()``, ``confirm()``, ``set_gains()``, ``set_target()``), and
its clock; its outputs are the ``publish_cmd`` / ``publish_state`` callables, the ``FlightRecorder``, the
``on_tick`` callback and the ``latest`` tick. Only the loop's thread writes loop state.

Tick order: every accepted mocap sample is decoded, gated, folded into the estimator and answered at once by
one ``cmd`` carrying its ``seq``; when nothing arrives a watchdog tick runs at least every ``watchdog_s``
(and exactly when a failsafe threshold falls due), so ``cmd`` never stops. Each tick is the pure
``core.loop.loop_step`` shared with the simulator. Bad messages are dropped, counted, logged (rate-limited)
and recorded as events; every mode transition is logged and recorded.

Times: ``now`` is the receiver's monotonic clock (s); loop time ``t`` counts from ``run()``; flight time
(the log's ``t``) counts from the first accepted mocap sample.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import queue
import sys
import threading
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Literal

from app.errors import ConfigError
from app.flight import FlightResult, flight_metadata, make_controller
from app.recording.recorder import FlightRecorder
from core.controllers.base import Estimates, Measurement
from core.estimation import (
    EstimatorConfig,
    EstimatorState,
    GateConfig,
    GateState,
    estimator_update,
    gate_sample,
    measurement,
)
from core.loop import LoopConfig, LoopInput, LoopOutput, LoopState, initial_loop_state, loop_step
from core.params import Gains, ParameterError, as_dict, with_values
from core.safety import SafetyConfig, Transition
from core.scenarios import Scenario
from transports.codec import (
    Command,
    DecodeError,
    decode_gains_set,
    decode_mocap,
    decode_operator,
    encode_cmd,
    encode_gains,
    encode_state,
)

log = logging.getLogger("swingfree.live")

Vec3 = tuple[float, float, float]
ZERO_MEAS = Measurement(q=(0.0, 0.0, 0.0, 0.0, 0.0), dq=(0.0, 0.0, 0.0, 0.0, 0.0))


class NoMocapError(ConnectionError):
    """No valid mocap arrived in time (a user's problem: wrong endpoint, vehicle name or bridge down)."""


# ------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True, slots=True)
class LiveSettings:
    """Live-mode settings: the ``[live]`` table of the config file (keys as the field names, except the
    degree-valued ``swing_limit_deg``, ``max_tilt_deg``, ``yaw_deg`` and the ``state_rate_hz``).

    ``watchdog_s``: longest time between two commands (s); ``state_period_s``: shortest time between two
    ``state`` messages (s); ``wait_for_mocap_s``: how long ``fly`` waits for the first sample (s);
    ``realtime_priority``: 1-99 runs ``fly`` under the Linux real-time scheduler (``SCHED_FIFO``) at that
    priority, so a busy machine cannot delay a command by tens of ms (0, the default: the normal scheduler).
    """

    watchdog_s: float = 0.04
    state_period_s: float = 0.02
    wait_for_mocap_s: float = 10.0
    realtime_priority: int = 0
    hover_thrust: float = 0.5
    max_tilt_rad: float = math.radians(35.0)
    land_fraction: float = 0.9
    yaw: float = 0.0
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    gate: GateConfig = field(default_factory=GateConfig)

    @staticmethod
    def from_table(table: Mapping[str, Any]) -> LiveSettings:
        """Settings from a ``[live]`` config table; ``ConfigError`` (one line) on an unknown key or bad value."""
        if not isinstance(table, Mapping):
            raise ConfigError("[live] in the config file must be a table")
        top: dict[str, Any] = {}
        safety: dict[str, Any] = {}
        est: dict[str, Any] = {}
        gate: dict[str, Any] = {}
        for key, value in table.items():
            if key in _POSITIVE_TOP:
                top[key] = _positive(key, value)
            elif key == "hover_thrust":
                v = _positive(key, value)
                if v >= 1.0:
                    raise ConfigError("[live] hover_thrust must lie in (0, 1)")
                top[key] = v
            elif key == "land_fraction":
                v = _positive(key, value)
                if v >= 1.0:
                    raise ConfigError(
                        "[live] land_fraction must lie in (0, 1): the land thrust is below hover"
                    )
                top[key] = v
            elif key == "max_tilt_deg":
                v = _positive(key, value)
                if v >= 80.0:
                    raise ConfigError("[live] max_tilt_deg must be below 80")
                top["max_tilt_rad"] = math.radians(v)
            elif key == "realtime_priority":
                if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 99:
                    raise ConfigError("[live] realtime_priority must be an integer in [0, 99]")
                top[key] = value
            elif key == "yaw_deg":
                top["yaw"] = math.radians(_finite(key, value))
            elif key == "state_rate_hz":
                top["state_period_s"] = 1.0 / _positive(key, value)
            elif key in _SAFETY_SECONDS:
                safety[key] = _positive(key, value)
            elif key == "swing_limit_deg":
                v = _positive(key, value)
                if v >= 89.0:
                    raise ConfigError("[live] swing_limit_deg must be below 89")
                safety["swing_limit_rad"] = math.radians(v)
                safety["swing_clear_rad"] = math.radians(max(v - 5.0, 0.5 * v))
            elif key in ("geofence_min", "geofence_max"):
                safety[key] = _vec3(key, value)
            elif key == "resume":
                if value not in ("auto", "confirm"):
                    raise ConfigError("[live] resume must be 'auto' or 'confirm'")
                safety[key] = value
            elif key in ("mocap_noise_m", "pos_accel_psd", "swing_accel_psd"):
                est["pos_noise_m" if key == "mocap_noise_m" else key] = _positive(key, value)
            elif key == "max_jump_m":
                gate[key] = _positive(key, value)
            else:
                raise ConfigError(f"unknown key {key!r} in [live] (known: {', '.join(_LIVE_KEYS)})")
        s = SafetyConfig(**safety)
        if s.stale_land_s <= s.stale_hold_s:
            raise ConfigError("[live] stale_land_s must exceed stale_hold_s")
        if any(lo >= hi for lo, hi in zip(s.geofence_min, s.geofence_max, strict=True)):
            raise ConfigError("[live] geofence_min must lie below geofence_max on every axis")
        return LiveSettings(safety=s, estimator=EstimatorConfig(**est), gate=GateConfig(**gate), **top)

    def loop_config(self, sc: Scenario) -> LoopConfig:
        """The supervision of ``core.loop`` for scenario ``sc`` (its plant is what the controller knows)."""
        p = sc.plant
        return LoopConfig.for_plant(
            p.m_q,
            p.m_p,
            p.g,
            safety=self.safety,
            hover_thrust=self.hover_thrust,
            max_tilt_rad=self.max_tilt_rad,
            land_fraction=self.land_fraction,
            yaw=self.yaw,
            m_p_max=max(5.0 * p.m_p, 0.5),
        )

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly description for the flight metadata."""
        return _plain(dataclasses.asdict(self))


_POSITIVE_TOP = ("watchdog_s", "state_period_s", "wait_for_mocap_s")
_SAFETY_SECONDS = (
    "stale_hold_s",
    "stale_land_s",
    "payload_stale_s",
    "violation_land_s",
    "resume_after_s",
    "link_land_s",
)
_LIVE_KEYS = (
    *_POSITIVE_TOP,
    "state_rate_hz",
    "realtime_priority",
    "hover_thrust",
    "max_tilt_deg",
    "land_fraction",
    "yaw_deg",
    *_SAFETY_SECONDS,
    "swing_limit_deg",
    "geofence_min",
    "geofence_max",
    "resume",
    "mocap_noise_m",
    "pos_accel_psd",
    "swing_accel_psd",
    "max_jump_m",
)


def _finite(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"[live] {key} must be a finite number, got {value!r}")
    return float(value)


def _positive(key: str, value: object) -> float:
    v = _finite(key, value)
    if v <= 0.0:
        raise ConfigError(f"[live] {key} must be positive, got {v:g}")
    return v


def _vec3(key: str, value: object) -> Vec3:
    if not isinstance(value, list) or len(value) != 3:
        raise ConfigError(f"[live] {key} must be a list of 3 numbers (m)")
    x, y, z = (_finite(key, v) for v in value)
    return (x, y, z)


def _plain(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


# -------------------------------------------------------------------------------------------- mailbox

MailKind = Literal["mocap", "gains", "operator", "local"]


class Mailbox:
    """What other threads hand to the loop: raw payloads with their arrival time, or local requests.

    Thread-safe; the ``put_*`` methods are the zenoh sinks. Nothing is decoded before the loop takes it.
    """

    def __init__(self) -> None:
        self._q: queue.SimpleQueue[tuple[MailKind, float, Any]] = queue.SimpleQueue()

    def put_mocap(self, arrival: float, payload: bytes) -> None:
        self._q.put(("mocap", arrival, payload))

    def put_gains(self, arrival: float, payload: bytes) -> None:
        self._q.put(("gains", arrival, payload))

    def put_operator(self, arrival: float, payload: bytes) -> None:
        self._q.put(("operator", arrival, payload))

    def put_local(self, request: tuple[str, Any]) -> None:
        self._q.put(("local", 0.0, request))

    def get(self, timeout: float) -> tuple[MailKind, float, Any] | None:
        try:
            if timeout <= 0.0:
                return self._q.get_nowait()
            return self._q.get(timeout=timeout)
        except queue.Empty:
            return None


class GatedMailbox(Mailbox):
    """The loop's mailbox with a gate on mocap and a tap on the latest raw sample.

    ``put_mocap`` is called from receiver threads: it keeps the latest raw payload (for a forwarder, or a
    dashboard that shows the vehicle before take-off) and passes the payload on to the loop only while
    ``gate`` is set. Closed, the loop sees no mocap and stays ``idle`` (zero thrust): the MAVLink bridge
    opens it once the autopilot is armed in offboard, the dashboard when the operator presses Start.
    """

    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()
        self.fresh = threading.Event()
        self.latest: tuple[float, bytes] | None = None

    def put_mocap(self, arrival: float, payload: bytes) -> None:
        self.latest = (arrival, payload)
        self.fresh.set()
        if self.gate.is_set():
            super().put_mocap(arrival, payload)


# ---------------------------------------------------------------------------------------------- ticks


@dataclass(frozen=True, slots=True)
class LiveTick:
    """One tick as the outside sees it (the dashboard draws these; ``fly`` records them).

    ``t``: flight time (s, from the start of the recorded flight; ``-inf`` when none is recorded);
    ``meas``: the estimate the controller used (m, rad; world frame); ``output``: the loop's output (force
    in N, attitude, thrust, mode, transition); ``cmd``: the message sent; ``gains`` and ``target`` (m) in
    force; ``estimates``: the controller's adaptive estimates; ``mocap_age``: s since the last sample with
    the quadrotor tracked; ``recorded``: the tick went into a flight record; ``compute_s``: wall time the
    tick took up to this point (estimate, law, command sent, record), s.
    """

    t: float
    meas: Measurement
    output: LoopOutput
    cmd: Command
    gains: Gains
    target: Vec3
    estimates: Estimates
    mocap_age: float
    cable_length: float
    cable_length_ok: bool
    recorded: bool
    compute_s: float = 0.0


class _RateLimitedCounter:
    """Counts drops by reason; the first of each reason is reported at once, the rest at most once a second."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}
        self._pending: dict[str, int] = {}
        self._last_report: dict[str, float] = {}

    def add(self, reason: str, now: float) -> tuple[int, bool]:
        """Count one; returns ``(count to report, report now?)``."""
        self.counts[reason] = self.counts.get(reason, 0) + 1
        self._pending[reason] = self._pending.get(reason, 0) + 1
        last = self._last_report.get(reason)
        if last is None or now - last >= 1.0:
            n = self._pending.pop(reason)
            self._last_report[reason] = now
            return n, True
        return 0, False


@dataclass(frozen=True, slots=True)
class Offer:
    """What became of one mocap payload: ``reason`` None if accepted (then ``seq`` is its seq), else the
    drop reason and ``detail``; ``notes`` from the gate; ``cable_changed`` when the cable-length check flipped."""

    reason: str | None
    seq: int | None = None
    detail: str = ""
    notes: tuple[str, ...] = ()
    cable_changed: bool = False


class MocapFeed:
    """The input side of live mode: mocap payloads in, the controller's ``LoopInput`` out.

    Decodes (``transports.codec``), gates and estimates (``core.estimation``) and keeps the receiver times
    (s, monotonic) of the last samples with the quadrotor and the payload tracked, from which the ages the
    failsafes read are computed. Used by one thread only (the loop's).
    """

    def __init__(self, cable_length: float, settings: LiveSettings) -> None:
        self.cable_length = cable_length
        self.settings = settings
        self.gate = GateState()
        self.estimate = EstimatorState()
        self.last_quad = -math.inf
        self.last_payload = -math.inf

    def offer(self, arrival: float, payload: bytes) -> Offer:
        """Take one payload that arrived at receiver time ``arrival`` (s)."""
        try:
            sample = decode_mocap(payload)
        except DecodeError as exc:
            return Offer(exc.reason, detail=str(exc))
        result, self.gate = gate_sample(self.gate, sample, arrival, self.settings.gate)
        if result.reason is not None:
            what = {"seq": f"seq {sample.seq} not increasing", "time": "sender time not increasing"}
            return Offer(result.reason, detail=what.get(result.reason, "a jump no vehicle can make"))
        sample = result.sample
        before = self.estimate
        self.estimate = estimator_update(before, sample, self.cable_length, self.settings.estimator)
        if sample.quad_valid:
            self.last_quad = arrival
        if self.estimate.t_swing == sample.t:
            self.last_payload = arrival
        return Offer(
            None,
            seq=sample.seq,
            notes=result.notes,
            cable_changed=self.estimate.length_ok != before.length_ok,
        )

    @property
    def tracking(self) -> bool:
        """A sample with the quadrotor tracked has been accepted."""
        return self.estimate.quad is not None

    def measurement(self, now: float) -> Measurement | None:
        """The estimate extrapolated to receiver time ``now`` (s); None before the first sample."""
        age = now - self.last_quad
        return measurement(self.estimate, ahead=age if math.isfinite(age) else 0.0)

    def loop_input(
        self, now: float, t: float, kill: bool = False, confirm: bool = False, autopilot_ok: bool = True
    ) -> LoopInput:
        """The input of a tick at receiver time ``now`` and loop time ``t`` (s)."""
        meas = self.measurement(now)
        return LoopInput(
            t=t,
            meas=meas if meas is not None else ZERO_MEAS,
            mocap_age=now - self.last_quad,
            payload_age=now - self.last_payload,
            kill=kill,
            confirm=confirm,
            autopilot_ok=autopilot_ok,
        )

    def thresholds(self) -> list[float]:
        """Receiver times (s) at which a staleness threshold falls due."""
        s = self.settings.safety
        return [
            self.last_quad + s.stale_hold_s,
            self.last_quad + s.stale_land_s,
            self.last_payload + s.payload_stale_s,
        ]


def command_of(out: LoopOutput, t: float, seq: int, mocap_seq: int | None) -> Command:
    """The ``cmd`` message of a supervised tick's output."""
    attitude = out.attitude if out.attitude is not None else (1.0, 0.0, 0.0, 0.0)
    thrust = out.thrust if out.thrust is not None else 0.0
    return Command(t, seq, mocap_seq, out.mode, out.force, attitude, thrust)


RecorderFactory = Callable[[Measurement], FlightRecorder]


class LiveLoop:
    """The live control loop of one vehicle (see the module docstring).

    A recorded flight starts at the first accepted mocap sample if ``make_recorder`` is given (``fly``), or
    when ``begin_flight()`` asks for one (a dashboard): the factory is called with the measured start state
    at the flight's ``t = 0`` and returns its ``FlightRecorder``; ``end_flight()`` hands it back. The loop
    itself (and the commands) runs from ``run()`` to its end whether or not a flight is recorded.
    ``on_tick`` is called in the loop's thread after every tick; keep it short (decimate inside it).
    ``latest`` is the last ``LiveTick`` (an immutable value, safe to read from any thread).
    ``autopilot_ok`` (optional) is asked at every tick whether the autopilot link is up (the MAVLink link's
    ``link_ok``); a lost link is a failsafe input (``core.safety``: hold, then land).
    """

    def __init__(
        self,
        sc: Scenario,
        controller_name: str,
        settings: LiveSettings,
        *,
        mailbox: Mailbox,
        publish_cmd: Callable[[bytes], None],
        publish_state: Callable[[bytes], None] | None = None,
        make_recorder: RecorderFactory | None = None,
        on_tick: Callable[[LiveTick], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
        autopilot_ok: Callable[[], bool] | None = None,
    ) -> None:
        self.scenario = sc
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
        self._controller = make_controller(controller_name, sc)
        self._loop: LoopState = initial_loop_state(
            self._controller, sc.gains, sc.target, config=settings.loop_config(sc)
        )
        self.feed = MocapFeed(sc.plant.l, settings)
        self._origin = clock()
        self._flight_t0: float | None = None  # loop time of t = 0 of the flight being recorded
        self._last_tick = -math.inf
        self._last_state = -math.inf
        self._cmd_seq = 0
        self._kill = False
        self._confirm = False
        self._drops = _RateLimitedCounter()
        self.counters: dict[str, int] = {
            "mocap_received": 0,
            "mocap_accepted": 0,
            "mocap_rejected": 0,
            "cmd_sent": 0,
            "watchdog_ticks": 0,
            "gains_changes": 0,
            "gains_rejected": 0,
            "operator_rejected": 0,
            "sanitized": 0,
        }
        self.first_sample: Measurement | None = None
        self.latest: LiveTick | None = None
        self.gains_payload: bytes = encode_gains(sc.gains)

    # -- requests from other threads (all go through the mailbox) -------------------------------------

    def kill(self) -> None:
        """Operator kill: zero thrust at once, latched until ``confirm()``."""
        self.mailbox.put_local(("kill", None))

    def confirm(self) -> None:
        """Operator confirmation: leave hold/land/kill once the conditions are clear."""
        self.mailbox.put_local(("confirm", None))

    def set_gains(self, changes: Mapping[str, object]) -> None:
        """Change some gains (validated by ``core.params.with_values`` in the loop, like ``gains/set``)."""
        self.mailbox.put_local(("gains", dict(changes)))

    def set_target(self, target: Vec3) -> None:
        """Move the target (m, world frame)."""
        self.mailbox.put_local(("target", tuple(float(v) for v in target)))

    def configure(self, sc: Scenario, controller_name: str) -> Future[str | None]:
        """Fly ``sc`` (its target, gains and the plant the controller knows) with ``controller_name`` from
        the next tick: a fresh controller state, the loop back in ``idle`` until the next mocap sample.

        Refused while a flight is being recorded; the future gives None, or why it was refused.
        """
        done: Future[str | None] = Future()
        self.mailbox.put_local(("configure", (sc, controller_name, done)))
        return done

    def begin_flight(self, make_recorder: RecorderFactory) -> None:
        """Start recording a flight now (or at the first mocap sample if none has arrived yet).

        Ignored, with a warning, while a flight is being recorded: ``end_flight()`` first.
        """
        self.mailbox.put_local(("begin", make_recorder))

    def end_flight(self) -> Future[FlightRecorder | None]:
        """Stop recording; the future gives the flight's recorder (None if none was recorded)."""
        done: Future[FlightRecorder | None] = Future()
        self.mailbox.put_local(("end", done))
        return done

    # -- read-only views ---------------------------------------------------------------------------------

    @property
    def loop_state(self) -> LoopState:
        """The loop state after the last tick (immutable)."""
        return self._loop

    def snapshot_counters(self) -> dict[str, Any]:
        """The counters, with the drops by reason."""
        return {**self.counters, "rejected": dict(self._drops.counts)}

    # -- the loop ----------------------------------------------------------------------------------------

    def run(
        self,
        stop: threading.Event | None = None,
        duration: float | None = None,
        wait_for_mocap: float | None = None,
    ) -> None:
        """Run until ``stop`` is set, ``duration`` s of flight time have passed, or (``NoMocapError``) no
        valid mocap arrived within ``wait_for_mocap`` s."""
        self._origin = self._clock()
        watchdog = self.settings.watchdog_s
        self._tick(self._clock(), None)
        while stop is None or not stop.is_set():
            now = self._clock()
            if self.first_sample is None:
                if wait_for_mocap is not None and now - self._origin > wait_for_mocap:
                    raise NoMocapError(f"no valid mocap arrived within {wait_for_mocap:g} s")
            elif (
                duration is not None
                and self._flight_t0 is not None
                and now - self._origin - self._flight_t0 >= duration
            ):
                return
            item = self.mailbox.get(self._deadline() - now)
            now = self._clock()
            if item is not None:
                self._handle(item, now)
            if now - self._last_tick >= watchdog - 1e-4 or now >= self._deadline():
                self.counters["watchdog_ticks"] += 1
                self._tick(now, None)

    def _deadline(self) -> float:
        """Receiver time of the next watchdog tick: the watchdog period or a failsafe threshold due sooner."""
        deadline = self._last_tick + self.settings.watchdog_s
        s = self.settings.safety
        candidates = self.feed.thresholds()
        safety = self._loop.safety
        if safety is not None:
            if safety.violation_since is not None:
                candidates.append(self._origin + safety.violation_since + s.violation_land_s)
            if safety.clear_since is not None and safety.mode in ("hold", "land"):
                candidates.append(self._origin + safety.clear_since + s.resume_after_s)
            if safety.link_lost_since is not None:
                candidates.append(self._origin + safety.link_lost_since + s.link_land_s)
        for c in candidates:
            c += 5e-4
            if self._last_tick < c < deadline:
                deadline = c
        return deadline

    def _handle(self, item: tuple[MailKind, float, Any], now: float) -> None:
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
            if request in ("kill", "confirm"):
                self._operator(request, "local", now)
            elif request == "gains":
                self._apply_gains(value, "local")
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
            controller = make_controller(controller_name, sc)
            config = self.settings.loop_config(sc)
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
        else:
            self._confirm = True
        self._tick(now, None)

    def _apply_gains(self, changes: Mapping[str, object], source: str) -> None:
        try:
            gains = with_values(self._loop.gains, dict(changes))
        except ParameterError as exc:
            self._reject_gains(str(exc))
            return
        self._loop = dataclasses.replace(self._loop, gains=gains)
        self.gains_payload = encode_gains(gains)
        self.counters["gains_changes"] += 1
        log.info("gains changed (%s): %s", source, ", ".join(f"{k}={getattr(gains, k):g}" for k in changes))

    def _reject_gains(self, why: str) -> None:
        self.counters["gains_rejected"] += 1
        log.warning("gains/set rejected: %s", why)
        self._event("gains_rejected", {"error": why})

    def _on_mocap(self, arrival: float, payload: bytes, now: float) -> None:
        self.counters["mocap_received"] += 1
        offer = self.feed.offer(arrival, payload)
        if offer.reason is not None:
            self.counters["mocap_rejected"] += 1
            n, report = self._drops.add(offer.reason, now)
            if report:
                more = f" [{n} in the last second]" if n > 1 else ""
                log.warning("mocap dropped (%s): %s%s", offer.reason, offer.detail, more)
                self._event(
                    "mocap_rejected", {"reason": offer.reason, "count": n, "example": offer.detail[:120]}
                )
            return
        self.counters["mocap_accepted"] += 1
        for note in offer.notes:
            self.counters[note] = self.counters.get(note, 0) + 1
            if note != "payload_jump" or self.counters[note] == 1:
                log.warning("mocap: %s at seq %s", note, offer.seq)
                self._event("mocap_" + note, {"seq": offer.seq})
        if offer.cable_changed:
            self._cable_warning()
        if self.first_sample is None and self.feed.tracking:
            self._first_sample(arrival)
        if self._make_recorder is not None and self.recorder is None and self.feed.tracking:
            self._start_flight(arrival)
        self._tick(now, offer.seq)

    def _cable_warning(self) -> None:
        l_conf = self.scenario.plant.l
        est = self.feed.estimate
        if not est.length_ok:
            log.warning(
                "measured cable length %.3f m differs from the configured l = %.3f m by more than %.0f %%",
                est.length,
                l_conf,
                100 * self.settings.estimator.length_tolerance,
            )
        else:
            log.warning("measured cable length %.3f m agrees with l = %.3f m again", est.length, l_conf)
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
        target = self._loop.target
        log.info(
            "first mocap: quadrotor at (%.3f, %.3f, %.3f) m; target (%.3f, %.3f, %.3f) m",
            *meas.q[:3],
            *target,
        )
        g = self._loop.gains
        for i, (axis, eps) in enumerate(zip("xyz", (g.eps_x, g.eps_y, g.eps_z), strict=True)):
            err = abs(meas.q[i] - target[i])
            if err >= eps and self.scenario.barrier == "error":
                log.warning(
                    "start outside the barrier: |e_%s(0)| = %.3f m >= eps_%s = %g m (eq 17)",
                    axis,
                    err,
                    axis,
                    eps,
                )

    def _tick(self, now: float, mocap_seq: int | None) -> None:
        t_start = time.perf_counter()
        t_loop = now - self._origin
        link_ok = self._autopilot_ok() if self._autopilot_ok is not None else True
        inp = self.feed.loop_input(now, t_loop, kill=self._kill, confirm=self._confirm, autopilot_ok=link_ok)
        self._kill = self._confirm = False
        dt = now - self._last_tick if math.isfinite(self._last_tick) else 0.0
        out, self._loop = loop_step(self._controller, self._loop, inp, min(max(dt, 0.0), 0.1))
        self._last_tick = now
        cmd = command_of(out, t_loop, self._cmd_seq, mocap_seq)
        self._publish_cmd(encode_cmd(cmd))
        self._cmd_seq += 1
        self.counters["cmd_sent"] += 1
        t_flight = t_loop - self._flight_t0 if self._flight_t0 is not None else -math.inf
        rec = self.recorder
        if rec is not None:
            rec.append(t_flight, inp.meas, self._loop.target, out.control, out.mode, self._loop.gains)
        if out.sanitized:
            self.counters["sanitized"] += 1
            log.error("the controller's force was not finite; the hold force was sent instead")
        if out.transition is not None:
            self._transition(out.transition)
        est = self.feed.estimate
        tick = LiveTick(
            t=t_flight,
            meas=inp.meas,
            output=out,
            cmd=cmd,
            gains=self._loop.gains,
            target=self._loop.target,
            estimates=out.control.estimates,
            mocap_age=inp.mocap_age,
            cable_length=est.length,
            cable_length_ok=est.length_ok,
            recorded=rec is not None,
            compute_s=time.perf_counter() - t_start,
        )
        self.latest = tick
        if self._publish_state is not None and now - self._last_state >= self.settings.state_period_s:
            self._last_state = now
            self._publish_state(encode_state(self.state_message(tick)))
        if self.on_tick is not None:
            self.on_tick(tick)

    def state_message(self, tick: LiveTick) -> dict[str, Any]:
        """The ``state`` message of ``tick`` (INTERFACES.md section 4; non-finite numbers become null)."""
        est = tick.estimates
        return {
            "t": tick.cmd.t,
            "t_flight": tick.t,
            "mode": tick.output.mode,
            "reason": tick.output.reason,
            "mocap_seq": tick.cmd.mocap_seq,
            "cmd_seq": tick.cmd.seq,
            "q": list(tick.meas.q),
            "dq": list(tick.meas.dq),
            "target": list(tick.target),
            "force": list(tick.cmd.force),
            "attitude": list(tick.cmd.q),
            "thrust": tick.cmd.thrust,
            "estimates": {
                "mp_hat": est.m_p_hat,
                "cx_hat": est.c_x_hat,
                "cy_hat": est.c_y_hat,
                "cz_hat": est.c_z_hat,
            },
            "gains": as_dict(tick.gains),
            "mocap_age": tick.mocap_age,
            "cable_length": tick.cable_length,
            "cable_length_ok": tick.cable_length_ok,
            "controller": self.controller_name,
            "counters": self.snapshot_counters(),
        }

    def _transition(self, tr: Transition) -> None:
        calm = tr.to_mode in ("track", "degraded") and tr.from_mode != "kill"
        log.log(
            logging.INFO if calm else logging.WARNING,
            "mode %s -> %s: %s",
            tr.from_mode,
            tr.to_mode,
            tr.reason,
        )
        self._event("failsafe", {"from": tr.from_mode, "to": tr.to_mode, "reason": tr.reason}, t_loop=tr.t)

    def _event(self, kind: str, details: dict[str, Any], t_loop: float | None = None) -> None:
        if self.recorder is None or self._flight_t0 is None:
            return
        t = (t_loop if t_loop is not None else self._clock() - self._origin) - self._flight_t0
        self.recorder.event(max(t, 0.0), kind, details)


# ------------------------------------------------------------------------------------------ the wiring


@dataclass
class LiveSession:
    """A zenoh session, the ground link and the loop wired together (``with open_live(...) as live:``)."""

    session: Any
    link: Any
    loop: LiveLoop

    def close(self) -> None:
        self.link.close()
        self.session.close()

    def __enter__(self) -> LiveSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_live(
    sc: Scenario,
    controller_name: str,
    settings: LiveSettings,
    *,
    vehicle: str,
    connect: list[str],
    listen: list[str],
    make_recorder: RecorderFactory | None = None,
    on_tick: Callable[[LiveTick], None] | None = None,
    mailbox: Mailbox | None = None,
) -> LiveSession:
    """Open a zenoh session and wire a ``LiveLoop`` to the keys of ``vehicle``; run it with
    ``live.loop.run(...)`` in the thread of your choice, then ``close()``. ``mailbox``: the loop's mailbox
    (a ``GatedMailbox`` to hold mocap back until take-off; default a plain one)."""
    from transports.zenoh_link import GroundLink, check_vehicle_name, open_session

    check_vehicle_name(vehicle)
    make_controller(controller_name, sc)  # a bad controller name fails before any socket is opened
    session = open_session(connect, listen)
    mailbox = mailbox if mailbox is not None else Mailbox()
    holder: list[LiveLoop] = []
    try:
        link = GroundLink(
            session,
            vehicle,
            on_mocap=mailbox.put_mocap,
            on_gains_set=mailbox.put_gains,
            on_operator=mailbox.put_operator,
            gains_reply=lambda: holder[0].gains_payload,
        )
    except BaseException:
        session.close()
        raise
    loop = LiveLoop(
        sc,
        controller_name,
        settings,
        mailbox=mailbox,
        publish_cmd=link.publish_cmd,
        publish_state=link.publish_state,
        make_recorder=make_recorder,
        on_tick=on_tick,
    )
    holder.append(loop)
    return LiveSession(session=session, link=link, loop=loop)


def ensure_log_handler() -> None:
    """Show this module's INFO and WARNING lines on stderr when nothing else configured logging."""
    if not logging.getLogger().handlers and not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("swingfree: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)


def use_realtime_scheduler(priority: int) -> bool:
    """Put this process (and the threads it starts from now on, zenoh's included) under ``SCHED_FIFO`` at
    ``priority``; a warning and False where the system refuses."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        log.warning("real-time priority %d refused (%s): running under the normal scheduler", priority, exc)
        return False
    log.info("running under the real-time scheduler (SCHED_FIFO, priority %d)", priority)
    return True


def live_settings_from_config(config: Mapping[str, Any]) -> LiveSettings:
    """The ``[live]`` table of a loaded config file as ``LiveSettings``."""
    return LiveSettings.from_table(config.get("live", {}))


def fly_live(
    sc: Scenario,
    controller_name: str,
    *,
    vehicle: str,
    connect: list[str],
    listen: list[str],
    settings: LiveSettings,
    make_recorder: RecorderFactory,
) -> tuple[LiveLoop, FlightRecorder]:
    """Fly ``sc.duration`` s of flight time (from the first accepted mocap sample) on live data.

    Ctrl-C ends the flight early and keeps what was recorded. ``NoMocapError`` if no valid mocap arrived
    within ``settings.wait_for_mocap_s``.
    """
    ensure_log_handler()
    if settings.realtime_priority:
        use_realtime_scheduler(settings.realtime_priority)
    with open_live(
        sc,
        controller_name,
        settings,
        vehicle=vehicle,
        connect=connect,
        listen=listen,
        make_recorder=make_recorder,
    ) as live:
        loop = live.loop
        log.info("live: waiting for mocap on swingfree/%s/mocap", vehicle)
        try:
            loop.run(duration=sc.duration, wait_for_mocap=settings.wait_for_mocap_s)
        except KeyboardInterrupt:
            if loop.recorder is None:
                raise
            log.warning("interrupted: keeping the flight recorded so far")
    c = loop.snapshot_counters()
    rejected = ", ".join(f"{k} {v}" for k, v in sorted(c["rejected"].items())) or "none"
    log.info(
        "live: %d mocap received, %d accepted, dropped: %s; %d cmd sent (%d by the watchdog)",
        c["mocap_received"],
        c["mocap_accepted"],
        rejected,
        c["cmd_sent"],
        c["watchdog_ticks"],
    )
    if loop.recorder is None:
        raise NoMocapError("no valid mocap arrived: nothing was recorded")
    return loop, loop.recorder


def run_fly(args: Any, sc: Scenario) -> int:
    """``swingfree fly --mocap zenoh``: the headless live flight, recorded into a flight folder as usual."""
    import datetime as dt
    from pathlib import Path

    from app.commands.fly import write_flight
    from app.config import load_config
    from app.recording.library import flight_folder, flights_root
    from app.recording.tables import metrics_table

    config = load_config(args.config, getattr(args, "assignments", None))
    settings = live_settings_from_config(config)
    vehicle = args.vehicle or config.get("vehicle") or "quad1"
    folder = Path(args.out) if args.out else flight_folder(flights_root(args), sc.name, args.controller)

    made: list[FlightRecorder] = []

    def make_recorder(first: Measurement) -> FlightRecorder:
        started_at = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
        meta = flight_metadata(sc, args.controller, "zenoh", started_at)
        meta.update(q0=list(first.q), vehicle=vehicle, live={"settings": settings.describe()})
        made.append(FlightRecorder(with_truth=False, journal=folder, metadata=meta))
        return made[-1]

    try:
        loop, rec = fly_live(
            sc,
            args.controller,
            vehicle=vehicle,
            connect=list(args.zenoh_connect),
            listen=list(args.zenoh_listen),
            settings=settings,
            make_recorder=make_recorder,
        )
    except BaseException:
        for rec in made:
            rec.abort()  # the journal stays for 'swingfree recover'
        raise
    meta = dict(rec.metadata)
    meta["live"] = {"settings": settings.describe(), "counters": loop.snapshot_counters()}
    t_end = rec.t_last if math.isfinite(rec.t_last) else 0.0
    metrics = write_flight(
        folder, FlightResult(recorder=rec, metadata=meta), args.controller, report=not args.no_report
    )
    print(metrics_table(metrics, f"{sc.name} / {args.controller}: {t_end:.1f} s live over zenoh ({vehicle})"))
    print(f"log: {folder / 'flight.parquet'}")
    if (folder / "report.html").exists():
        print(f"report: {folder / 'report.html'}")
    return 0
