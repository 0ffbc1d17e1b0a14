"""The MAVLink link to an autopilot (docs/interfaces.md section 5).

The ground station is a GCS (``MAV_TYPE_GCS``, system id 255, component ``MAV_COMP_ID_MISSIONPLANNER``)
speaking MAVLink 2 (``transports.mavlink_protocol``, the only module that imports pymavlink). It

- sends ``HEARTBEAT`` at 1 Hz (its own thread) and answers the autopilot's ``TIMESYNC`` requests;
- sends ``SET_ATTITUDE_TARGET`` (type_mask 7: body rates ignored; NED/FRD quaternion; normalised thrust)
  whenever the control loop calls ``send_attitude_target`` (at the control rate, >= 50 Hz);
- forwards mocap as ``VISION_POSITION_ESTIMATE`` (PX4; EKF2 fuses only this) or ``ATT_POS_MOCAP``
  (ArduPilot), at most ``mocap_rate`` Hz (50 by default; faster calls are dropped, not queued);
- arms and disarms with ``MAV_CMD_COMPONENT_ARM_DISARM`` (kill = forced disarm, param2 21196), switches to
  PX4 ``OFFBOARD`` (``MAV_CMD_DO_SET_MODE``, custom main mode 6) or ArduPilot ``GUIDED_NOGPS`` (mode 20),
  and to a landing mode (PX4 AUTO.LAND, ArduPilot LAND);
- reads what ``transports.mavlink_intake`` decodes: ``HEARTBEAT``, ``ATTITUDE``, ``SYS_STATUS``,
  ``COMMAND_ACK``, and for the measurement "through MAVLink alone" ``LOCAL_POSITION_NED`` (the quadrotor)
  and ``ODOMETRY`` from the payload-tracker component ``core.autopilot.PAYLOAD_COMPONENT_ID`` (the payload);
- counts 2 s without an autopilot heartbeat as link loss (``AutopilotStatus.link_ok``), and recovers by
  itself when heartbeats return.

With a signing key (``transports.mavlink_signing.load_signing_key``: a file of 64 hex digits, 32 raw bytes,
or a passphrase hashed with SHA-256 as MAVProxy's ``signing setup`` does) outgoing messages are signed and
every unsigned or badly signed incoming message is rejected and counted.

Threads: a receiver thread and a heartbeat thread. They only drop values into the mailbox (under one lock);
the control loop reads snapshots (``status()``, ``bodies()``) and sends from its own thread. ``on_sample``,
if given, is called in the receiver thread with each quadrotor sample paired with the payload sample of the
same cycle (``core.autopilot.pair_quad``); it must only hand the value on (e.g. into the loop's mailbox). One I/O lock
serialises parsing and sending inside pymavlink (sequence numbers and signing timestamps are shared).
Nothing here raises into the loop for bad data or a dead link: bad messages are dropped and counted.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from core.attitude import (
    euler_from_quat,
    quat_is_valid,
    quat_normalize,
    quat_world_to_ned,
    vector_world_to_ned,
)
from core.autopilot import (
    LINK_TIMEOUT,
    PAYLOAD_COMPONENT_ID,
    AutopilotStatus,
    BodySample,
    Paired,
    is_offboard,
    link_ok,
)
from transports.mavlink_intake import MavlinkIntake
from transports.mavlink_protocol import (
    ARDUPILOT_MODE,
    AUTOPILOTS,
    FORCE_DISARM_MAGIC,
    PX4_MAIN_MODE,
    PX4_SUB_MODE,
    TYPE_MASK_ATTITUDE_THRUST,
    MavlinkLinkError,
    mav,
    mavutil,
)

log = logging.getLogger("swingfree.mavlink")


class MavlinkLink:
    """A MAVLink 2 connection from the ground station to one autopilot.

    ``url`` is a pymavlink connection string (``udpin:0.0.0.0:14550``, ``udpout:192.168.1.10:14555``,
    ``tcp:127.0.0.1:5760``, ``/dev/ttyACM0,921600``...). ``autopilot`` ``auto`` decides between PX4 and
    ArduPilot from the first heartbeat. ``clock`` is injectable for tests (monotonic seconds).
    """

    def __init__(
        self,
        url: str,
        *,
        autopilot: str = "auto",
        source_system: int = 255,
        source_component: int = mav.MAV_COMP_ID_MISSIONPLANNER,
        target_system: int | None = None,
        signing_key: bytes | None = None,
        link_id: int = 0,
        heartbeat_period: float = 1.0,
        link_timeout: float = LINK_TIMEOUT,
        mocap_rate: float = 50.0,
        payload_component: int = PAYLOAD_COMPONENT_ID,
        on_sample: Callable[[Paired], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if autopilot not in AUTOPILOTS:
            raise MavlinkLinkError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {autopilot!r}")
        if signing_key is not None and len(signing_key) != 32:
            raise MavlinkLinkError("a MAVLink signing key has 32 bytes")
        self.url = url
        self.autopilot_setting = autopilot
        self.source_system = source_system
        self.source_component = source_component
        self.signing_key = signing_key
        self.link_id = link_id
        self.heartbeat_period = heartbeat_period
        self.link_timeout = link_timeout
        self.mocap_period = 1.0 / mocap_rate if mocap_rate > 0 else math.inf
        self.payload_component = payload_component
        self.clock = clock
        self._intake = MavlinkIntake(
            autopilot=autopilot,
            target_system=target_system,
            payload_component=payload_component,
            on_sample=on_sample,
            on_timesync=self._answer_timesync,
            clock=clock,
        )
        self._conn: Any = None
        self._io = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._t0 = clock()
        self._last_mocap = -math.inf
        self._commanded: tuple[tuple[float, float, float, float], float] | None = None
        self._commands_sent = 0
        self._mocap_sent = 0
        self._mocap_dropped = 0
        self._heartbeats_sent = 0
        self._last_send_t: float | None = None

    # ---------------------------------------------------------------------------------------- lifetime

    def start(self) -> MavlinkLink:
        """Open the connection and start the receiver and heartbeat threads."""
        try:
            self._conn = mavutil.mavlink_connection(
                self.url,
                source_system=self.source_system,
                source_component=self.source_component,
                autoreconnect=True,
            )
        except Exception as exc:  # pymavlink raises anything from OSError to ValueError on a bad URL
            raise MavlinkLinkError(f"cannot open MAVLink connection {self.url!r}: {exc}") from None
        if self.signing_key is not None:
            self._conn.setup_signing(
                self.signing_key,
                sign_outgoing=True,
                allow_unsigned_callback=lambda _mav, _msg_id: False,
                link_id=self.link_id,
            )
        self._t0 = self.clock()
        self._stop.clear()
        for name, target in (("mavlink-rx", self._rx_loop), ("mavlink-heartbeat", self._heartbeat_loop)):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)
        return self

    def close(self) -> None:
        """Stop the threads and close the connection (idempotent)."""
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        self._threads.clear()
        if self._conn is not None:
            with self._io, contextlib.suppress(OSError):
                self._conn.close()
            self._conn = None

    def __enter__(self) -> MavlinkLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------------------------- threads

    def _rx_loop(self) -> None:
        while not self._stop.is_set():
            conn = self._conn
            if conn is None:
                return
            try:
                with self._io:
                    msg = conn.recv_msg()
            except Exception as exc:  # a corrupt datagram or a closed socket must not kill the thread
                self._intake.count_bad(f"receive error: {exc}")
                self._stop.wait(0.01)
                continue
            if msg is None:
                try:
                    conn.select(0.02)
                except Exception:
                    self._stop.wait(0.02)
                continue
            try:
                self._intake.handle(msg)
            except Exception as exc:  # a message with values we cannot use
                self._intake.count_bad(f"bad {msg.get_type()}: {exc}")

    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            self._send(
                lambda m: m.heartbeat_send(
                    mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE
                )
            )
            self._heartbeats_sent += 1
            self._stop.wait(self.heartbeat_period)

    def _send(self, fn: Callable[[Any], None]) -> bool:
        conn = self._conn
        if conn is None:
            return False
        try:
            with self._io:
                fn(conn.mav)
            return True
        except Exception as exc:  # a dead socket: logged, the loop carries on
            log.warning("MAVLink send failed: %s", exc)
            return False

    def _answer_timesync(self, now: float, ts1: int) -> None:
        """Answer a ``TIMESYNC`` request received at ``now`` (s) with our clock in ns (receiver thread)."""
        now_ns = int((now - self._t0) * 1e9)
        self._send(lambda m: m.timesync_send(now_ns, ts1))

    # ------------------------------------------------------------------------------------------ reading

    def status(self) -> AutopilotStatus:
        """A snapshot of what the link knows now (thread-safe; never raises)."""
        now = self.clock()
        b = self._intake.snapshot()
        signing = self._conn.mav.signing if self._conn is not None else None
        rejected = signing.reject_count if signing is not None else 0
        cmd = self._commanded
        return AutopilotStatus(
            t=now,
            connected=b.first_heartbeat is not None,
            link_ok=link_ok(b.last_heartbeat, now, self.link_timeout),
            heartbeat_age=None if b.last_heartbeat is None else now - b.last_heartbeat,
            autopilot=b.autopilot,
            system_id=b.target_system,
            armed=b.armed,
            mode=b.mode,
            offboard=is_offboard(b.autopilot, b.mode),
            battery_voltage=b.battery_voltage,
            battery_remaining=b.battery_remaining,
            attitude=b.attitude,
            attitude_age=None if b.attitude_t is None else now - b.attitude_t,
            commanded_q=None if cmd is None else cmd[0],
            commanded_thrust=None if cmd is None else cmd[1],
            commands_sent=self._commands_sent,
            heartbeats_received=b.heartbeats,
            rejected=rejected,
            signing=self.signing_key is not None,
            last_ack=b.last_ack,
        )

    def link_ok(self) -> bool:
        """An autopilot heartbeat arrived within the link timeout (thread-safe, cheap: the failsafe input)."""
        last = self._intake.snapshot().last_heartbeat
        return link_ok(last, self.clock(), self.link_timeout)

    def bodies(self) -> tuple[BodySample | None, BodySample | None]:
        """The latest quadrotor (``LOCAL_POSITION_NED``) and payload (``ODOMETRY``) samples, world frame."""
        b = self._intake.snapshot()
        return b.quad, b.payload

    def counters(self) -> dict[str, int]:
        """Message counters for benchmarks and the dashboard."""
        bad = self._intake.snapshot().bad_messages
        return {
            "commands_sent": self._commands_sent,
            "heartbeats_sent": self._heartbeats_sent,
            "mocap_sent": self._mocap_sent,
            "mocap_dropped": self._mocap_dropped,
            "bad_messages": bad,
            "heartbeats_received": self._intake.box.heartbeats,
        }

    def ack_since(self, command: int, since: float) -> int | None:
        """The result of the last ``COMMAND_ACK`` for ``command`` received after ``since`` (s), or None."""
        acks = self._intake.snapshot().acks
        for cmd, result, t in reversed(acks):
            if cmd == command and t >= since:
                return result
        return None

    def wait_heartbeat(self, timeout: float) -> bool:
        """Block up to ``timeout`` s (wall time) for the first autopilot heartbeat."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self._intake.box.first_heartbeat is not None:
                return True
            time.sleep(0.02)
        return self._intake.box.first_heartbeat is not None

    def time_boot_ms(self) -> int:
        """Milliseconds since the link started (our ``time_boot_ms``), wrapping at 2^32."""
        return int((self.clock() - self._t0) * 1000.0) & 0xFFFFFFFF

    # ----------------------------------------------------------------------------------------- commands

    def _target(self) -> tuple[int, int] | None:
        b = self._intake.box
        if b.target_system is None:
            return None
        return b.target_system, b.target_component

    def send_attitude_target(self, q_world: Sequence[float], thrust: float) -> bool:
        """Send ``SET_ATTITUDE_TARGET``: attitude ``q_world`` (body FLU to world) and normalised ``thrust``.

        Converted to the NED/FRD quaternion here. A non-finite or non-unit quaternion or a non-finite
        thrust is refused (logged, returns False): no NaN ever goes out. Returns False before the
        autopilot's first heartbeat (no target yet).
        """
        target = self._target()
        if target is None:
            return False
        if not quat_is_valid(q_world, tol=1e-2) or not math.isfinite(thrust):
            log.warning("refusing to send a non-finite attitude target q=%s thrust=%s", q_world, thrust)
            return False
        q = quat_normalize(q_world)
        q_ned = [float(c) for c in quat_world_to_ned(q)]
        u = min(1.0, max(0.0, float(thrust)))
        boot_ms = self.time_boot_ms()
        ok = self._send(
            lambda m: m.set_attitude_target_send(
                boot_ms, target[0], target[1], TYPE_MASK_ATTITUDE_THRUST, q_ned, 0.0, 0.0, 0.0, u
            )
        )
        if ok:
            self._commanded = (q, u)
            self._commands_sent += 1
            self._last_send_t = self.clock()
        return ok

    def send_mocap(self, p_world: Sequence[float], q_world: Sequence[float], t: float | None = None) -> bool:
        """Forward one mocap pose of the quadrotor (world frame, m; body FLU to world) to the autopilot.

        PX4 gets ``VISION_POSITION_ESTIMATE``, ArduPilot ``ATT_POS_MOCAP``; ``t`` is the sample time on this
        link's clock (s, default now). Calls faster than ``mocap_rate`` are dropped (returns False).
        """
        target = self._target()
        now = self.clock()
        if target is None:
            return False
        if now - self._last_mocap < self.mocap_period * 0.98:
            self._mocap_dropped += 1
            return False
        if (
            len(p_world) != 3
            or not all(math.isfinite(c) for c in p_world)
            or not quat_is_valid(q_world, 1e-2)
        ):
            log.warning("refusing to forward a non-finite mocap pose")
            return False
        x, y, z = vector_world_to_ned(p_world)
        q_ned = quat_world_to_ned(quat_normalize(q_world))
        usec = int(((now if t is None else t) - self._t0) * 1e6)
        cov = [math.nan] + [0.0] * 20  # "unknown": the autopilot uses its own noise parameters
        if self._intake.box.autopilot == "ardupilot":
            ok = self._send(lambda m: m.att_pos_mocap_send(usec, [float(c) for c in q_ned], x, y, z, cov))
        else:
            roll, pitch, yaw = euler_from_quat(q_ned)
            ok = self._send(lambda m: m.vision_position_estimate_send(usec, x, y, z, roll, pitch, yaw, cov))
        if ok:
            self._last_mocap = now
            self._mocap_sent += 1
        return ok

    def _command(self, command: int, *params: float) -> float | None:
        target = self._target()
        if target is None:
            return None
        p = [*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        sent_at = self.clock()
        ok = self._send(lambda m: m.command_long_send(target[0], target[1], command, 0, *p))
        return sent_at if ok else None

    def arm(self) -> float | None:
        """Request arming; returns the send time (for ``ack_since``) or None if nothing could be sent."""
        return self._command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0)

    def disarm(self, force: bool = False) -> float | None:
        """Request disarming (``force``: also in flight, i.e. kill the motors)."""
        return self._command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0, FORCE_DISARM_MAGIC if force else 0.0)

    def kill(self) -> float | None:
        """Stop the motors now, in the air or not (forced disarm)."""
        log.warning("KILL: forced disarm requested")
        return self.disarm(force=True)

    def request_message_interval(self, message_id: int, rate_hz: float) -> float | None:
        """Ask the autopilot to stream ``message_id`` at ``rate_hz`` (``MAV_CMD_SET_MESSAGE_INTERVAL``)."""
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return self._command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, float(message_id), interval_us)

    def set_mode(self, name: str) -> float | None:
        """Request ``offboard`` (PX4 OFFBOARD / ArduPilot GUIDED_NOGPS), ``land``, ``hold`` or ``position``."""
        family = self._intake.box.autopilot if self.autopilot_setting == "auto" else self.autopilot_setting
        flag = float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if family == "ardupilot":
            if name not in ARDUPILOT_MODE:
                raise MavlinkLinkError(f"unknown mode {name!r}")
            return self._command(mav.MAV_CMD_DO_SET_MODE, flag, float(ARDUPILOT_MODE[name]))
        if name not in PX4_MAIN_MODE:
            raise MavlinkLinkError(f"unknown mode {name!r}")
        return self._command(
            mav.MAV_CMD_DO_SET_MODE, flag, float(PX4_MAIN_MODE[name]), float(PX4_SUB_MODE[name])
        )
