"""An autopilot emulator written with pymavlink, with the attitude-lag plant inside, for tests and demos.

It behaves like a PX4 or ArduPilot vehicle as far as swingfree's ground station can tell:

- sends ``HEARTBEAT`` at 1 Hz (``MAV_TYPE_QUADROTOR``, autopilot PX4 or ArduPilot, armed flag, custom mode
  encoded as the real autopilot does), ``ATTITUDE`` at 50 Hz, ``SYS_STATUS`` at 2 Hz (a draining battery);
- obeys ``SET_ATTITUDE_TARGET`` (type_mask must ignore the body rates) only when armed and in OFFBOARD
  (PX4) / GUIDED_NOGPS (ArduPilot); PX4's rule that setpoints must already stream (here: for 1 s) before
  OFFBOARD is accepted is enforced; after 1 s without setpoints it leaves OFFBOARD (PX4, to AUTO.LOITER) or
  holds level (ArduPilot), as COM_OF_LOSS_T / GUID_TIMEOUT would;
- answers ``MAV_CMD_COMPONENT_ARM_DISARM`` and ``MAV_CMD_DO_SET_MODE`` with ``COMMAND_ACK``;
- records forwarded mocap (``VISION_POSITION_ESTIMATE`` / ``ATT_POS_MOCAP``) and GCS heartbeats;
- with a signing key, signs everything and rejects unsigned or badly signed messages.

How the ground station gets the state "through MAVLink alone" (documented in ``core.autopilot``): the quad's
position and velocity in ``LOCAL_POSITION_NED`` (component 1) and the payload's position and velocity in
``ODOMETRY`` (``frame_id = MAV_FRAME_LOCAL_NED``) from component 25 (``MAV_COMP_ID_USER1``, the "payload
tracker"), both at ``state_rate`` Hz (100 by default).

Physics: ``core.plant_attitude.AttitudeLagPlant`` advanced in real time by the elapsed monotonic time, in
steps of at most 50 ms. Disarmed, the vehicle is held at its state (on its stand); armed but not obeying
setpoints it holds level attitude at the hover weight (it drifts, damped by drag).

Run stand-alone: ``python tests/mavlink_emulator.py --url udpout:127.0.0.1:14550 --autopilot px4``, then
``swingfree fly --mavlink udpin:127.0.0.1:14550 --set mavlink.arm=true``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ["MAVLINK20"] = "1"
os.environ.setdefault("MAVLINK_DIALECT", "ardupilotmega")

from pymavlink import mavutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core.attitude import (
    ThrustModel,
    euler_from_quat,
    level_attitude,
    quat_is_valid,
    quat_ned_to_world,
    quat_normalize,
    quat_world_to_ned,
    vector_world_to_ned,
)
from core.cable import CablePlant
from core.model import payload_position, payload_velocity
from core.params import PlantParams
from core.plant_attitude import AttitudeLagPlant, default_limits
from core.plant_attitude_cable import attitude_cable_plant
from core.scenarios import Scenario, case

Vec3 = tuple[float, float, float]

mav: Any = mavutil.mavlink
PAYLOAD_COMPONENT = 25
PX4_OFFBOARD = 6 << 16
PX4_POSCTL = 3 << 16
PX4_LOITER = (4 << 16) | (3 << 24)
PX4_LAND = (4 << 16) | (6 << 24)
AP_STABILIZE, AP_ALT_HOLD, AP_LOITER, AP_LAND, AP_GUIDED_NOGPS = 0, 2, 5, 9, 20


@dataclass
class EmulatorStats:
    """What the emulator saw; read by tests (single writer: the emulator thread)."""

    gcs_heartbeats: list[float] = field(default_factory=list)
    #: (t_recv, time_boot_ms, thrust 0-1, attitude body FLU to world decoded from the NED/FRD quaternion)
    attitude_targets: list[tuple[float, int, float, tuple[float, float, float, float]]] = field(
        default_factory=list
    )
    bad_type_mask: int = 0
    mocap: list[tuple[float, str, tuple[float, ...]]] = field(default_factory=list)
    commands: list[tuple[float, int, int]] = field(default_factory=list)  # (t, command, result)
    timesync_replies: int = 0
    #: For each attitude target: seconds since the last state (LOCAL_POSITION_NED + ODOMETRY) went out.
    state_to_command: list[float] = field(default_factory=list)


class AutopilotEmulator:
    """A simulated PX4/ArduPilot vehicle on a pymavlink connection ``url`` (run in a thread)."""

    def __init__(
        self,
        url: str,
        *,
        autopilot: str = "px4",
        params: PlantParams | None = None,
        q0: tuple[float, ...] | None = None,
        tau: float = 0.05,
        hover_throttle: float = 0.5,
        thrust_kind: str = "linear",
        signing_key: bytes | None = None,
        system_id: int = 1,
        state_rate: float = 100.0,
        attitude_rate: float = 50.0,
        setpoint_timeout: float = 1.0,
        offboard_stream_required: float = 1.0,
        armed: bool = False,
        mode: str | None = None,
        timesync: bool = True,
        floor: Scenario | None = None,
    ) -> None:
        if autopilot not in ("px4", "ardupilot"):
            raise ValueError("autopilot must be px4 or ardupilot")
        sc = floor if floor is not None else case(1)
        self.params = params or sc.plant
        self.autopilot = autopilot
        # ``floor``: a scenario with a floor (``--case floor``): the attitude-lag plant over the hybrid cable,
        # the vehicle on its legs and the payload lying beside it until the station lifts it.
        self.plant: Any = (
            attitude_cable_plant(dataclasses.replace(sc, attitude_tau=tau), default_limits(self.params))
            if floor is not None
            else AttitudeLagPlant(params=self.params, tau=tau, limits=default_limits(self.params))
        )
        hover_weight = (self.params.m_q + self.params.m_p) * self.params.g
        self.thrust_model = ThrustModel(thrust_kind, hover_throttle, hover_weight)  # type: ignore[arg-type]
        start = q0 if q0 is not None else sc.q0
        self.state: Any = self.plant.initial_state(tuple(start), (0.0,) * 5)
        self.url = url
        self.signing_key = signing_key
        self.system_id = system_id
        self.state_period = 1.0 / state_rate
        self.attitude_period = 1.0 / attitude_rate
        self.setpoint_timeout = setpoint_timeout
        self.offboard_stream_required = offboard_stream_required
        self.armed = armed
        self.custom_mode = (
            self._mode_code(mode) if mode else (PX4_POSCTL if autopilot == "px4" else AP_STABILIZE)
        )
        self.timesync = timesync
        self.stats = EmulatorStats()
        self.silent_until = 0.0
        self.battery = 16.8
        self._sp: tuple[tuple[float, float, float, float], float] | None = None  # (q_world, thrust N)
        self._sp_t = -math.inf
        self._stream_since = -math.inf
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = time.monotonic()
        self._conn: Any = None
        self._comp1: Any = None
        self._payload_mav: Any = None
        self._last_state_sent = -math.inf

    # ------------------------------------------------------------------------------------------- setup

    def _mode_code(self, name: str) -> int:
        px4 = {"offboard": PX4_OFFBOARD, "position": PX4_POSCTL, "hold": PX4_LOITER, "land": PX4_LAND}
        ap = {"offboard": AP_GUIDED_NOGPS, "position": AP_LOITER, "hold": AP_LOITER, "land": AP_LAND}
        return (px4 if self.autopilot == "px4" else ap)[name]

    @property
    def offboard(self) -> bool:
        return self.custom_mode == (PX4_OFFBOARD if self.autopilot == "px4" else AP_GUIDED_NOGPS)

    @property
    def mode_name(self) -> str:
        names = {
            PX4_OFFBOARD: "OFFBOARD",
            PX4_POSCTL: "POSCTL",
            PX4_LOITER: "LOITER",
            PX4_LAND: "LAND",
        }
        if self.autopilot == "ardupilot":
            names = {
                AP_GUIDED_NOGPS: "GUIDED_NOGPS",
                AP_STABILIZE: "STABILIZE",
                AP_ALT_HOLD: "ALT_HOLD",
                AP_LOITER: "LOITER",
                AP_LAND: "LAND",
            }
        return names.get(self.custom_mode, str(self.custom_mode))

    def start(self) -> AutopilotEmulator:
        self._conn = mavutil.mavlink_connection(self.url, source_system=self.system_id, source_component=1)
        self._comp1 = self._conn.mav
        # The payload tracker: a second MAVLink sender sharing the socket, as component 25.
        self._payload_mav = mav.MAVLink(self._conn, srcSystem=self.system_id, srcComponent=PAYLOAD_COMPONENT)
        if self.signing_key is not None:
            self._conn.setup_signing(
                self.signing_key, sign_outgoing=True, allow_unsigned_callback=lambda *_: False
            )
            sig = self._payload_mav.signing
            sig.secret_key = self.signing_key
            sig.sign_outgoing = True
            sig.link_id = 1
            sig.timestamp = self._comp1.signing.timestamp
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="autopilot-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._conn is not None:
            self._conn.close()

    def __enter__(self) -> AutopilotEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def go_silent(self, seconds: float) -> None:
        """Send nothing (and drop what arrives) for ``seconds``: a radio dropout."""
        self.silent_until = time.monotonic() + seconds

    # --------------------------------------------------------------------------------------- main loop

    def _run(self) -> None:
        last = time.monotonic()
        next_state = next_att = next_hb = next_sys = last
        while not self._stop.is_set():
            now = time.monotonic()
            silent = now < self.silent_until
            # Advance to now under the setpoint in force, then take new messages: a setpoint acts from its
            # arrival, not from the previous step (that made the vehicle answer up to one step early).
            dt = min(now - last, 0.05)
            last = now
            if dt > 0.0:
                self._step(now, dt)
            self._drain(now, silent)
            if not silent:
                if now >= next_hb:
                    self._heartbeat()
                    if self.timesync:
                        self._comp1.timesync_send(0, int((now - self._t0) * 1e9))
                    next_hb = now + 1.0
                if now >= next_state:
                    self._send_state(now)
                    next_state = max(next_state + self.state_period, now)
                if now >= next_att:
                    self._send_attitude(now)
                    next_att = max(next_att + self.attitude_period, now)
                if now >= next_sys:
                    self._send_sys_status()
                    next_sys = now + 0.5
            # While silent the send deadlines do not advance: wait on the socket instead of spinning.
            wait = 0.005 if silent else min(next_state, next_att) - time.monotonic()
            if wait > 0:
                self._conn.select(min(wait, 0.01))

    def _boot_ms(self, now: float) -> int:
        return int((now - self._t0) * 1000) & 0xFFFFFFFF

    def _drain(self, now: float, silent: bool) -> None:
        for _ in range(200):
            msg = self._conn.recv_msg()
            if msg is None:
                return
            if silent or msg.get_type() == "BAD_DATA":
                continue
            self._handle(msg, now)

    def _handle(self, msg: Any, now: float) -> None:
        kind = msg.get_type()
        s = self.stats
        if kind == "HEARTBEAT" and msg.type == mav.MAV_TYPE_GCS:
            s.gcs_heartbeats.append(now)
        elif kind == "SET_ATTITUDE_TARGET":
            if msg.target_system not in (0, self.system_id):
                return
            if msg.type_mask & 0b111 != 0b111 or msg.type_mask & 128:
                s.bad_type_mask += 1
                return
            q = quat_ned_to_world(tuple(msg.q))
            if not quat_is_valid(q, 1e-2) or not math.isfinite(msg.thrust):
                return
            s.attitude_targets.append((time.monotonic(), msg.time_boot_ms, msg.thrust, q))
            s.state_to_command.append(time.monotonic() - self._last_state_sent)
            if now - self._sp_t > 0.5:
                self._stream_since = now
            self._sp = (quat_normalize(q), self.thrust_model.thrust(msg.thrust))
            self._sp_t = now
        elif kind == "VISION_POSITION_ESTIMATE":
            s.mocap.append((now, kind, (msg.x, msg.y, msg.z, msg.roll, msg.pitch, msg.yaw)))
        elif kind == "ATT_POS_MOCAP":
            s.mocap.append((now, kind, (msg.x, msg.y, msg.z, *msg.q)))
        elif kind == "COMMAND_LONG":
            if msg.target_system in (0, self.system_id):
                self._command(msg, now)
        elif kind == "TIMESYNC" and msg.tc1 != 0:
            s.timesync_replies += 1

    def _command(self, msg: Any, now: float) -> None:
        result = mav.MAV_RESULT_UNSUPPORTED
        if msg.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            result = mav.MAV_RESULT_ACCEPTED
            self.armed = msg.param1 >= 0.5
        elif msg.command == mav.MAV_CMD_DO_SET_MODE:
            if self.autopilot == "px4":
                code = (int(msg.param2) << 16) | (int(msg.param3) << 24 if int(msg.param2) == 4 else 0)
                streaming = (
                    now - self._sp_t < 0.5 and now - self._stream_since >= self.offboard_stream_required
                )
                if code == PX4_OFFBOARD and not streaming:
                    result = mav.MAV_RESULT_TEMPORARILY_REJECTED  # PX4: no offboard signal yet
                elif code in (PX4_OFFBOARD, PX4_POSCTL, PX4_LOITER, PX4_LAND):
                    self.custom_mode, result = code, mav.MAV_RESULT_ACCEPTED
                else:
                    result = mav.MAV_RESULT_DENIED
            else:
                code = int(msg.param2)
                if code in (AP_GUIDED_NOGPS, AP_STABILIZE, AP_ALT_HOLD, AP_LOITER, AP_LAND):
                    self.custom_mode, result = code, mav.MAV_RESULT_ACCEPTED
                else:
                    result = mav.MAV_RESULT_DENIED
        self.stats.commands.append((now, int(msg.command), int(result)))
        self._comp1.command_ack_send(msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())

    # ---------------------------------------------------------------------------------------- physics

    def _step(self, now: float, dt: float) -> None:
        if not self.armed:
            return
        fresh = now - self._sp_t <= self.setpoint_timeout
        if self.offboard and not fresh and self.autopilot == "px4":
            self.custom_mode = PX4_LOITER  # offboard loss failsafe
        if self.offboard and fresh and self._sp is not None:
            q_sp, thrust = self._sp
        else:
            yaw = euler_from_quat(self.state.q)[2]
            q_sp, thrust = level_attitude(yaw), (self.params.m_q + self.params.m_p) * self.params.g
        self.state = self.plant.advance_setpoint(self.state, q_sp, thrust, dt)
        self.battery = max(13.0, self.battery - 2e-4 * dt * self.state.thrust)

    def bodies(self) -> tuple[Vec3, Vec3, Vec3, Vec3]:
        """The quadrotor's and the payload's true positions (m) and velocities (m/s), world frame."""
        if isinstance(self.plant, CablePlant):
            return self.plant.bodies(self.state)  # type: ignore[no-any-return]
        pl = self.state.payload
        quad_p, quad_v = (float(v) for v in pl.q[:3]), (float(v) for v in pl.dq[:3])
        payload_p = tuple(float(v) for v in payload_position(pl.q, self.params))
        payload_v = tuple(float(v) for v in payload_velocity(pl.q, pl.dq, self.params))
        return tuple(quad_p), tuple(quad_v), payload_p, payload_v  # type: ignore[return-value]

    # ---------------------------------------------------------------------------------------- outputs

    def _heartbeat(self) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        ap = mav.MAV_AUTOPILOT_PX4 if self.autopilot == "px4" else mav.MAV_AUTOPILOT_ARDUPILOTMEGA
        state = mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY
        self._comp1.heartbeat_send(mav.MAV_TYPE_QUADROTOR, ap, base, self.custom_mode, state)

    def _send_state(self, now: float) -> None:
        quad_p, quad_v, payload_p, payload_v = self.bodies()
        ms = self._boot_ms(now)
        x, y, z = vector_world_to_ned(quad_p)
        vx, vy, vz = vector_world_to_ned(quad_v)
        self._comp1.local_position_ned_send(ms, x, y, z, vx, vy, vz)
        p = vector_world_to_ned(payload_p)
        v = vector_world_to_ned(payload_v)
        nan21 = [math.nan] * 21
        self._payload_mav.odometry_send(
            int((now - self._t0) * 1e6),
            mav.MAV_FRAME_LOCAL_NED,
            mav.MAV_FRAME_LOCAL_NED,
            p[0], p[1], p[2],
            [1.0, 0.0, 0.0, 0.0],
            v[0], v[1], v[2],
            0.0, 0.0, 0.0,
            nan21, nan21, 0, mav.MAV_ESTIMATOR_TYPE_MOCAP, 100,
        )  # fmt: skip
        self._last_state_sent = time.monotonic()

    def _send_attitude(self, now: float) -> None:
        roll, pitch, yaw = euler_from_quat(quat_world_to_ned(self.state.q))
        self._comp1.attitude_send(self._boot_ms(now), roll, pitch, yaw, 0.0, 0.0, 0.0)

    def _send_sys_status(self) -> None:
        remaining = int(max(0.0, min(100.0, (self.battery - 13.0) / 3.8 * 100.0)))
        self._comp1.sys_status_send(0, 0, 0, 200, int(self.battery * 1000), 1500, remaining, 0, 0, 0, 0, 0, 0)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--url", default="udpout:127.0.0.1:14550", help="pymavlink connection string")
    parser.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    parser.add_argument("--case", type=int, default=1, help="paper case for the start state and plant")
    parser.add_argument("--tau", type=float, default=0.05, help="attitude time constant, s")
    parser.add_argument("--hover-throttle", type=float, default=0.5)
    parser.add_argument("--signing-key", default=None, help="key file (hex, binary or passphrase)")
    parser.add_argument("--duration", type=float, default=math.inf, help="run this long, s")
    args = parser.parse_args(argv)
    key = None
    if args.signing_key:
        from transports.mavlink_signing import load_signing_key

        key = load_signing_key(args.signing_key)
    sc = case(args.case)
    emu = AutopilotEmulator(
        args.url,
        autopilot=args.autopilot,
        params=sc.plant,
        q0=sc.q0,
        tau=args.tau,
        hover_throttle=args.hover_throttle,
        signing_key=key,
    ).start()
    print(f"autopilot emulator ({args.autopilot}) on {args.url}", flush=True)
    end = time.monotonic() + args.duration
    try:
        while time.monotonic() < end:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
