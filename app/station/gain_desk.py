"""The station's gain desk: every gain change through the guard, the watch after it, the sets and history.

A mixin of ``app.station.station.Station``. Every source of a change (the dashboard's sliders, number boxes,
files and sets, ``gains/set`` over zenoh, *Apply suggested*) reaches ``_apply_gains`` in the loop's thread.
There the values are checked against their ranges, and the change with the station's state now (estimate,
the law's estimates, target, remaining time) becomes a ``GuardJob``. The guard (``core.gain_guard``)
predicts it: in the ``GuardWorker`` thread when the station runs in real time (``run()``, or a paced
dashboard session: ``guard_async``), so the loop never waits for it; in the loop's thread when the station
is driven in simulated time (``fly``), so a flight is the same whatever the machine's speed. The verdict
comes back through the mailbox (``gains_checked``): applied and watched (``core.gain_watch``) for
``[live] gain_watch_s``, or refused. A refused change, a revert and a confirmation are events in the log
(``gain_refused``, ``gain_revert``, ``gain_confirmed``), ``GainDecision`` values for the dashboard, and
``gains/result`` messages over zenoh. Previews (``preview_gains``) are predictions that never apply.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import itertools
import json
import logging
import math
import os
import threading
import time
import tomllib
from collections.abc import Callable, Mapping
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from core.gain_guard import FlightNow, GainPrediction, GuardConfig, predict_change
from core.gain_sets import (
    LAST_GOOD,
    STORABLE,
    GainDecision,
    GainHistory,
    GainPreview,
    initial_sets,
    note_change,
    note_leg,
    with_set,
)
from core.gain_watch import GainWatch, default_bounds, measured, start_watch, watch_step
from core.mission import Leg
from core.params import GAIN_NAMES, Gains, ParameterError, with_values
from core.scenarios import Scenario, apply_overrides
from transports.codec import encode_gains

if TYPE_CHECKING:
    from app.station.ticks import StationTick

log = logging.getLogger("swingfree.live")

#: The shipped tuned gains (``swingfree tune``): the ``tuned`` gain set from the first ``make run``.
TUNED_GAINS_FILE = Path(__file__).resolve().parents[2] / "docs" / "tuned-gains.toml"
#: The nice value of the guard's thread (its predictions yield the cores to the loop on a busy machine).
GUARD_NICE = 10
#: The local requests the desk handles (``StationRequests`` posts them).
GAIN_REQUESTS: tuple[str, ...] = ("gains", "gains_checked", "gain_set", "store_set", "file_set")


def tuned_gains(path: Path = TUNED_GAINS_FILE) -> dict[str, float] | None:
    """The ``[gains]`` of the shipped tuned gains file, None if it is missing or unreadable."""
    try:
        table = tomllib.loads(path.read_text()).get("gains", {})
        return {k: float(v) for k, v in table.items() if k in GAIN_NAMES}
    except (OSError, tomllib.TOMLDecodeError, TypeError, ValueError):
        return None


def warm_guard(sc: Scenario) -> None:
    """Load the guard's compiled kernels now (a 2 ms prediction), so that the first change a station is
    asked for is judged in tens of ms, not after the kernels load from the cache (tenths of a s)."""
    now = FlightNow((*sc.target, 0.0, 0.0), (0.0,) * 5, (0.0,) * 4, sc.target, 0.002, True)  # type: ignore[arg-type]
    cfg = GuardConfig(step_s=0.002, remaining_min_s=0.002, remaining_max_s=0.002, watch_s=0.001)
    with contextlib.suppress(ParameterError):
        predict_change(dataclasses.replace(sc, mission=None), "adaptive", now, sc.gains, sc.gains, cfg)


def belief_scenario(sc: Scenario, overrides: tuple[tuple[str, object], ...]) -> Scenario:
    """The scenario the guard believes in: ``sc`` with the ``[live] gain_belief`` file's values (its
    ``[plant]`` and ``[scenario]`` tables, as ``swingfree identify`` writes them)."""
    return apply_overrides(sc, dict(overrides)) if overrides else sc


@dataclass(frozen=True, slots=True)
class GuardJob:
    """One prediction to fly: the change ``changes`` asked by ``source`` (decision ``seq``), the gains in
    force when asked (``base``) and the ``proposed`` ones, the station's state then (``now``) at loop time
    ``t_loop`` (s); ``preview``: predict only; ``asked``: ``time.perf_counter()`` when asked (s)."""

    seq: int
    source: str
    changes: Mapping[str, float]
    base: Gains
    proposed: Gains
    now: FlightNow
    t_loop: float
    preview: bool
    asked: float


Done = Callable[[GuardJob, GainPrediction | None, str], None]


class GuardWorker:
    """One daemon thread flying the guard's predictions: changes in the order asked, previews the latest
    only (a dragged slider asks faster than the engine answers). ``predict`` raises nothing it cannot
    explain: an exception becomes the job's one-line error."""

    def __init__(self, predict: Callable[[GuardJob], GainPrediction]) -> None:
        self._predict = predict
        self._changes: collections.deque[tuple[GuardJob, Done]] = collections.deque()
        self._preview: tuple[GuardJob, Done] | None = None
        self._wake = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="gain-guard", daemon=True)
        self._thread.start()

    def submit(self, job: GuardJob, done: Done) -> None:
        with self._wake:
            if job.preview:
                self._preview = (job, done)
            else:
                self._changes.append((job, done))
            self._wake.notify()

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify()

    def _run(self) -> None:
        # Below the loop's priority: on a busy machine the loop's ticks come first, the guard takes what is
        # left (a thread may always lower its own priority; where it cannot, it runs as it is).
        with contextlib.suppress(OSError, AttributeError):
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), GUARD_NICE)
        while True:
            with self._wake:
                while not self._closed and not self._changes and self._preview is None:
                    self._wake.wait()
                if self._closed:
                    return
                if self._changes:
                    job, done = self._changes.popleft()
                else:
                    assert self._preview is not None
                    (job, done), self._preview = self._preview, None
            try:
                prediction, error = self._predict(job), ""
            except Exception as exc:  # the operator gets one line, the loop goes on
                log.exception("gain guard: the prediction failed")
                prediction, error = None, f"the prediction failed: {exc}"
            done(job, prediction, error)


class GainDesk:
    """The gain half of the station (the module docstring). Attributes read from any thread (each an
    immutable value swapped whole): ``gain_decision``, ``gain_preview``, ``gain_history``, ``gain_sets``."""

    # Provided by Station.
    scenario: Any
    controller_name: str
    settings: Any
    mailbox: Any
    counters: dict[str, int]
    latest: StationTick | None
    gains_payload: bytes
    _loop: Any
    _clock: Callable[[], float]
    _origin: float
    _flight_t0: float | None
    _running: bool
    _event: Callable[..., None]

    def _init_gain_desk(self) -> None:
        if self.settings.gain_guard and self.controller_name == "adaptive":
            warm_guard(self.scenario)
        #: The scenario the guard predicts on: the configured one, or ``[live] gain_belief`` (an identified
        #: plant) applied to it.
        self.belief = belief_scenario(self.scenario, self.settings.gain_belief)
        self.gain_decision: GainDecision | None = None
        self.gain_preview: GainPreview | None = None
        self.gain_history = note_change(GainHistory(), math.nan, self._loop.gains, "start", "applied")
        self.gain_sets = initial_sets(tuned_gains(), self._loop.gains)
        #: Predict changes in the worker thread even when driven tick by tick (a paced dashboard session).
        self.guard_async = False
        #: Where ``gains/result`` messages go (the zenoh port sets it), None: nowhere.
        self.publish_gain_result: Callable[[bytes], None] | None = None
        self._gain_seq = 0
        self._preview_seq = itertools.count(1)
        self._gain_watch: GainWatch | None = None
        self._guard_worker: GuardWorker | None = None
        self._history_leg = 0

    # ------------------------------------------------------------------------------------------------
    # Any thread.
    def preview_gains(self, changes: Mapping[str, float]) -> Future[GainPreview]:
        """Predict a change without applying it; the answer is also ``gain_preview`` (the latest wins)."""
        seq = next(self._preview_seq)
        done: Future[GainPreview] = Future()
        base = self._loop.gains
        try:
            proposed = with_values(base, dict(changes))
        except ParameterError as exc:
            preview = GainPreview(seq, dict(changes), None, str(exc), 0.0)
            self.gain_preview = preview
            done.set_result(preview)
            return done
        job = self._job(seq, "preview", changes, base, proposed, preview=True)

        def answer(job: GuardJob, prediction: GainPrediction | None, error: str) -> None:
            preview = GainPreview(
                job.seq, dict(job.changes), prediction, error, time.perf_counter() - job.asked
            )
            current = self.gain_preview
            if current is None or current.seq <= preview.seq:
                self.gain_preview = preview
            done.set_result(preview)

        self._worker().submit(job, answer)
        return done

    def apply_gain_set(self, name: str) -> None:
        """Switch to the named gain set (``gain_sets``) through the guard."""
        self.mailbox.put_local(("gain_set", name))

    def store_gain_set(self, name: str) -> None:
        """Store the gains in force as set ``A`` or ``B``."""
        self.mailbox.put_local(("store_set", name))

    def add_gain_file(self, name: str, gains: Mapping[str, float]) -> None:
        """Keep a loaded gains file as the set ``file:<name>`` (a partial map over the paper's gains)."""
        self.mailbox.put_local(("file_set", (name, dict(gains))))

    def close_guard(self) -> None:
        """Stop the guard's worker thread (if one was started)."""
        if self._guard_worker is not None:
            self._guard_worker.close()

    # ------------------------------------------------------------------------------------------------
    # The loop's thread.
    def _gain_request(self, request: str, value: Any) -> None:
        if request == "gains":
            changes, source = value if isinstance(value, tuple) else (value, "local")
            self._apply_gains(changes, source)
        elif request == "gains_checked":
            self._gains_checked(*value)
        elif request == "gain_set":
            chosen = self.gain_sets.sets.get(value)
            if chosen is None:
                self._refuse(self._next_seq(), f"set:{value}", {}, f"no gain set {value!r}", None)
            else:
                self._apply_gains(chosen, f"set:{value}")
        elif request == "store_set":
            if value not in STORABLE:
                log.warning("gain set %r cannot be stored (only %s)", value, " or ".join(STORABLE))
            else:
                self.gain_sets = with_set(self.gain_sets, value, self._loop.gains)
        elif request == "file_set":
            name, gains = value
            try:
                full = with_values(Gains(), gains)
            except ParameterError as exc:
                log.warning("gains file %s not kept as a set: %s", name, exc)
            else:
                self.gain_sets = with_set(self.gain_sets, f"file:{name}", full)

    def _next_seq(self) -> int:
        self._gain_seq += 1
        return self._gain_seq

    def _apply_gains(self, changes: Mapping[str, object], source: str) -> None:
        seq = self._next_seq()
        try:
            proposed = with_values(self._loop.gains, dict(changes))
        except ParameterError as exc:
            self._reject_gains(str(exc))
            self._decide(GainDecision(seq, source, _floats(changes), "refused", str(exc), self._t_flight()))
            return
        if proposed == self._loop.gains:  # nothing to predict: said so, so that whoever asked hears back
            self._decide(
                GainDecision(seq, source, _floats(changes), "applied", "no change", self._t_flight())
            )
            return
        if not (self.settings.gain_guard and self.controller_name == "adaptive"):
            self._set_gains(proposed, seq, source, _floats(changes), None, None)
            return
        job = self._job(seq, source, _floats(changes), self._loop.gains, proposed, preview=False)
        if self.guard_async or self._running:
            self._worker().submit(job, self._post_checked)
        else:  # simulated time: the verdict at once, the same on any machine
            self._gains_checked(job, self._predict(job), "")

    def _post_checked(self, job: GuardJob, prediction: GainPrediction | None, error: str) -> None:
        self.mailbox.put_local(("gains_checked", (job, prediction, error)))

    def _gains_checked(self, job: GuardJob, prediction: GainPrediction | None, error: str) -> None:
        if prediction is None or prediction.refused is not None:
            reason = error or (prediction.refused if prediction is not None else "no prediction")
            self._refuse(job.seq, job.source, job.changes, reason or "", prediction)
            return
        if self._loop.gains != job.base:  # the gains changed while this was predicted: predict it again
            try:
                proposed = with_values(self._loop.gains, dict(job.changes))
            except ParameterError as exc:
                self._refuse(job.seq, job.source, job.changes, str(exc), None)
                return
            again = self._job(job.seq, job.source, job.changes, self._loop.gains, proposed, preview=False)
            self._worker().submit(again, self._post_checked)
            return
        self._set_gains(job.proposed, job.seq, job.source, job.changes, prediction, job)

    def _set_gains(
        self,
        gains: Gains,
        seq: int,
        source: str,
        changes: Mapping[str, float],
        prediction: GainPrediction | None,
        job: GuardJob | None,
    ) -> None:
        previous = self._loop.gains
        self._loop = dataclasses.replace(self._loop, gains=gains)
        self.gains_payload = encode_gains(gains)
        self.counters["gains_changes"] += 1
        log.info("gains changed (%s): %s", source, ", ".join(f"{k}={getattr(gains, k):g}" for k in changes))
        t = self._t_flight()
        self._decide(GainDecision(seq, source, changes, "applied", "", t, prediction))
        self.gain_history = note_change(self.gain_history, t, gains, source, "applied")
        tick = self.latest
        watch_s = self.settings.gain_watch_s
        if prediction is None or prediction.watch is None or job is None or tick is None or watch_s <= 0:
            return
        if tick.output.mode != "track":
            return
        energy = measured(tick.meas.q, tick.meas.dq, tick.target, tick.output.force, self.belief.plant)[0]
        bounds = default_bounds(self.belief.plant)
        t_loop = self._clock() - self._origin
        self._gain_watch = start_watch(
            job.t_loop, t_loop, watch_s, previous, gains, prediction.watch, energy, bounds, seq
        )

    def _watch_gains(self, tick: StationTick, t_loop: float) -> None:
        """After each tick: the watch of the last change (revert or confirm) and the legs flown."""
        leg = tick.output.leg
        if leg != self._history_leg:
            self._history_leg = leg
            self.gain_history = note_leg(self.gain_history, leg)
        w = self._gain_watch
        if w is None:
            return
        if tick.output.mode != "track":  # an operator action or a failsafe: the watch has no verdict
            self._gain_watch = None
            log.info("gain watch ended without a verdict: the station left track for %s", tick.output.mode)
            return
        else:
            values = measured(tick.meas.q, tick.meas.dq, tick.target, tick.output.force, self.belief.plant)
            self._gain_watch, reason = watch_step(w, t_loop, values)
        decision = self.gain_decision
        changes = decision.changes if decision is not None and decision.seq == w.seq else {}
        source = decision.source if decision is not None and decision.seq == w.seq else ""
        t = self._t_flight()
        if reason is not None:
            self._loop = dataclasses.replace(self._loop, gains=w.previous)
            self.gains_payload = encode_gains(w.previous)
            self.counters["gains_reverted"] += 1
            log.warning("gains reverted: %s", reason)
            self._event("gain_revert", {"seq": w.seq, "reason": reason, "changes": dict(changes)})
            self._decide(GainDecision(w.seq, source, changes, "reverted", reason, t))
            self.gain_history = note_change(self.gain_history, t, w.previous, "revert", "reverted")
        elif self._gain_watch is None:
            self.gain_sets = with_set(self.gain_sets, LAST_GOOD, w.applied)
            self._event("gain_confirmed", {"seq": w.seq, "changes": dict(changes)})
            self._decide(GainDecision(w.seq, source, changes, "confirmed", "", t))

    def _refuse(
        self,
        seq: int,
        source: str,
        changes: Mapping[str, float],
        reason: str,
        prediction: GainPrediction | None,
    ) -> None:
        self.counters["gains_refused"] += 1
        log.warning("gain change refused (%s): %s", source, reason)
        self._event(
            "gain_refused", {"seq": seq, "source": source, "changes": dict(changes), "reason": reason}
        )
        self._decide(GainDecision(seq, source, changes, "refused", reason, self._t_flight(), prediction))

    def _reject_gains(self, why: str) -> None:
        self.counters["gains_rejected"] += 1
        log.warning("gains/set rejected: %s", why)
        self._event("gains_rejected", {"error": why})

    def _decide(self, decision: GainDecision) -> None:
        self.gain_decision = decision
        if self.publish_gain_result is not None:
            self.publish_gain_result(json.dumps(_clean(decision.message())).encode())

    # ------------------------------------------------------------------------------------------------
    def _t_flight(self) -> float:
        if self._flight_t0 is None:
            return math.nan
        return self._clock() - self._origin - self._flight_t0

    def _worker(self) -> GuardWorker:
        if self._guard_worker is None:
            self._guard_worker = GuardWorker(self._predict)
        return self._guard_worker

    def _predict(self, job: GuardJob) -> GainPrediction:
        cfg = self.settings.guard_config()
        return predict_change(self.belief, self.controller_name, job.now, job.base, job.proposed, cfg)

    def _job(
        self, seq: int, source: str, changes: Mapping[str, Any], base: Gains, proposed: Gains, preview: bool
    ) -> GuardJob:
        """The change with the station's state now (read from immutable values: any thread)."""
        tick, loop, sc = self.latest, self._loop, self.belief
        target = tuple(float(v) for v in loop.target)
        q: tuple[float, ...] = (*target, 0.0, 0.0)
        dq: tuple[float, ...] = (0.0,) * 5
        est = (0.0, 0.0, 0.0, 0.0)
        airborne, remaining = False, sc.duration
        if tick is not None:
            mq, mdq = tuple(tick.meas.q), tuple(tick.meas.dq)
            e = tick.estimates
            est = tuple(v if math.isfinite(v) else 0.0 for v in (e.m_p_hat, e.c_x_hat, e.c_y_hat, e.c_z_hat))
            finite = all(math.isfinite(v) for v in (*mq, *mdq))
            airborne = tick.output.mode == "track" and finite
            if finite:
                q, dq = mq, mdq
            if math.isfinite(tick.t):
                remaining = sc.duration - tick.t
        t_loop = self._clock() - self._origin
        phases, mission = loop.phases, self.scenario.mission
        if phases is not None and phases.leg > 0:  # a mission's leg: what is left of its hold
            legs = phases.legs if phases.legs is not None else getattr(mission, "legs", ())
            if phases.leg <= len(legs):
                leg = cast(Leg, legs[phases.leg - 1])
                remaining = leg.hold_s - (t_loop - phases.leg_since)
        now = FlightNow(q, dq, est, target, remaining, airborne)  # type: ignore[arg-type]
        return GuardJob(
            seq, source, _floats(changes), base, proposed, now, t_loop, preview, time.perf_counter()
        )


def _floats(changes: Mapping[str, Any]) -> dict[str, float]:
    out = {}
    for k, v in changes.items():
        try:
            out[str(k)] = float(v)
        except (TypeError, ValueError):
            out[str(k)] = math.nan
    return out


def _clean(value: Any) -> Any:
    """JSON-ready: non-finite numbers become null (docs/interfaces.md section 4)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value
