"""``--mavlink URL``: the live loop (``app.station.station.Station``) flying a real autopilot, or the test emulator.

Wiring (the loop is the live mode's, unchanged: its failsafes, estimator, recorder and events):

- **Measurements.** With ``--mocap zenoh`` they come from the mocap bridge over zenoh as in live mode, and
  the quadrotor's pose is also forwarded to the autopilot (``VISION_POSITION_ESTIMATE`` for PX4,
  ``ATT_POS_MOCAP`` for ArduPilot, at most 50 Hz) by a forwarder thread. Without it they come "through
  MAVLink alone": the autopilot's ``LOCAL_POSITION_NED`` (quadrotor) paired with the payload tracker's
  ``ODOMETRY`` (component 25; see ``core.autopilot``), re-encoded as ``mocap`` samples into the loop's
  mailbox, so the same gate, estimator and failsafes apply.
- **Gate.** Measurements reach the loop only once the autopilot reports armed and in OFFBOARD (PX4) or
  GUIDED_NOGPS (ArduPilot): before that the loop is ``idle`` and the bridge streams a level attitude at the
  hover thrust (the "proof of life" PX4 needs before it accepts OFFBOARD). Flight time 0 is the first
  measurement after the gate opened.
- **Commands.** Every loop tick (mocap rate, and at least ``min_rate_hz`` from the watchdog) becomes one
  ``SET_ATTITUDE_TARGET`` with the loop's attitude and thrust (at most ``command_rate_hz``); ``kill`` also
  force-disarms the autopilot.
- **Link loss.** 2 s without an autopilot heartbeat is logged and recorded as an event, and is a failsafe
  input of the loop (``LoopInput.autopilot_ok``): ``hold`` at once, ``land`` after ``[live] link_land_s``
  (1 s), each recorded as a ``failsafe`` event; heartbeats returning end it (resume as for stale mocap).

Settings: the ``[mavlink]`` table of the config file, overridden by ``--set mavlink.KEY=VALUE``
(``MavlinkSettings``); the thrust normalisation is ``[live] hover_thrust`` (PX4 ``MPC_THR_HOVER``,
ArduPilot ``MOT_THST_HOVER``), the tilt limit ``[live] max_tilt_deg`` (35 deg unless set there).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import datetime as dt
import logging
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.config import load_config
from app.errors import ConfigError
from app.flight import FlightResult, flight_metadata
from app.live import ensure_log_handler
from app.recording.recorder import FlightRecorder
from app.station.mailbox import GatedMailbox, Mailbox
from app.station.settings import LiveSettings, live_settings_from_config
from app.station.station import NoMocapError, Station, StationTick
from core.attitude import AttitudeError, ThrustModel, estimate_hover_throttle, level_attitude, thrust_axis
from core.autopilot import AutopilotStatus, Paired
from core.controllers.base import Measurement
from core.estimation import MocapSample
from core.model import payload_velocity
from core.scenarios import Scenario, validate
from transports.codec import DecodeError, decode_mocap, encode_mocap
from transports.mavlink_link import MavlinkLink, MavlinkLinkError, load_signing_key

log = logging.getLogger("swingfree.mavlink")

MAV_CMD_DO_SET_MODE = 176
MSG_ATTITUDE, MSG_LOCAL_POSITION_NED = 30, 32

ON_END = ("land", "hold", "disarm", "none")


# ------------------------------------------------------------------------------------------- settings


@dataclass(frozen=True, slots=True)
class MavlinkSettings:
    """The ``[mavlink]`` table (and ``--set mavlink.KEY=VALUE``).

    ``autopilot``: ``auto`` (from the heartbeat), ``px4`` or ``ardupilot``; ``signing_key``: key file, signing
    on when given; ``arm``: the ground station switches to OFFBOARD/GUIDED_NOGPS and arms by itself (else it
    waits for the pilot to); ``on_end``: what to ask of the autopilot when the flight ends (``land``,
    ``hold``, ``disarm``, ``none``); ``wait_s``: how long to wait for the heartbeat and for armed+offboard;
    ``thrust_model``: ``linear`` or ``quadratic`` normalisation around the hover thrust;
    ``command_rate_hz`` / ``min_rate_hz``: the most and the fewest ``SET_ATTITUDE_TARGET`` per s;
    ``mocap_rate_hz``: the most mocap messages forwarded per s; ``forward_mocap``: forward zenoh mocap.
    """

    autopilot: str = "auto"
    signing_key: str | None = None
    source_system: int = 255
    target_system: int | None = None
    arm: bool = False
    on_end: str = "land"
    wait_s: float = 30.0
    thrust_model: str = "linear"
    command_rate_hz: float = 100.0
    min_rate_hz: float = 50.0
    mocap_rate_hz: float = 50.0
    forward_mocap: bool = True

    @staticmethod
    def from_table(table: Mapping[str, Any]) -> MavlinkSettings:
        """Settings from ``{key: value}`` (TOML values or ``--set`` strings); ``ConfigError`` on bad input."""
        if not isinstance(table, Mapping):
            raise ConfigError("[mavlink] in the config file must be a table")
        kinds = {f.name: f.type for f in dataclasses.fields(MavlinkSettings)}
        out: dict[str, Any] = {}
        for key, raw in table.items():
            if key not in kinds:
                raise ConfigError(f"unknown key {key!r} in [mavlink] (known: {', '.join(kinds)})")
            out[key] = _convert(key, raw)
        s = MavlinkSettings(**out)
        if s.autopilot not in ("auto", "px4", "ardupilot"):
            raise ConfigError("[mavlink] autopilot must be auto, px4 or ardupilot")
        if s.on_end not in ON_END:
            raise ConfigError(f"[mavlink] on_end must be one of {', '.join(ON_END)}")
        if s.thrust_model not in ("linear", "quadratic"):
            raise ConfigError("[mavlink] thrust_model must be linear or quadratic")
        if s.min_rate_hz < 2.0 or s.command_rate_hz < s.min_rate_hz:
            raise ConfigError("[mavlink] needs 2 <= min_rate_hz <= command_rate_hz")
        if not 0 < s.source_system < 256 or (s.target_system is not None and not 0 < s.target_system < 256):
            raise ConfigError("[mavlink] system ids lie in 1-255")
        return s

    def describe(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_BOOL = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}
_INT_KEYS = ("source_system", "target_system")
_FLOAT_KEYS = ("wait_s", "command_rate_hz", "min_rate_hz", "mocap_rate_hz")
_BOOL_KEYS = ("arm", "forward_mocap")


def _convert(key: str, raw: object) -> Any:
    if key in _BOOL_KEYS:
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, str) and raw.lower() in _BOOL:
            return _BOOL[raw.lower()]
        raise ConfigError(f"[mavlink] {key} must be true or false, got {raw!r}")
    if key in _INT_KEYS or key in _FLOAT_KEYS:
        try:
            v = float(raw) if isinstance(raw, str | int | float) and not isinstance(raw, bool) else math.nan
        except ValueError:
            v = math.nan
        if not math.isfinite(v) or v <= 0:
            raise ConfigError(f"[mavlink] {key} must be a positive number, got {raw!r}")
        if key in _INT_KEYS:
            if v != int(v):
                raise ConfigError(f"[mavlink] {key} must be an integer, got {raw!r}")
            return int(v)
        return v
    if not isinstance(raw, str):
        raise ConfigError(f"[mavlink] {key} must be a string, got {raw!r}")
    return raw


def split_mavlink_assignments(assignments: list[str]) -> tuple[list[str], dict[str, str]]:
    """``--set`` items without the ``mavlink.*`` ones, and those as ``{key: value}``."""
    rest: list[str] = []
    mav: dict[str, str] = {}
    for text in assignments:
        key, sep, value = text.partition("=")
        if key.strip().startswith("mavlink.") and sep:
            mav[key.strip()[len("mavlink.") :]] = value.strip()
        else:
            rest.append(text)
    return rest, mav


def settings_from(config: Mapping[str, Any], overrides: Mapping[str, str]) -> MavlinkSettings:
    """``[mavlink]`` of ``config`` with the ``--set mavlink.*`` overrides applied."""
    table = config.get("mavlink", {})
    if not isinstance(table, Mapping):
        raise ConfigError("[mavlink] in the config file must be a table")
    return MavlinkSettings.from_table({**table, **overrides})


def live_settings_for_mavlink(config: Mapping[str, Any], settings: MavlinkSettings) -> LiveSettings:
    """``[live]`` settings with the watchdog fast enough for ``min_rate_hz`` and a 35 deg default tilt."""
    live = live_settings_from_config(config)
    table = config.get("live", {})
    changes: dict[str, Any] = {"watchdog_s": min(live.watchdog_s, 1.0 / settings.min_rate_hz)}
    if "max_tilt_deg" not in table:
        changes["max_tilt_rad"] = math.radians(35.0)
    return dataclasses.replace(live, **changes)


# ------------------------------------------------------------------------------------------- mailboxes


class MavlinkMocapSource:
    """Turns the link's paired quadrotor/payload samples into ``mocap`` payloads for the mailbox.

    Called in the link's receiver thread; only encodes and drops the value into the mailbox.
    """

    def __init__(self, mailbox: Mailbox) -> None:
        self.mailbox = mailbox
        self.seq = 0
        self.last_t = -math.inf

    def __call__(self, paired: Paired) -> None:
        t, quad, payload = paired
        if not t > self.last_t:
            return  # the autopilot rebooted or reordered: the gate would drop it anyway
        self.last_t = t
        self.seq += 1
        sample = MocapSample(
            t=t,
            seq=self.seq,
            quad_p=quad.p,
            quad_valid=True,
            payload_p=payload.p if payload is not None else (math.nan, math.nan, math.nan),
            payload_valid=payload is not None,
        )
        with contextlib.suppress(ValueError):  # a non-finite value: nothing to hand on
            self.mailbox.put_mocap(quad.t, encode_mocap(sample))


class MocapForwarder:
    """A thread that forwards the newest zenoh mocap pose of the quadrotor to the autopilot (<= 50 Hz)."""

    def __init__(self, mailbox: GatedMailbox, link: MavlinkLink) -> None:
        self.mailbox = mailbox
        self.link = link
        self.forwarded = 0
        self.skipped = 0
        self._stop = threading.Event()
        self._warned = False
        self._thread = threading.Thread(target=self._run, name="mocap-forwarder", daemon=True)

    def start(self) -> MocapForwarder:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.mailbox.fresh.set()
        self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.mailbox.fresh.wait(0.1):
                continue
            self.mailbox.fresh.clear()
            item = self.mailbox.latest
            if item is None or self._stop.is_set():
                continue
            try:
                sample = decode_mocap(item[1])
            except DecodeError:
                self.skipped += 1
                continue
            if not sample.quad_valid or sample.quad_q is None:
                self.skipped += 1
                if not self._warned:
                    self._warned = True
                    log.warning("mocap without the quadrotor's orientation: not forwarded to the autopilot")
                continue
            if self.link.send_mocap(sample.quad_p, sample.quad_q):
                self.forwarded += 1


# -------------------------------------------------------------------------------------------- bridge


@dataclass
class HoverSamples:
    """Per-tick data for the hover-throttle estimate: time (s), throttle sent, ``b3_z``, CoM vertical speed."""

    t: list[float] = dataclasses.field(default_factory=list)
    u: list[float] = dataclasses.field(default_factory=list)
    b3z: list[float] = dataclasses.field(default_factory=list)
    vz: list[float] = dataclasses.field(default_factory=list)


class MavlinkBridge:
    """Between the live loop and the link: ``on_tick`` (loop thread) sends the command, watches the link,
    opens the gate and, with ``arm``, switches the autopilot to OFFBOARD/GUIDED_NOGPS and arms it."""

    def __init__(
        self,
        link: MavlinkLink,
        mailbox: GatedMailbox,
        settings: MavlinkSettings,
        sc: Scenario,
        live: LiveSettings,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.link = link
        self.mailbox = mailbox
        self.settings = settings
        self.scenario = sc
        self.clock = clock
        p = sc.plant
        weight = (p.m_q + p.m_p) * p.g
        self.hover = live.hover_thrust
        self.weight = weight
        kind = "quadratic" if settings.thrust_model == "quadratic" else "linear"
        self.model = ThrustModel(kind, live.hover_thrust, weight)
        self.yaw = live.yaw
        self.loop: Station | None = None
        self.events: list[tuple[float, str, dict[str, Any]]] = []
        self.hover_samples = HoverSamples()
        self.started_stream: float | None = None
        self.ready_at: float | None = None
        self._link_ok: bool | None = None
        self._armed: bool | None = None
        self._mode: str | None = None
        self._last_send = -math.inf
        self._last_mode_out = ""
        self._last_request = -math.inf
        self._last_arm_request = -math.inf
        self._mode_request: float | None = None
        self._killed = False
        self._arm_requested = threading.Event()
        if settings.arm:
            self._arm_requested.set()

    def request_arm(self) -> None:
        """Run the OFFBOARD/GUIDED_NOGPS-then-arm sequence from the next tick (any thread)."""
        self._arm_requested.set()

    def throttle(self, loop_thrust: float) -> float:
        """The loop's normalised thrust (linear about ``hover_thrust``) through the configured model."""
        if self.settings.thrust_model == "linear":
            return loop_thrust
        return self.model.throttle(loop_thrust / self.hover * self.weight)

    def on_tick(self, tick: StationTick) -> None:
        now = self.clock()
        status = self.link.status()
        self._watch(status, tick)
        out = tick.output
        if out.mode == "idle":
            q, u = level_attitude(self.yaw), self.hover  # proof of life before OFFBOARD
        else:
            q = out.attitude if out.attitude is not None else level_attitude(self.yaw)
            u = self.throttle(out.thrust if out.thrust is not None else 0.0)
        due = now - self._last_send >= 1.0 / self.settings.command_rate_hz - 5e-4
        if (due or out.mode != self._last_mode_out) and self.link.send_attitude_target(q, u):
            self._last_send = now
            self._last_mode_out = out.mode
            if self.started_stream is None:
                self.started_stream = now
        if out.mode == "kill" and not self._killed:
            self._killed = True
            self.link.kill()
        if out.mode == "track" and tick.recorded:
            self._hover_sample(tick, status, u)
        if not self.mailbox.gate.is_set():
            self._prepare(now, status)

    def _prepare(self, now: float, status: AutopilotStatus) -> None:
        if status.link_ok and status.armed and status.offboard:
            self.mailbox.gate.set()
            self.ready_at = now
            log.info("autopilot armed in %s: the controller takes over", status.mode)
            return
        if not self._arm_requested.is_set() or not status.link_ok or self.started_stream is None:
            return
        if now - self.started_stream < 1.2:
            return  # PX4 wants the setpoint stream for 1 s before OFFBOARD
        # The mode counts as switched on its acknowledgement already (heartbeats come only at 1 Hz).
        mode_ok = status.offboard or (
            self._mode_request is not None
            and self.link.ack_since(MAV_CMD_DO_SET_MODE, self._mode_request) == 0
        )
        if not mode_ok:
            if now - self._last_request >= 1.0:
                self._last_request = now
                log.info("requesting %s", "GUIDED_NOGPS" if status.autopilot == "ardupilot" else "OFFBOARD")
                self._mode_request = self.link.set_mode("offboard")
            return
        if not status.armed and now - self._last_arm_request >= 1.0:
            self._last_arm_request = now
            log.info("requesting arming")
            self.link.arm()

    def _watch(self, status: AutopilotStatus, tick: StationTick) -> None:
        if status.link_ok != self._link_ok:
            if self._link_ok is not None:
                if status.link_ok:
                    log.warning("autopilot link back (heartbeat received)")
                else:
                    log.warning("autopilot link LOST: no heartbeat for %.1f s", status.heartbeat_age or 0.0)
                self._event(tick, "autopilot_link", {"ok": status.link_ok})
            self._link_ok = status.link_ok
        if status.connected and (status.armed != self._armed or status.mode != self._mode):
            if self._armed is not None:
                log.info("autopilot: %s, %s", "armed" if status.armed else "disarmed", status.mode or "?")
            self._event(tick, "autopilot", {"armed": status.armed, "mode": status.mode})
            self._armed, self._mode = status.armed, status.mode

    def _event(self, tick: StationTick, kind: str, details: dict[str, Any]) -> None:
        self.events.append((tick.t, kind, details))
        loop = self.loop
        if loop is not None and loop.recorder is not None and tick.recorded and math.isfinite(tick.t):
            loop.recorder.event(max(tick.t, 0.0), kind, details)

    def _hover_sample(self, tick: StationTick, status: AutopilotStatus, u: float) -> None:
        q_att = status.attitude if status.attitude is not None else tick.output.attitude
        if q_att is None:
            return
        meas: Measurement = tick.meas
        p = self.scenario.plant
        vz_p = float(payload_velocity(meas.q, meas.dq, p)[2])
        vz = (p.m_q * meas.dq[2] + p.m_p * vz_p) / (p.m_q + p.m_p)
        s = self.hover_samples
        s.t.append(tick.t)
        s.u.append(u)
        s.b3z.append(thrust_axis(q_att)[2])
        s.vz.append(vz)

    def hover_estimate(self) -> dict[str, float] | None:
        """The hover throttle the flight data imply (``core.attitude.estimate_hover_throttle``), or None."""
        s = self.hover_samples
        if len(s.t) < 50:
            return None
        t, vz = np.asarray(s.t), np.asarray(s.vz)
        order = np.argsort(t)
        t, vz = t[order], vz[order]
        keep = np.concatenate(([True], np.diff(t) > 1e-6))
        t, vz = t[keep], vz[keep]
        u, b3z = np.asarray(s.u)[order][keep], np.asarray(s.b3z)[order][keep]
        az = np.gradient(vz, t)
        p = self.scenario.plant
        try:
            fit = estimate_hover_throttle(
                u,
                b3z,
                az,
                p.m_q + p.m_p,
                p.g,
                kind="quadratic" if self.settings.thrust_model == "quadratic" else "linear",
                vel_z=vz,
                c_z=p.c_z,
            )
        except AttitudeError:
            return None
        return {
            "hover_throttle": fit.hover_throttle,
            "rms_residual_N": fit.rms_residual,
            "samples": fit.samples,
        }

    def finish(self) -> None:
        """Ask the autopilot for ``on_end`` when the flight ends."""
        action = self.settings.on_end
        st = self.link.status()
        if action == "none" or not st.connected or not (self.mailbox.gate.is_set() or st.armed):
            return  # never flew: nothing to end
        log.info("flight over: asking the autopilot to %s", action)
        if action == "disarm":
            self.link.disarm()
        else:
            self.link.set_mode(action)


# -------------------------------------------------------------------------------------------- flights


def open_link(url: str, settings: MavlinkSettings, on_sample: Callable[[Paired], None] | None) -> MavlinkLink:
    """The link of ``settings`` on ``url``, started, after the autopilot's first heartbeat."""
    key = load_signing_key(settings.signing_key) if settings.signing_key else None
    link = MavlinkLink(
        url,
        autopilot=settings.autopilot,
        source_system=settings.source_system,
        target_system=settings.target_system,
        signing_key=key,
        mocap_rate=settings.mocap_rate_hz,
        on_sample=on_sample,
    ).start()
    log.info("mavlink: waiting for an autopilot heartbeat on %s", url)
    if not link.wait_heartbeat(settings.wait_s):
        link.close()
        hint = " (is signing on at one end only?)" if key is not None else ""
        raise MavlinkLinkError(f"no autopilot heartbeat on {url} within {settings.wait_s:g} s{hint}")
    st = link.status()
    log.info("mavlink: %s autopilot, system %s, mode %s", st.autopilot, st.system_id, st.mode or "?")
    return link


@dataclass
class MavlinkFlight:
    """What ``fly_mavlink`` returns: the loop, the bridge, the recorder (None if the loop never started)."""

    loop: Station
    bridge: MavlinkBridge
    recorder: FlightRecorder | None
    link_counters: dict[str, int]
    status: AutopilotStatus


class MavlinkLive:
    """The live loop wired to an autopilot: link, gated mailbox, bridge, optional zenoh link and forwarder.

    Made by ``open_mavlink_live``; run ``live.loop.run(...)`` in the thread of your choice (``fly`` runs it
    in the main thread; the dashboard would run it in a thread of its own), then ``close()``. The operator
    actions for the dashboard's autopilot panel are ``arm()``, ``disarm()`` and ``kill()``; ``status()``
    is the ``AutopilotStatus`` to draw.
    """

    def __init__(
        self,
        link: MavlinkLink,
        mailbox: GatedMailbox,
        bridge: MavlinkBridge,
        loop: Station,
        closers: list[Callable[[], None]],
    ) -> None:
        self.link = link
        self.mailbox = mailbox
        self.bridge = bridge
        self.loop = loop
        self._closers = closers

    def status(self) -> AutopilotStatus:
        return self.link.status()

    def arm(self) -> None:
        """Switch to OFFBOARD / GUIDED_NOGPS and arm (the same sequence as ``mavlink.arm = true``)."""
        self.bridge.request_arm()

    def disarm(self) -> None:
        self.link.disarm()

    def kill(self) -> None:
        """Zero thrust in the loop and a forced disarm of the autopilot, at once."""
        self.link.kill()
        self.loop.kill()

    def close(self) -> None:
        for close in reversed(self._closers):
            with contextlib.suppress(Exception):
                close()
        self._closers.clear()

    def __enter__(self) -> MavlinkLive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_mavlink_live(
    sc: Scenario,
    controller_name: str,
    url: str,
    settings: MavlinkSettings,
    live: LiveSettings,
    *,
    make_recorder: Callable[[Measurement], FlightRecorder] | None = None,
    zenoh: dict[str, Any] | None = None,
    on_tick: Callable[[StationTick], None] | None = None,
) -> MavlinkLive:
    """Open the link (after the autopilot's first heartbeat), and zenoh if asked, and wire the loop.

    ``zenoh``: ``{"vehicle": ..., "connect": [...], "listen": [...]}`` to take mocap from zenoh (and forward
    it to the autopilot); None for measurements through MAVLink alone. ``on_tick`` is called after the
    bridge's own handler, in the loop's thread.
    """
    validate(sc)
    mailbox = GatedMailbox()
    source = MavlinkMocapSource(mailbox) if zenoh is None else None
    link = open_link(url, settings, source)
    closers: list[Callable[[], None]] = [link.close]
    if zenoh is None:  # the measurements come from the autopilot: ask for them fast enough
        link.request_message_interval(MSG_LOCAL_POSITION_NED, 100.0)
        link.request_message_interval(MSG_ATTITUDE, 50.0)
    try:
        bridge = MavlinkBridge(link, mailbox, settings, sc, live)
        publish_cmd: Callable[[bytes], None] = lambda _payload: None  # noqa: E731
        publish_state: Callable[[bytes], None] | None = None
        holder: list[Station] = []
        if zenoh is not None:
            from transports.zenoh_link import GroundLink, check_vehicle_name, open_session

            check_vehicle_name(zenoh["vehicle"])
            session = open_session(zenoh.get("connect", []), zenoh.get("listen", []))
            closers.append(session.close)
            ground = GroundLink(
                session,
                zenoh["vehicle"],
                on_mocap=mailbox.put_mocap,
                on_gains_set=mailbox.put_gains,
                on_operator=mailbox.put_operator,
                gains_reply=lambda: holder[0].gains_payload,
            )
            closers.append(ground.close)
            publish_cmd, publish_state = ground.publish_cmd, ground.publish_state
            if settings.forward_mocap:
                closers.append(MocapForwarder(mailbox, link).start().stop)

        def tick(t: StationTick) -> None:
            bridge.on_tick(t)
            if on_tick is not None:
                on_tick(t)

        loop = Station(
            sc,
            controller_name,
            live,
            mailbox=mailbox,
            publish_cmd=publish_cmd,
            publish_state=publish_state,
            make_recorder=make_recorder,
            on_tick=tick,
            autopilot_ok=link.link_ok,
        )
        holder.append(loop)
        bridge.loop = loop
    except BaseException:
        for close in reversed(closers):
            with contextlib.suppress(Exception):
                close()
        raise
    return MavlinkLive(link, mailbox, bridge, loop, closers)


def fly_mavlink(
    sc: Scenario,
    controller_name: str,
    url: str,
    settings: MavlinkSettings,
    live: LiveSettings,
    *,
    make_recorder: Callable[[Measurement], FlightRecorder] | None = None,
    zenoh: dict[str, Any] | None = None,
) -> MavlinkFlight:
    """Fly ``sc.duration`` s (flight time, from the first measurement after arming) through ``url``.

    Ctrl-C ends the flight early and keeps the record; ``on_end`` is asked of the autopilot either way.
    """
    ensure_log_handler()
    if not logging.getLogger().handlers and not log.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("swingfree: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
    with open_mavlink_live(
        sc, controller_name, url, settings, live, make_recorder=make_recorder, zenoh=zenoh
    ) as ml:
        loop, link = ml.loop, ml.link
        try:
            loop.run(duration=sc.duration, wait_for_mocap=settings.wait_s)
        except NoMocapError:
            st = link.status()
            how = "" if settings.arm else " (arm it and switch the mode, or set mavlink.arm=true)"
            if ml.mailbox.gate.is_set():
                raise MavlinkLinkError(
                    f"no measurement reached the loop within {settings.wait_s:g} s"
                ) from None
            raise MavlinkLinkError(
                f"the autopilot was not armed in offboard within {settings.wait_s:g} s{how}: it reports "
                f"{'armed' if st.armed else 'disarmed'}, mode {st.mode or 'unknown'}"
            ) from None
        except KeyboardInterrupt:
            if loop.recorder is None:
                raise
            log.warning("interrupted: keeping the flight recorded so far")
        finally:
            ml.bridge.finish()
            time.sleep(0.2)  # let the request and its acknowledgement cross before the link closes
        return MavlinkFlight(loop, ml.bridge, loop.recorder, link.counters(), link.status())


def run_fly_mavlink(args: argparse.Namespace) -> int:
    """``swingfree fly --mavlink URL [--mocap zenoh]``: one live flight through an autopilot."""
    from app.config import scenario_from_args
    from app.recording.library import flight_folder, flights_root
    from app.recording.tables import metrics_table
    from app.recording.writing import write_flight

    rest, mav_overrides = split_mavlink_assignments(list(args.assignments))
    config = load_config(args.config, getattr(args, "assignments", None))
    settings = settings_from(config, mav_overrides)
    live = live_settings_for_mavlink(config, settings)
    sc = scenario_from_args(argparse.Namespace(**{**vars(args), "assignments": rest}))
    validate(sc)
    folder = Path(args.out) if args.out else flight_folder(flights_root(args), sc.name, args.controller)
    vehicle = args.vehicle or config.get("vehicle") or "quad1"
    zenoh = None
    if args.mocap == "zenoh":
        zenoh = {"vehicle": vehicle, "connect": list(args.zenoh_connect), "listen": list(args.zenoh_listen)}
    meta_extra = {
        "mavlink": {**settings.describe(), "url": args.mavlink},
        "live": {"settings": live.describe()},
        "vehicle": vehicle,
        "measurements": "zenoh" if zenoh else "mavlink",
    }

    def make_recorder(first: Measurement) -> FlightRecorder:
        started_at = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
        meta = flight_metadata(sc, args.controller, "mavlink", started_at)
        meta.update(q0=list(first.q), **meta_extra)
        return FlightRecorder(with_truth=False, journal=folder, metadata=meta)

    flight = fly_mavlink(
        sc, args.controller, args.mavlink, settings, live, make_recorder=make_recorder, zenoh=zenoh
    )
    rec = flight.recorder
    if rec is None:
        raise MavlinkLinkError("nothing was recorded")
    hover = flight.bridge.hover_estimate()
    meta = dict(rec.metadata)
    meta["mavlink"] = {
        **meta_extra["mavlink"],
        "autopilot": flight.status.autopilot,
        "counters": flight.link_counters,
        "hover_estimate": hover,
    }
    meta["live"] = {"settings": live.describe(), "counters": flight.loop.snapshot_counters()}
    t_end = rec.t_last if math.isfinite(rec.t_last) else 0.0
    metrics = write_flight(
        folder, FlightResult(recorder=rec, metadata=meta), args.controller, report=not args.no_report
    )
    c = flight.link_counters
    title = f"{sc.name} / {args.controller}: {t_end:.1f} s through MAVLink ({flight.status.autopilot})"
    print(metrics_table(metrics, title))
    print(
        f"mavlink: {c['commands_sent']} attitude targets sent, {c['heartbeats_received']} autopilot heartbeats, "
        f"{c['mocap_sent']} mocap forwarded, {c['bad_messages']} bad messages"
    )
    if hover is not None:
        print(
            f"hover throttle implied by this flight: {hover['hover_throttle']:.3f} (configured hover_thrust "
            f"{live.hover_thrust:.3f}; set [live] hover_thrust, and PX4 MPC_THR_HOVER / ArduPilot MOT_THST_HOVER)"
        )
    print(f"log: {folder / 'flight.parquet'}")
    if (folder / "report.html").exists():
        print(f"report: {folder / 'report.html'}")
    return 0


__all__ = [
    "GatedMailbox",
    "MavlinkBridge",
    "MavlinkLive",
    "MavlinkMocapSource",
    "MavlinkSettings",
    "fly_mavlink",
    "open_mavlink_live",
    "run_fly_mavlink",
]
