"""The input side of the station: mocap payloads (or samples) in, the controller's ``LoopInput`` out."""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.station.settings import LiveSettings
from core.controllers.base import Measurement
from core.estimation import EstimatorState, GateState, MocapSample, estimator_update, gate_sample, measurement
from core.loop import LoopInput
from transports.codec import DecodeError, decode_mocap

ZERO_MEAS = Measurement(q=(0.0, 0.0, 0.0, 0.0, 0.0), dq=(0.0, 0.0, 0.0, 0.0, 0.0))


def tick_input(
    meas: Measurement | None,
    now: float,
    t: float,
    last_quad: float,
    last_payload: float,
    kill: bool,
    confirm: bool,
    autopilot_ok: bool,
) -> LoopInput:
    """The ``LoopInput`` of a tick at receiver time ``now`` and loop time ``t`` (s); ages from the receiver
    times (s) of the last sample with the quadrotor / the payload tracked."""
    return LoopInput(
        t=t,
        meas=meas if meas is not None else ZERO_MEAS,
        mocap_age=now - last_quad,
        payload_age=now - last_payload,
        kill=kill,
        confirm=confirm,
        autopilot_ok=autopilot_ok,
    )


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
        return self.offer_sample(arrival, sample)

    def offer_sample(self, arrival: float, sample: MocapSample) -> Offer:
        """Take one decoded sample (world frame) that arrived at receiver time ``arrival`` (s)."""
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
        return tick_input(meas, now, t, self.last_quad, self.last_payload, kill, confirm, autopilot_ok)

    def thresholds(self) -> list[float]:
        """Receiver times (s) at which a staleness threshold falls due."""
        s = self.settings.safety
        return [
            self.last_quad + s.stale_hold_s,
            self.last_quad + s.stale_land_s,
            self.last_payload + s.payload_stale_s,
        ]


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

    def set(self, now: float, meas: Measurement) -> None:
        self._meas = meas
        self.last_quad = self.last_payload = now

    def offer(self, arrival: float, payload: bytes) -> Offer:
        return Offer("source", detail="this station flies a simulated plant: mocap payloads are ignored")

    @property
    def tracking(self) -> bool:
        return self._meas is not None

    def measurement(self, now: float) -> Measurement | None:
        return self._meas

    def loop_input(
        self, now: float, t: float, kill: bool = False, confirm: bool = False, autopilot_ok: bool = True
    ) -> LoopInput:
        meas = self._meas
        return tick_input(meas, now, t, self.last_quad, self.last_payload, kill, confirm, autopilot_ok)

    def thresholds(self) -> list[float]:
        s = self.settings.safety
        return [self.last_quad + s.stale_hold_s, self.last_quad + s.stale_land_s]


#: The input side of a station: mocap through the estimator, or a simulated plant's true state.
Feed = MocapFeed | TruthFeed
