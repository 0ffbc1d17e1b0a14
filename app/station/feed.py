"""The input side of the station: mocap payloads (or samples) in, the controller's ``LoopInput`` out."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from app.station.settings import LiveSettings
from core.controllers.base import Measurement
from core.estimation import MAX_AHEAD_S, EstimatorState, MocapSample, estimation_record, estimator_state_of
from core.kernels import supervision as sv
from core.kernels.jit import FastCall
from core.loop import LoopInput
from transports.codec import DecodeError, decode_mocap

# The gate and the estimator run once per mocap sample: through their compiled entry points, which skip
# numba's argument-type dispatch (a gate call 0.48 us instead of 0.66 back to back).
_P3 = (0.0, 0.0, 1.0)
_gate_sample = FastCall(sv.gate_sample, np.zeros(sv.N_GATE), np.zeros(1), 0, 0.0, _P3, True, _P3, True, 0.0)
_estimator_update = FastCall(
    sv.estimator_update, np.zeros(sv.N_ESTIMATOR), np.zeros(1), 0.0, _P3, _P3, True, 1.0
)
_measurement = FastCall(sv.measurement, np.zeros(sv.N_ESTIMATOR), 0.0, 1.0)

Vec5 = tuple[float, float, float, float, float]
Vec3 = tuple[float, float, float]
NAN3: Vec3 = (math.nan, math.nan, math.nan)
_ZERO5: Vec5 = (0.0, 0.0, 0.0, 0.0, 0.0)
ZERO_MEAS = Measurement(q=_ZERO5, dq=_ZERO5)


def tick_input(
    meas: Measurement | None,
    now: float,
    t: float,
    last_quad: float,
    last_payload: float,
    kill: bool,
    confirm: bool,
    autopilot_ok: bool,
    payload: Vec3 = NAN3,
) -> LoopInput:
    """The ``LoopInput`` of a tick at receiver time ``now`` and loop time ``t`` (s); ages from the receiver
    times (s) of the last sample with the quadrotor / the payload tracked; ``payload`` (m, world) the
    payload's last measured position (NaN: not tracked)."""
    return LoopInput(
        t=t,
        meas=meas if meas is not None else ZERO_MEAS,
        mocap_age=now - last_quad,
        payload_age=now - last_payload,
        kill=kill,
        confirm=confirm,
        autopilot_ok=autopilot_ok,
        payload=payload,
    )


def offer_events(
    offer: Offer, counters: dict[str, int], drops: DropCounter, now: float
) -> list[tuple[str, dict[str, object], str]]:
    """Count one offered sample in ``counters`` (accepted, rejected by reason in ``drops``, the gate's notes)
    and return the events to record with their log lines: a rejection at most once a second per reason, a
    note each time (a payload jump only the first time)."""
    if offer.reason is not None:
        counters["mocap_rejected"] += 1
        n, report = drops.add(offer.reason, now)
        if not report:
            return []
        more = f" [{n} in the last second]" if n > 1 else ""
        details: dict[str, object] = {"reason": offer.reason, "count": n, "example": offer.detail[:120]}
        return [("mocap_rejected", details, f"mocap dropped ({offer.reason}): {offer.detail}{more}")]
    counters["mocap_accepted"] += 1
    events: list[tuple[str, dict[str, object], str]] = []
    for note in offer.notes:
        counters[note] = counters.get(note, 0) + 1
        if note != "payload_jump" or counters[note] == 1:
            events.append(("mocap_" + note, {"seq": offer.seq}, f"mocap: {note} at seq {offer.seq}"))
    return events


class DropCounter:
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
    """The input side of a station on mocap: mocap payloads in, the controller's ``LoopInput`` out.

    Decodes (``transports.codec``), then gates and estimates with the compiled gate and estimator
    (``core.kernels.supervision``, the ones the compiled station flies; ``core.estimation`` is their readable
    reference, held equal by a property test), and keeps the receiver times (s, monotonic) of the last samples with the
    quadrotor and the payload tracked, from which the ages the failsafes read are computed. Used by one
    thread only (the loop's).
    """

    def __init__(self, cable_length: float, settings: LiveSettings) -> None:
        self.cable_length = cable_length
        self.settings = settings
        self._record = estimation_record(settings.supervision.gate, settings.supervision.estimator)
        self._gate = np.zeros(sv.N_GATE)
        sv.gate_fresh(self._gate)
        self._estimate = sv.new_estimator()
        self.last_quad = -math.inf
        self.last_payload = -math.inf
        #: The payload's last accepted position (m, world; NaN when the last sample did not track it).
        self.payload_p: Vec3 = NAN3
        _warm(self._record)

    def offer(self, arrival: float, payload: bytes) -> Offer:
        """Take one payload that arrived at receiver time ``arrival`` (s)."""
        try:
            sample = decode_mocap(payload)
        except DecodeError as exc:
            return Offer(exc.reason, detail=str(exc))
        return self.offer_sample(arrival, sample)

    def offer_sample(self, arrival: float, sample: MocapSample) -> Offer:
        """Take one decoded sample (world frame) that arrived at receiver time ``arrival`` (s)."""
        qx, qy, qz = sample.quad_p
        px, py, pz = sample.payload_p
        quad, payload = (float(qx), float(qy), float(qz)), (float(px), float(py), float(pz))
        payload_in = sample.payload_valid
        verdict, payload_valid, restarted, reanchored, payload_reanchored = _gate_sample(
            self._gate,
            self._record,
            sample.seq,
            sample.t,
            quad,
            sample.quad_valid,
            payload,
            payload_in,
            arrival,
        )
        notes = _NOTES[restarted, reanchored, payload_in and not payload_valid, payload_reanchored]
        if verdict != sv.GATE_ACCEPTED:
            reason = sv.GATE_REASONS[verdict]
            what = {"seq": f"seq {sample.seq} not increasing", "time": "sender time not increasing"}
            return Offer(reason, detail=what.get(reason, "a jump no vehicle can make"))
        e = self._estimate
        cable_changed = False
        if reanchored or payload_reanchored:  # the filters followed the glitch: start them again
            sv.estimator_restart(e, reanchored)
        if sample.quad_valid:
            length_ok = e[sv.ES_LENGTH_OK]
            took_swing = _estimator_update(
                e, self._record, sample.t, quad, payload, payload_valid, self.cable_length
            )
            self.last_quad = arrival
            self.payload_p = payload if payload_valid else NAN3
            if took_swing:
                self.last_payload = arrival
            cable_changed = e[sv.ES_LENGTH_OK] != length_ok
        return Offer(None, seq=sample.seq, notes=notes, cable_changed=cable_changed)

    @property
    def tracking(self) -> bool:
        """A sample with the quadrotor tracked has been accepted."""
        return bool(self._estimate[sv.ES_QUAD_ON])

    @property
    def estimate(self) -> EstimatorState:
        """The estimate after the last accepted sample, as a value."""
        return estimator_state_of(self._estimate)

    @property
    def cable(self) -> tuple[float, bool, bool]:
        """The smoothed measured cable length (m, NaN before the payload was seen), whether it agrees with
        the configured one, and whether the last sample with the payload measured it slack."""
        e = self._estimate
        return float(e[sv.ES_LENGTH]), bool(e[sv.ES_LENGTH_OK]), bool(e[sv.ES_SLACK])

    def measurement(self, now: float) -> Measurement | None:
        """The estimate extrapolated to receiver time ``now`` (s); None before the first sample."""
        seen, q, dq = self.measured(now)
        return Measurement(q=q, dq=dq) if seen else None

    def measured(self, now: float) -> tuple[bool, Vec5, Vec5]:
        """``measurement(now)`` as ``(seen, q, dq)``, without building a ``Measurement``."""
        age = now - self.last_quad
        return _measurement(self._estimate, age if math.isfinite(age) else 0.0, MAX_AHEAD_S)

    def loop_input(
        self, now: float, t: float, kill: bool = False, confirm: bool = False, autopilot_ok: bool = True
    ) -> LoopInput:
        """The input of a tick at receiver time ``now`` and loop time ``t`` (s)."""
        meas = self.measurement(now)
        return tick_input(
            meas, now, t, self.last_quad, self.last_payload, kill, confirm, autopilot_ok, self.payload_p
        )

    def thresholds(self) -> list[float]:
        """Receiver times (s) at which a staleness threshold falls due."""
        s = self.settings.supervision.safety
        return [
            self.last_quad + s.stale_hold_s,
            self.last_quad + s.stale_land_s,
            self.last_payload + s.payload_stale_s,
        ]


#: The gate's notes by (restarted, reanchored, payload marked untracked as a jump, payload re-anchored), in
#: ``GateResult`` order.
_NOTES: dict[tuple[bool, ...], tuple[str, ...]] = {
    flags: tuple(
        n
        for n, on in zip(("restart", "reanchored", "payload_jump", "payload_reanchored"), flags, strict=True)
        if on
    )
    for flags in itertools.product((False, True), repeat=4)
}


def _warm(record: np.ndarray) -> None:
    """Load the compiled gate and estimator (seconds on a first call in a process) on throwaway records,
    so that the first mocap samples are not answered late."""
    gate, est, p = np.zeros(sv.N_GATE), sv.new_estimator(), (0.0, 0.0, 1.0)
    sv.gate_fresh(gate)
    sv.gate_sample(gate, record, 0, 0.0, p, True, (0.0, 0.0, 0.0), True, 0.0)
    sv.estimator_update(est, record, 0.0, p, (0.0, 0.0, 0.0), True, 1.0)
    sv.estimator_restart(est, True)
    sv.measurement(est, 0.0, MAX_AHEAD_S)


class TruthFeed:
    """The input side of a station on a simulated plant without mocap faults: the true state, age zero.

    ``set(now, meas)`` hands it the plant's coordinates at receiver time ``now`` (s) before each tick; the
    ages are the time since then (0 in a tick that follows its ``set``). Same interface as ``MocapFeed``.
    """

    def __init__(self, cable_length: float, settings: LiveSettings) -> None:
        self.cable_length = cable_length
        self.settings = settings
        self.estimate = EstimatorState(length=cable_length)
        self.last_quad = -math.inf
        self.last_payload = -math.inf
        self._meas: Measurement | None = None
        self._payload: Vec3 = NAN3

    @property
    def cable(self) -> tuple[float, bool, bool]:
        """The configured cable length (m) at the start, which the true state agrees with, and not slack."""
        e = self.estimate
        return e.length, e.length_ok, e.slack

    def set(self, now: float, meas: Measurement, payload: Vec3 = NAN3) -> None:
        """The true state at receiver time ``now`` (s), and the payload's true position (m, world)."""
        self._meas = meas
        self._payload = payload
        self.last_quad = self.last_payload = now

    def offer(self, arrival: float, payload: bytes) -> Offer:
        return Offer("source", detail="this station flies a simulated plant: mocap payloads are ignored")

    @property
    def tracking(self) -> bool:
        return self._meas is not None

    def measurement(self, now: float) -> Measurement | None:
        return self._meas

    def measured(self, now: float) -> tuple[bool, Vec5, Vec5]:
        meas = self._meas
        return (False, _ZERO5, _ZERO5) if meas is None else (True, meas.q, meas.dq)

    def loop_input(
        self, now: float, t: float, kill: bool = False, confirm: bool = False, autopilot_ok: bool = True
    ) -> LoopInput:
        meas = self._meas
        return tick_input(
            meas, now, t, self.last_quad, self.last_payload, kill, confirm, autopilot_ok, self._payload
        )

    def thresholds(self) -> list[float]:
        s = self.settings.supervision.safety
        return [self.last_quad + s.stale_hold_s, self.last_quad + s.stale_land_s]


#: The input side of a station: mocap through the estimator, or a simulated plant's true state.
Feed = MocapFeed | TruthFeed
