"""What the dashboard shows of a live station: the ``Snapshot`` built from the loop's latest ``StationTick``
and the operator side's state, and where mocap sees the vehicle while the mocap gate is still closed.

Pure functions of the values handed in (``app.station.live_station.LiveStation.snapshot`` gathers them).
Units: SI, world frame z up; times in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.station.ticks import StationTick
from app.station.views import FlightSummary, Snapshot
from core.autopilot import AutopilotStatus
from core.estimation import swing_angles
from core.model import Vec5, payload_position
from core.params import Gains, PlantParams
from core.scenarios import Scenario
from transports.codec import DecodeError, decode_mocap

Vec3 = tuple[float, float, float]
NAN3: Vec3 = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class LiveFacts:
    """The live station's side of a snapshot, read at one instant.

    ``scenario`` / ``controller`` the flight prepared; ``flying``: Start pressed and the record not yet
    ended; ``flight_number`` the flight being (or last) recorded, ``flight_count`` flights started;
    ``ever_flown`` a flight has ended; ``start_q`` the recorded flight's measured start (m, None before its
    first sample); ``start_gains`` the gains at Start; ``last`` / ``previous`` the saved flights, ``saving``
    how many are being written; ``message`` the operator's last notice, numbered by ``message_seq``.
    Loop-thread figures: ``plant`` the controller's model, ``source`` the logs' source, ``tick_ms`` the
    median and 99th percentile tick time (ms), ``rate_hz`` ticks per wall second, ``recorded`` ticks of the
    current record, ``gains_seq``, ``t_shown`` the last recorded flight time (s), ``autopilot`` the MAVLink
    link's status (None without one).
    """

    scenario: Scenario
    controller: str
    flying: bool
    flight_number: int
    flight_count: int
    ever_flown: bool
    start_q: Vec3 | None
    start_gains: Gains
    last: FlightSummary | None
    previous: FlightSummary | None
    saving: int
    message: str
    message_seq: int
    plant: PlantParams
    source: str
    tick_ms: tuple[float, float]
    rate_hz: float
    recorded: int
    gains_seq: int
    t_shown: float
    autopilot: AutopilotStatus | None


def mocap_preview(item: tuple[float, bytes] | None) -> tuple[Vec5, Vec3] | None:
    """Where the latest mocap payload ``item`` (arrival s, bytes) sees the vehicle: ``(q, payload
    position)``; None without one, or when it does not decode or the quadrotor is not tracked."""
    if item is None:
        return None
    try:
        s = decode_mocap(item[1])
    except DecodeError:
        return None
    if not s.quad_valid:
        return None
    p = s.quad_p
    swing = swing_angles(p, s.payload_p) if s.payload_valid else None
    gx, gy = (swing[0], swing[1]) if swing is not None else (0.0, 0.0)
    return (p[0], p[1], p[2], gx, gy), s.payload_p if s.payload_valid else NAN3


def live_snapshot(tick: StationTick | None, facts: LiveFacts, preview: tuple[Vec5, Vec3] | None) -> Snapshot:
    """The dashboard's view: the loop's latest ``tick`` (None before the first) with the station's
    ``facts``; ``preview`` (``mocap_preview``) places the vehicle while mocap does not track it in a tick."""
    sc, f = facts.scenario, facts
    zero5: Vec5 = (0.0, 0.0, 0.0, 0.0, 0.0)
    q, dq, payload = zero5, zero5, NAN3
    tracked = tick is not None and math.isfinite(tick.mocap_age)
    if tick is not None and tracked:
        q, dq = tick.meas.q, tick.meas.dq
        p = payload_position(q, f.plant)
        payload = (float(p[0]), float(p[1]), float(p[2]))
    elif preview is not None:
        q, payload = preview
    recording = tick is not None and tick.recorded
    start = f.start_q if f.start_q is not None else (q[0], q[1], q[2])
    target = tick.target if tick is not None else sc.target
    return Snapshot(
        phase="flying" if f.flying else ("finished" if f.ever_flown else "ready"),
        mode=tick.output.mode if tick is not None else "idle",
        reason=tick.output.reason if tick is not None else "",
        source=f.source,
        scenario=sc.name,
        scenario_notes=sc.notes,
        controller=f.controller,
        speed="real time",
        flight=f.flight_number if recording or f.ever_flown else f.flight_count,
        t=f.t_shown if (recording or f.ever_flown) else 0.0,
        duration=sc.duration,
        q=q,
        dq=dq,
        force=tick.cmd.force if tick is not None else (0.0, 0.0, 0.0),
        target=target,
        start=start,
        payload=payload,
        initial_error=(start[0] - target[0], start[1] - target[1], start[2] - target[2]),
        plant=None,
        gains=tick.gains if tick is not None else sc.gains,
        gains_seq=f.gains_seq,
        start_gains=f.start_gains,
        mp_hat=tick.estimates.m_p_hat if tick is not None else math.nan,
        control_rate_hz=f.rate_hz,
        sim_rate=1.0 if tick is not None else 0.0,
        tick_p50_ms=f.tick_ms[0],
        tick_p99_ms=f.tick_ms[1],
        recording=recording,
        recorded_ticks=f.recorded if recording else 0,
        saving=f.saving,
        last=f.last,
        previous=f.previous,
        message=f.message,
        message_seq=f.message_seq,
        autopilot=f.autopilot,
        # The estimator's reading of the measured quad-payload distance; the tension is not measured.
        cable_slack=tick is not None and tracked and tick.cable_slack,
    )
