"""The bridge between the station and the MAVLink link: the command out, the gate, arming, link watching.

- **Gate.** Measurements reach the loop only once the autopilot reports armed and in OFFBOARD (PX4) or
  GUIDED_NOGPS (ArduPilot): before that the loop is ``idle`` and the bridge streams a level attitude at the
  hover thrust (the "proof of life" PX4 needs before it accepts OFFBOARD). Flight time 0 is the first
  measurement after the gate opened.
- **Commands.** Every loop tick (mocap rate, and at least ``min_rate_hz`` from the watchdog) becomes one
  ``SET_ATTITUDE_TARGET`` with the loop's attitude and thrust (at most ``command_rate_hz``); ``kill`` also
  force-disarms the autopilot.
- **Link loss and mode changes** are logged and recorded as events; the hover throttle the flight implies
  is estimated from the ``track`` ticks.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.station.mailbox import GatedMailbox
from app.station.mavlink_settings import MavlinkSettings
from app.station.settings import LiveSettings
from app.station.station import Station, StationTick
from core.attitude import AttitudeError, ThrustModel, estimate_hover_throttle, level_attitude, thrust_axis
from core.autopilot import AutopilotStatus
from core.controllers.base import Measurement
from core.model import payload_velocity
from core.scenarios import Scenario
from transports.mavlink_link import MavlinkLink

log = logging.getLogger("swingfree.mavlink")

MAV_CMD_DO_SET_MODE = 176
#: Longest step (s) between two tracking samples that the hover estimate differentiates across.
MAX_HOVER_GAP_S = 0.05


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
        self.hover = live.supervision.hover_thrust
        self.weight = weight
        kind = "quadratic" if settings.thrust_model == "quadratic" else "linear"
        self.model = ThrustModel(kind, live.supervision.hover_thrust, weight)
        self.yaw = live.supervision.yaw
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
        # Differentiate each stretch of tracking on its own: across a gap (a hold, a late sample) the
        # difference quotient is not the acceleration of either side.
        az = np.full(t.size, np.nan)
        cuts = np.flatnonzero(np.diff(t) > MAX_HOVER_GAP_S) + 1
        for lo, hi in itertools.pairwise((0, *cuts.tolist(), t.size)):
            if hi - lo >= 5:
                az[lo:hi] = np.gradient(vz[lo:hi], t[lo:hi])
        ok = np.isfinite(az)
        t, vz, u, b3z, az = t[ok], vz[ok], u[ok], b3z[ok], az[ok]
        if t.size < 50:
            return None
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
        log.info("flight over: asking the autopilot to %s", "disarm" if action == "station" else action)
        if action in ("disarm", "station"):  # station: it has landed the vehicle itself
            self.link.disarm()
        else:
            self.link.set_mode(action)
