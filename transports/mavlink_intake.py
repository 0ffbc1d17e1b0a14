"""What the MAVLink receiver thread learns from the autopilot, decoded into one immutable ``LinkMailbox``.

``MavlinkIntake.handle`` takes each message the link receives: the autopilot's ``HEARTBEAT`` (the first one
picks the target system unless it is fixed; other GCSs and peripherals are ignored), ``ATTITUDE``,
``SYS_STATUS``, ``COMMAND_ACK``, and for the measurement "through MAVLink alone" ``LOCAL_POSITION_NED`` (the
quadrotor) and ``ODOMETRY`` from the payload-tracker component (the payload; see ``core.autopilot``), both
converted from NED to the world frame and paired by cycle (``core.autopilot.pair_quad``). A ``TIMESYNC``
request is handed to ``on_timesync`` for the link to answer. Bad messages are dropped and counted.

Only the receiver thread writes; the mailbox is replaced as a whole under one lock, and readers take a
snapshot (``snapshot()``) or the latest reference (``box``).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from core.attitude import quat_from_euler, quat_is_valid, quat_ned_to_world
from core.autopilot import BodyPairing, BodySample, Paired, pair_payload, pair_quad
from transports.mavlink_protocol import autopilot_family, body_from_ned, enum_name, mav, mavutil

log = logging.getLogger("swingfree.mavlink")


@dataclass(frozen=True, slots=True)
class LinkMailbox:
    """Everything the receiver thread learns; replaced as a whole under the lock, read as a snapshot.

    Times (``first_heartbeat``, ``last_heartbeat``, ``attitude_t``, the third item of each ack) are on the
    link's clock (s); ``attitude`` is body FLU to world; ``battery_voltage`` in V, ``battery_remaining`` in %.
    """

    first_heartbeat: float | None = None
    last_heartbeat: float | None = None
    heartbeats: int = 0
    target_system: int | None = None
    target_component: int = 1
    autopilot: str = "unknown"
    armed: bool = False
    mode: str = ""
    battery_voltage: float | None = None
    battery_remaining: float | None = None
    attitude: tuple[float, float, float, float] | None = None
    attitude_t: float | None = None
    quad: BodySample | None = None
    payload: BodySample | None = None
    last_ack: str | None = None
    acks: tuple[tuple[int, int, float], ...] = ()
    bad_messages: int = 0


class MavlinkIntake:
    """Decodes the autopilot's messages into the ``LinkMailbox`` (called in the link's receiver thread).

    ``autopilot``: ``auto`` (the family from the heartbeat), ``px4`` or ``ardupilot``; ``target_system``: the
    only system to listen to, or None for the first autopilot heard; ``on_sample`` gets each paired
    quadrotor/payload sample and must only hand it on; ``on_timesync(now, ts1)`` answers a ``TIMESYNC``
    request received at ``now`` (s on ``clock``).
    """

    def __init__(
        self,
        *,
        autopilot: str,
        target_system: int | None,
        payload_component: int,
        on_sample: Callable[[Paired], None] | None,
        on_timesync: Callable[[float, int], None],
        clock: Callable[[], float],
    ) -> None:
        self.autopilot_setting = autopilot
        self.payload_component = payload_component
        self.on_sample = on_sample
        self.on_timesync = on_timesync
        self.clock = clock
        self._fixed_target = target_system
        self._pairing = BodyPairing()
        self._lock = threading.Lock()
        self._box = LinkMailbox(target_system=target_system)

    @property
    def box(self) -> LinkMailbox:
        """The latest mailbox, without the lock (one reference, always replaced whole)."""
        return self._box

    def snapshot(self) -> LinkMailbox:
        """The latest mailbox, taken under the lock."""
        with self._lock:
            return self._box

    def count_bad(self, why: str) -> None:
        with self._lock:
            self._box = replace(self._box, bad_messages=self._box.bad_messages + 1)
        log.debug("dropped MAVLink data: %s", why)

    def handle(self, msg: Any) -> None:
        """Take one received message into the mailbox (raises on values it cannot use: the caller counts)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if "signature" in str(getattr(msg, "reason", "")).lower():
                return  # counted by pymavlink's signing state
            self.count_bad(str(getattr(msg, "reason", "bad data")))
            return
        now = self.clock()
        src_sys, src_comp = msg.get_srcSystem(), msg.get_srcComponent()
        if kind == "TIMESYNC":
            if msg.tc1 == 0:  # a request: the link answers with its clock in ns
                self.on_timesync(now, int(msg.ts1))
            return
        if kind == "HEARTBEAT":
            self._on_heartbeat(msg, now, src_sys, src_comp)
            return
        box = self._box
        if box.target_system is None or src_sys != box.target_system:
            return
        if kind == "ATTITUDE":
            q = quat_ned_to_world(quat_from_euler(msg.roll, msg.pitch, msg.yaw))
            if quat_is_valid(q):
                self._update(attitude=q, attitude_t=now)
        elif kind == "SYS_STATUS":
            volts = msg.voltage_battery / 1000.0 if msg.voltage_battery not in (0, 65535) else None
            rem = float(msg.battery_remaining) if msg.battery_remaining >= 0 else None
            self._update(battery_voltage=volts, battery_remaining=rem)
        elif kind == "LOCAL_POSITION_NED" and src_comp != self.payload_component:
            body = body_from_ned(now, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
            if body is not None:
                self._update(quad=body)
                self._pairing, out = pair_quad(self._pairing, msg.time_boot_ms / 1000.0, body)
                self._emit(out)
        elif kind == "ODOMETRY" and src_comp == self.payload_component:
            if msg.frame_id != mav.MAV_FRAME_LOCAL_NED:
                self.count_bad(f"payload ODOMETRY in frame {msg.frame_id}, expected MAV_FRAME_LOCAL_NED")
                return
            body = body_from_ned(now, (msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz))
            if body is not None:
                self._update(payload=body)
                self._pairing, out = pair_payload(self._pairing, msg.time_usec / 1e6, body)
                self._emit(out)
        elif kind == "COMMAND_ACK":
            text = f"{enum_name('MAV_CMD', msg.command)}: {enum_name('MAV_RESULT', msg.result)}"
            acks = (*box.acks[-15:], (int(msg.command), int(msg.result), now))
            self._update(last_ack=text, acks=acks)

    def _emit(self, paired: Paired | None) -> None:
        if paired is not None and self.on_sample is not None:
            self.on_sample(paired)

    def _on_heartbeat(self, msg: Any, now: float, src_sys: int, src_comp: int) -> None:
        if msg.type == mav.MAV_TYPE_GCS or msg.autopilot == mav.MAV_AUTOPILOT_INVALID:
            return  # another GCS (MAVProxy, QGroundControl) or a peripheral
        box = self._box
        if box.target_system is None:
            if self._fixed_target is not None and src_sys != self._fixed_target:
                return
            box = replace(box, target_system=src_sys, target_component=src_comp)
        elif src_sys != box.target_system or src_comp != box.target_component:
            return
        family = (
            autopilot_family(msg.autopilot) if self.autopilot_setting == "auto" else self.autopilot_setting
        )
        try:
            mode = mavutil.mode_string_v10(msg)
        except Exception:
            mode = ""
        with self._lock:
            self._box = replace(
                self._box,
                target_system=box.target_system,
                target_component=box.target_component,
                first_heartbeat=self._box.first_heartbeat or now,
                last_heartbeat=now,
                heartbeats=self._box.heartbeats + 1,
                autopilot=family,
                armed=bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED),
                mode=str(mode),
            )

    def _update(self, **changes: Any) -> None:
        with self._lock:
            self._box = replace(self._box, **changes)
