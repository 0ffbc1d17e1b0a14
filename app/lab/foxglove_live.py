"""Foxglove, live (issue 26): a running station seen and tuned from Foxglove (``serve --foxglove``, ``fly
--foxglove``), through ``transports.foxglove_link.FoxgloveLink``.

``FoxgloveLive`` is the link's handler and its publisher. It watches one ``app.station.station.Station`` at a
time (``attach``: the live vehicle's, ``fly``'s, or each flight's on the simulated plant's session):

- **The loop's cost.** ``attach`` chains a ``TickTap`` (``app.lab.foxglove_station``, with the controls
  of ``fly`` and the operator gate) onto the station's ``on_tick``. In the loop's thread
  the tap only stores the latest ``StationTick`` (immutable) and, at most every ``1 / state_hz`` s of the
  loop's clock, appends it to a bounded deque: a comparison, a reference store, an append (well under a
  microsecond). Everything else runs in the ``foxglove`` publisher thread at ``scene_hz`` (30-60 Hz, nice
  10), and only what a client subscribes to is built (``benchmarks/foxglove_tick.py`` measures the loop's
  tick time with and without a client).
- **What it publishes.** Per cycle: the ``state`` messages of the decimated ticks, the scene and ``/tf`` of
  the latest tick (``transports.foxglove_scene.SceneFrame``: the quadrotor at the measured ``q``, oriented by
  the commanded attitude; the payload where the cable puts it, or where the view sees it while the cable
  is slack; a trail of the last ``TRAIL_S`` s), only while a client subscribes; the events of the flight's
  record (``FlightRecorder.events``) and the station's notices as ``foxglove.Log``. At ``VIEW_HZ``: the gains
  in force (parameter values published again when they change), the last gain decision (published as a
  status message) and, with no flight in the air, the vehicle as the dashboard shows it.
- **Timestamps** (ns since the Unix epoch): the station's loop clock anchored to the wall clock at the
  station's first tick: live, the wall clock of each tick; on the simulated plant the flight's own time
  (ahead of the wall at 2x or as fast as possible). A tick's ``state`` and scene carry the same stamp.
- **The operator rule.** The ``OperatorGate`` of the dashboard (the same token); Foxglove client ``k`` is gate
  client ``-1 - k``, apart from viser's (>= 0). A client signs in by setting ``swingfree.operator_token``.
  Gains go through ``controls.set_gains(changes, source="foxglove")`` (the ``web.ports.Operator`` port of
  ``serve``; for ``fly`` the station's own request, after the same barrier check as the dashboard's), so the
  gain guard predicts and may refuse them as any other change.

Units: SI, world frame z up; times in s unless named ``_ns``.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from app.lab.foxglove_station import (
    STATE_HZ,
    Controls,
    StationControls,
    TickTap,
    chain,
    foxglove_gate,
    gate_id,
    is_loopback,
)
from app.station.station import Station, StationTick
from core.attitude import attitude_from_force
from core.gain_sets import GainDecision
from core.model import payload_position
from core.params import Gains, ParameterError, PlantParams
from transports.foxglove_link import ACTIONS, TOKEN_PARAMETER, Answer, FoxgloveLink
from transports.foxglove_scene import SceneFrame, state_message
from web.operator_gate import OperatorGate
from web.ports import SessionView

log = logging.getLogger("swingfree.foxglove")

Vec3 = tuple[float, float, float]
NAN3: Vec3 = (math.nan, math.nan, math.nan)
#: Scene frames per second of wall time (30-60).
SCENE_HZ = 50.0
#: How often the view (gains, decisions, notices) is read, Hz.
VIEW_HZ = 10.0
#: Seconds of quadrotor positions in the trail.
TRAIL_S = 2.0
#: Without a new tick for this long (s), the scene shows the view's vehicle at ``VIEW_HZ`` instead.
STILL_AFTER_S = 0.5
#: The publisher thread's nice value (the loop's ticks come first on a busy machine).
PUBLISHER_NICE = 10


@dataclass(eq=False)
class _Watched:
    """One attached station, its tap, its stamps' anchor (ns) and how far its record's events were sent."""

    station: Station
    tap: TickTap
    trail: collections.deque[Vec3]  # the quadrotor's recent positions (m), oldest first
    anchor_ns: int | None = None
    recorder: Any = None
    events_sent: int = 0
    flight_offset: float = math.nan  # loop time minus flight time, s (from a recorded tick)


class FoxgloveLive:
    """The Foxglove side of a running station (see the module docstring); ``start`` serves, ``close`` stops.

    ``vehicle``: the topics' segment; ``gate``: the operator rule; ``controls``: where requests go (None: the
    attached station, ``StationControls``); ``view``: the station's ``SessionView`` (``serve``: gains,
    decisions, notices, the plant, the floor; None: read from the attached station and its scenario);
    ``ground_z``: the floor (m, world z) to draw when the scenario has none (``[live] ground_z`` live);
    ``actions``: the services offered (``transports.foxglove_link.ACTIONS``).
    """

    def __init__(
        self,
        vehicle: str,
        gate: OperatorGate,
        *,
        controls: Controls | None = None,
        view: Callable[[], SessionView] | None = None,
        actions: Sequence[str] = ("kill", "land", "confirm"),
        ground_z: float | None = None,
        scene_hz: float = SCENE_HZ,
        state_hz: float = STATE_HZ,
        clock: Callable[[], int] = time.time_ns,
    ) -> None:
        if not 30.0 <= scene_hz <= 60.0 or not 0.0 < state_hz <= 200.0:
            raise ValueError("scene_hz must be in [30, 60] Hz and state_hz in (0, 200] Hz")
        self.vehicle = vehicle
        self.gate = gate
        self._own: StationControls | None = None
        if controls is None:
            controls = self._own = StationControls()
        self._controls: Controls = controls
        self._view = view
        self._actions = tuple(actions)
        self._ground_z = ground_z
        self._scene_hz, self._state_hz = scene_hz, state_hz
        self._clock = clock
        self._lock = threading.Lock()
        self._watched: list[_Watched] = []  # under _lock: appended by attach, trimmed by the publisher
        self._link: FoxgloveLink | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        # The publisher thread's state.
        self._last_stamp = 0
        self._shown: StationTick | None = None
        self._last_new_tick = -math.inf  # monotonic s: when the scene last had a new tick
        self._next_view = 0.0
        self._snap: SessionView | None = view() if view is not None else None
        self._published: Gains | None = self._snap.gains if self._snap is not None else None
        self._decision: GainDecision | None = self._decision_now()
        self._message_seq = self._snap.message_seq if self._snap is not None else 0
        self.frames = 0
        self.states = 0

    # ------------------------------------------------------------------------------------ lifetime
    def start(self, host: str, port: int) -> FoxgloveLive:
        """Serve on ``host:port`` (``FoxgloveServeError``, one line, if it cannot) and start publishing."""
        self._link = FoxgloveLink(host, port, self.vehicle, self, self._actions)
        self._thread = threading.Thread(target=self._run, name="foxglove", daemon=True)
        self._thread.start()
        return self

    @property
    def port(self) -> int:
        assert self._link is not None
        return self._link.port

    def close(self) -> None:
        """Stop publishing and serving (the station is not touched)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        if self._link is not None:
            self._link.close()

    def attach(self, station: Station) -> None:
        """Watch ``station`` from now on (any thread, before its first tick or while it runs)."""
        tap = TickTap(self._state_hz)
        trail: collections.deque[Vec3] = collections.deque(maxlen=max(2, round(TRAIL_S * self._scene_hz)))
        with self._lock:
            self._watched.append(_Watched(station, tap, trail))
        if self._own is not None:
            self._own.station = station
        station.on_tick = chain(station.on_tick, tap.on_tick)

    # ------------------------------------------------------------------- the link's handler (any thread)
    def gains(self) -> Gains:
        """The gains in force: the view's (read at ``VIEW_HZ``), else the attached station's (the paper's
        before one is attached)."""
        snap = self._snap
        if snap is not None:
            return snap.gains
        with self._lock:
            station = self._watched[-1].station if self._watched else None
        return station.loop_state.gains if station is not None else Gains()

    def operator_mode(self) -> bool:
        return self.gate.required

    def is_operator(self, client: int) -> bool:
        return self.gate.allows(gate_id(client))

    def sign_in(self, client: int, token: str) -> bool:
        return self.gate.authenticate(gate_id(client), token)

    def refused(self, client: int, action: str) -> str:
        self.gate.refuse(gate_id(client), f"foxglove {action}")
        return (
            f"client {client}: refused: {action}: a viewer cannot fly (set {TOKEN_PARAMETER} to the operator "
            "token first)"
        )

    def set_gains(self, changes: Mapping[str, float]) -> Answer:
        try:
            self._controls.set_gains(dict(changes), source="foxglove")
        except ParameterError as exc:
            return Answer(False, f"refused: {exc}")
        asked = ", ".join(f"{k}={v:g}" for k, v in changes.items())
        return Answer(True, f"gain change asked: {asked} (the gain guard predicts it before it applies)")

    def act(self, action: str) -> Answer:
        if action not in self._actions:
            return Answer(False, f"refused: unknown action {action!r}")
        how: Any = self._controls
        method = {"start": "start_flight", "stop": "stop_flight"}.get(action, action)
        try:
            getattr(how, method)()
        except ParameterError as exc:
            return Answer(False, f"refused: {exc}")
        return Answer(True, f"{action} asked")

    # ------------------------------------------------------------------------ the publisher thread
    def _run(self) -> None:
        with contextlib.suppress(OSError, AttributeError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), PUBLISHER_NICE)
        period = 1.0 / self._scene_hz
        next_cycle = time.monotonic()
        while not self._stop.is_set():
            next_cycle += period
            wait = next_cycle - time.monotonic()
            if wait < -period:  # far behind (a suspended machine): start again from now
                next_cycle, wait = time.monotonic(), 0.0
            if wait > 0 and self._stop.wait(wait):
                return
            self.cycle()

    def cycle(self) -> None:
        """One publishing cycle: the view (at ``VIEW_HZ``), the ``state`` messages and events, the scene."""
        parts = [self._publish_states, self._publish_scene]
        if time.monotonic() >= self._next_view:
            self._next_view = time.monotonic() + 1.0 / VIEW_HZ
            parts.insert(0, self._publish_view)
        for part in parts:
            link = self._link
            if link is None:
                return
            with self._lock:
                watched = list(self._watched)
            try:
                part(link, self._clock(), watched)
            except Exception:  # never silently, never the end of the publisher
                log.exception("foxglove: publishing failed")

    def _publish_view(self, link: FoxgloveLink, now_ns: int, watched: list[_Watched]) -> None:
        self._read_view(link, now_ns, watched[-1] if watched else None)
        snap = self._snap
        ticking = time.monotonic() - self._last_new_tick < STILL_AFTER_S
        if snap is not None and not ticking and link.wants_scene():
            self._still_frame(link, snap, now_ns)

    def _still_frame(self, link: FoxgloveLink, snap: SessionView, now_ns: int) -> None:
        """No station ticking (``serve`` on the simulated plant between flights): the vehicle as the dashboard
        shows it (on its stand, or where the last flight ended), at ``VIEW_HZ`` and the wall clock."""
        q = snap.q
        attitude = attitude_from_force(snap.force, yaw=0.0).q if any(snap.force) else None
        stamp = max(now_ns, self._last_stamp + 1)
        self._last_stamp = stamp
        frame = SceneFrame(
            stamp, self.vehicle, (q[0], q[1], q[2]), attitude, snap.payload, snap.cable_slack, snap.target,
            snap.force, (), snap.ground_z,
        )  # fmt: skip
        link.publish_frame(frame)
        self.frames += 1

    def _publish_states(self, link: FoxgloveLink, now_ns: int, watched: list[_Watched]) -> None:
        """The ``state`` messages of the decimated ticks and the new events, of every watched station."""
        wants = link.wants_state()
        for w in watched:
            for tick in w.tap.drain():
                if math.isfinite(tick.t):
                    w.flight_offset = tick.cmd.t - tick.t
                stamp = self._stamp(w, tick.cmd.t, now_ns)
                if wants:
                    link.publish_state(self._state(tick), stamp)
                    self.states += 1
            self._events(link, w, now_ns)
        if len(watched) > 1:  # older stations: drained and their events sent; their flights are over
            with self._lock:
                self._watched = [w for w in self._watched if w not in watched[:-1]]

    def _publish_scene(self, link: FoxgloveLink, now_ns: int, watched: list[_Watched]) -> None:
        """The scene and ``/tf`` of the newest station's latest tick (built only for a subscriber)."""
        if not watched:
            return
        newest = watched[-1]
        tick = newest.tap.latest
        if tick is None or tick is self._shown:
            return
        self._shown = tick
        self._last_new_tick = time.monotonic()
        stamp = self._stamp(newest, tick.cmd.t, now_ns)
        quad: Vec3 = (tick.meas.q[0], tick.meas.q[1], tick.meas.q[2])
        newest.trail.append(quad)
        if link.wants_scene():
            link.publish_frame(self._frame(newest, tick, stamp, quad))
            self.frames += 1

    def _stamp(self, w: _Watched, t_loop: float, now_ns: int) -> int:
        """The stamp (ns) of loop time ``t_loop`` (s) of ``w``'s station: anchored at its first tick seen."""
        loop_ns = round(t_loop * 1e9)
        if w.anchor_ns is None:
            w.anchor_ns = max(now_ns, self._last_stamp + 1) - loop_ns
        stamp = w.anchor_ns + loop_ns
        self._last_stamp = max(self._last_stamp, stamp)
        return stamp

    def _state(self, tick: StationTick) -> dict[str, Any]:
        est = tick.estimates
        out = tick.output
        return state_message(
            tick.t, tick.meas.q, tick.meas.dq, tick.target, out.control.force, est.m_p_hat, out.mode, out.leg,
            t_loop=tick.cmd.t, reason=out.reason, cx_hat=est.c_x_hat, cy_hat=est.c_y_hat, cz_hat=est.c_z_hat,
            thrust=tick.cmd.thrust, mocap_age=tick.mocap_age, slack=tick.cable_slack,
        )  # fmt: skip

    def _frame(self, w: _Watched, tick: StationTick, stamp: int, quad: Vec3) -> SceneFrame:
        snap = self._snap
        sc = w.station.scenario
        plant: PlantParams = snap.plant if snap is not None and snap.plant is not None else sc.plant
        slack = tick.cable_slack or (snap is not None and snap.phase == "flying" and snap.cable_slack)
        payload: Vec3 = NAN3
        if slack and snap is not None and all(map(math.isfinite, snap.payload)):
            payload = snap.payload  # the simulated plant's payload, or where mocap sees it
        elif all(map(math.isfinite, tick.meas.q)):
            p = payload_position(tick.meas.q, plant)
            payload = (float(p[0]), float(p[1]), float(p[2]))
        force = tick.cmd.force
        attitude = tick.output.attitude
        if attitude is None:  # the paper's model: the thrust axis along the force, yaw 0 (as the dashboard)
            attitude = attitude_from_force(force, yaw=0.0).q
        if snap is not None:
            ground_z = snap.ground_z
        else:
            ground_z = sc.ground_z if sc.ground_z is not None else self._ground_z
        return SceneFrame(
            stamp, self.vehicle, quad, attitude, payload, slack, tick.target, force, tuple(w.trail), ground_z
        )

    def _decision_now(self) -> GainDecision | None:
        if self._snap is not None:
            return self._snap.gain_decision
        with self._lock:
            return self._watched[-1].station.gain_decision if self._watched else None

    def _read_view(self, link: FoxgloveLink, now_ns: int, newest: _Watched | None) -> None:
        """The gains in force, the last gain decision and the station's notices (``VIEW_HZ``)."""
        if self._view is not None:
            snap = self._snap = self._view()
            gains, decision = snap.gains, snap.gain_decision
            if snap.message_seq != self._message_seq:
                self._message_seq = snap.message_seq
                if snap.message:
                    link.publish_event(now_ns, "notice", {"text": snap.message})
        elif newest is not None:
            gains, decision = newest.station.loop_state.gains, newest.station.gain_decision
        else:
            return
        if gains != self._published:
            self._published = gains
            link.publish_gains(gains)
        if decision is not self._decision and decision is not None:  # a new decision (a new value)
            self._decision = decision
            changes = ", ".join(f"{k}={v:g}" for k, v in decision.changes.items()) or "no values"
            why = f": {decision.reason}" if decision.reason else ""
            level = "warning" if decision.outcome in ("refused", "reverted") else "info"
            link.status(
                f"gain change {decision.seq} ({decision.source}: {changes}): {decision.outcome}{why}", level
            )

    def _events(self, link: FoxgloveLink, w: _Watched, now_ns: int) -> None:
        """The new events of ``w``'s flight record, each at its flight time's stamp."""
        rec = w.station.recorder
        if rec is not None and rec is not w.recorder:
            w.recorder, w.events_sent = rec, 0
        if w.recorder is None:
            return
        events = w.recorder.events
        new = events[w.events_sent :]
        w.events_sent += len(new)
        for ev in new:
            t = ev.get("t", math.nan)
            known = isinstance(t, float | int) and math.isfinite(t) and math.isfinite(w.flight_offset)
            stamp = self._stamp(w, float(t) + w.flight_offset, now_ns) if known else now_ns
            link.publish_event(stamp, str(ev.get("kind", "event")), ev.get("details") or {})


def serve_foxglove(
    session: Any, host: str, port: int, vehicle: str, gate: OperatorGate, ground_z: float | None = None
) -> FoxgloveLive:
    """``serve --foxglove``: the server on ``host:port`` over the ground station's operator port
    ``session`` (``Session`` or ``LiveStation``): every action of ``ACTIONS``, requests through the port,
    the view from its snapshots. ``FoxgloveServeError`` (one line) when it cannot listen."""
    live = FoxgloveLive(
        vehicle, gate, controls=session, view=session.snapshot, actions=ACTIONS, ground_z=ground_z
    )
    live.start(host, port)
    loop = getattr(session, "loop", None)
    if isinstance(loop, Station):  # a live vehicle: one station for the whole session
        live.attach(loop)
    else:  # the simulated plant: each flight's station as it starts
        session.on_station = live.attach
    return live


__all__ = [
    "ACTIONS",
    "FoxgloveLive",
    "StationControls",
    "TickTap",
    "foxglove_gate",
    "gate_id",
    "is_loopback",
    "serve_foxglove",
]
