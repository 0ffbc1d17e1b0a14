"""The dashboard session's gains: previews, guarded changes, gain sets, history and *Suggest gains*.

While a flight is in the air every change and preview goes to its station's gain desk
(``app.station.gain_desk``: the guard, the watch, the sets), and what the dashboard shows comes from there.
On the ground the session keeps the next flight's gains itself, and a change is judged by the same guard
on the step and the linearised closed loop (nothing flies yet). The sets and the history carry from one
flight to the next. *Suggest gains* (``app.batch.suggest``) runs in a worker thread on the last saved
flight; *Apply suggested* goes through the guard like any change. Loop thread only, except where a method
says otherwise. Units: SI; times in s.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.station.gain_desk import GuardJob, GuardWorker, belief_scenario, tuned_gains
from app.station.settings import LiveSettings
from app.station.station import Station
from core.gain_guard import AT_REST, FlightNow, GainPrediction, predict_change
from core.gain_sets import (
    LAST_GOOD,
    STORABLE,
    GainDecision,
    GainHistory,
    GainPreview,
    GainSets,
    Suggestion,
    initial_sets,
    note_change,
    with_set,
)
from core.params import Gains, ParameterError, with_values
from core.scenarios import Scenario

Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]


@dataclass(frozen=True, slots=True)
class GainMessage:
    """A gain request of the operator: ``what`` is ``preview``, ``apply_set``, ``store_set``, ``suggest`` or
    ``apply_suggested``; ``value`` its argument (changes, a set's name, or None)."""

    what: str
    value: Any = None


class OperatorGainRequests:
    """The gain half of the session's operator port: each call posts a ``GainMessage``. Thread-safe."""

    _mailbox: Any

    def preview_gains(self, changes: Mapping[str, float]) -> None:
        """Predict a change without applying it (``Snapshot.gain_preview``; the latest wins)."""
        self._mailbox.put(GainMessage("preview", dict(changes)))

    def apply_gain_set(self, name: str) -> None:
        """Switch to the named gain set through the guard."""
        self._mailbox.put(GainMessage("apply_set", name))

    def store_gain_set(self, name: str) -> None:
        """Store the gains in force as set ``A`` or ``B``."""
        self._mailbox.put(GainMessage("store_set", name))

    def suggest_gains(self) -> None:
        """*Suggest gains* on the last saved flight, in the background (``Snapshot.suggestion``)."""
        self._mailbox.put(GainMessage("suggest"))

    def apply_suggested(self) -> None:
        """Apply the last suggestion's gains through the guard."""
        self._mailbox.put(GainMessage("apply_suggested"))


#: What runs a suggestion: ``(flight folders, output folder, progress(fraction, line)) -> Suggestion``.
Suggester = Callable[[list[Path], Path, Callable[[float, str], None]], Suggestion]


class SessionGains:
    """The session's gains on the ground and the link to the flying station's desk (the module docstring).
    ``gains`` are the next flight's (or, flying, the station's); ``seq`` counts their changes."""

    def __init__(
        self, scenario: Scenario, controller: str, settings: LiveSettings, paced: bool = True
    ) -> None:
        self.gains: Gains = scenario.gains
        self._paced = paced
        self.seq = 0
        self.scenario, self.controller, self.settings = scenario, controller, settings
        self.sets: GainSets = initial_sets(tuned_gains(), scenario.gains)
        self.history = note_change(GainHistory(), math.nan, scenario.gains, "start", "applied")
        self.decision: GainDecision | None = None
        self.preview: GainPreview | None = None  # written by the worker thread too (a reference swap)
        self.suggester = SuggestRunner()
        self._station: Station | None = None
        self._worker: GuardWorker | None = None
        self._previews = itertools.count(1)
        self._decisions = itertools.count(1)

    # ------------------------------------------------------------------------------------------------
    def attach(self, station: Station) -> None:
        """A flight starts: its station takes the sets; previews and changes go to it from now on."""
        station.gain_sets = self.sets
        station.guard_async = self._paced
        self._station = station

    def paced(self, paced: bool) -> None:
        """The session paces its flights in wall time (real time, 2x): the loop must not wait for the guard,
        which predicts in its own thread; as fast as possible, the flight waits for each verdict (as ``fly``
        does), else it would fly seconds ahead while a change is predicted."""
        self._paced = paced
        if self._station is not None:
            self._station.guard_async = paced

    def detach(self) -> None:
        """The flight ended: keep its gains, sets, history and last decision for the next one."""
        st = self._station
        if st is None:
            return
        self.follow()
        self.sets, self.history = st.gain_sets, st.gain_history
        st.close_guard()
        self._station = None

    def follow(self) -> None:
        """Flying: take the station's gains in force (its desk decides them)."""
        st = self._station
        if st is None:
            return
        gains = st.loop_state.gains
        if gains != self.gains:
            self.gains, self.seq = gains, self.seq + 1
        self.decision = st.gain_decision
        if st.gain_preview is not None and (self.preview is None or st.gain_preview.seq >= self.preview.seq):
            self.preview = st.gain_preview
        self.sets, self.history = st.gain_sets, st.gain_history

    def prepared(self, scenario: Scenario, controller: str) -> None:
        """The operator chose another scenario or controller (on the ground)."""
        self.scenario, self.controller = scenario, controller

    # ------------------------------------------------------------------------------------------------
    def request(self, changes: Mapping[str, float], source: str) -> str | None:
        """Ask for a change from ``source``; a line for the operator when it is refused on the ground."""
        st = self._station
        if source.startswith("file:"):
            with contextlib.suppress(ParameterError):  # if it is refused, the reason comes below
                self.sets = with_set(self.sets, source, with_values(Gains(), dict(changes)))
            if st is not None:
                st.add_gain_file(source.removeprefix("file:"), changes)
        if st is not None:
            st.set_gains(changes, source)
            return None
        seq = next(self._decisions)
        try:
            proposed = with_values(self.gains, dict(changes))
        except ParameterError as exc:
            self.decision = GainDecision(seq, source, dict(changes), "refused", str(exc))
            return f"refused: {exc}"
        if proposed == self.gains:
            self.decision = GainDecision(seq, source, dict(changes), "applied", "no change")
            return None
        prediction = None
        if self.settings.gain_guard and self.controller == "adaptive":
            prediction = self._predict(self._ground_job(seq, source, changes, proposed, preview=False))
            if prediction.refused is not None:
                self.decision = GainDecision(seq, source, dict(changes), "refused", prediction.refused, math.nan,
                                             prediction)  # fmt: skip
                return f"refused: {prediction.refused}"
        self.gains, self.seq = proposed, self.seq + 1
        self.decision = GainDecision(seq, source, dict(changes), "applied", "", math.nan, prediction)
        self.history = note_change(self.history, math.nan, proposed, source, "applied")
        return None

    def handle(self, msg: GainMessage, last_folder: Path | None, suggest: Suggester | None) -> str | None:
        """One ``GainMessage``; a line for the operator, or None."""
        if msg.what == "preview":
            self._preview(msg.value)
        elif msg.what == "apply_set":
            chosen = self.sets.sets.get(msg.value)
            if chosen is None:
                return f"refused: no gain set {msg.value!r}"
            return self.request(chosen, f"set:{msg.value}")
        elif msg.what == "store_set":
            if msg.value not in STORABLE:
                return f"refused: only sets {' and '.join(STORABLE)} can be stored"
            if self._station is not None:
                self._station.store_gain_set(msg.value)
            else:
                self.sets = with_set(self.sets, msg.value, self.gains)
            return f"gains stored as set {msg.value}"
        elif msg.what == "suggest":
            return self.suggester.start(last_folder, suggest)
        elif msg.what == "apply_suggested":
            s = self.suggester.suggestion
            if s is None or s.gains is None:
                return "refused: no suggested gains to apply"
            return self.request(s.gains, "suggested")
        return None

    def flown_well(self, gains: Gains) -> None:
        """A flight ended without a revert pending: its gains are the last good ones."""
        self.sets = with_set(self.sets, LAST_GOOD, gains)

    # ------------------------------------------------------------------------------------------------
    def _preview(self, changes: Mapping[str, float]) -> None:
        st = self._station
        if st is not None:
            st.preview_gains(changes)
            return
        seq = next(self._previews) + 1_000_000  # after any of a flight's (they number from 1)
        try:
            proposed = with_values(self.gains, dict(changes))
        except ParameterError as exc:
            self.preview = GainPreview(seq, dict(changes), None, str(exc), 0.0)
            return
        job = self._ground_job(seq, "preview", changes, proposed, preview=True)

        def answer(job: GuardJob, prediction: GainPrediction | None, error: str) -> None:
            preview = GainPreview(
                job.seq, dict(job.changes), prediction, error, time.perf_counter() - job.asked
            )
            if self.preview is None or self.preview.seq <= preview.seq:
                self.preview = preview

        if self._worker is None:
            self._worker = GuardWorker(self._predict)
        self._worker.submit(job, answer)

    def _ground_job(
        self, seq: int, source: str, changes: Mapping[str, float], proposed: Gains, preview: bool
    ) -> GuardJob:
        sc = self.scenario
        hover = (sc.target[0], sc.target[1], sc.target[2], 0.0, 0.0)
        now = FlightNow(hover, AT_REST, (0.0, 0.0, 0.0, 0.0), sc.target, sc.duration, False)
        return GuardJob(
            seq, source, dict(changes), self.gains, proposed, now, 0.0, preview, time.perf_counter()
        )

    def _predict(self, job: GuardJob) -> GainPrediction:
        belief = belief_scenario(self.scenario, self.settings.gain_belief)
        cfg = self.settings.guard_config()
        return predict_change(belief, self.controller, job.now, job.base, job.proposed, cfg)

    def view(self) -> dict[str, Any]:
        """The snapshot's gain fields."""
        return {
            "gains": self.gains,
            "gains_seq": self.seq,
            "gain_preview": self.preview,
            "gain_decision": self.decision,
            "gain_sets": self.sets,
            "gain_history": self.history,
            "suggestion": self.suggester.suggestion,
        }


def check_barrier(gains: Gains, q: Vec5 | None, target: Vec3) -> None:
    """Refuse an overshoot bound that the vehicle (at ``q``, m) is already outside of (eq 17 while flying):
    ``ParameterError``, one line."""
    if q is None:
        return
    for i, axis in enumerate("xyz"):
        eps = getattr(gains, f"eps_{axis}")
        e = abs(q[i] - target[i])
        if eps <= e:
            raise ParameterError(
                f"eps_{axis}={eps:g} m would put the vehicle outside its barrier (|e_{axis}| = {e:.3g} m now)"
            )


class SuggestRunner:
    """*Suggest gains* in a thread of its own: ``suggestion`` (written by that thread: a reference swap)
    goes from ``running`` with its progress to ``done`` or ``failed``. One at a time."""

    def __init__(self) -> None:
        self.suggestion: Suggestion | None = None
        self._thread: threading.Thread | None = None

    def start(self, folder: Path | None, suggest: Suggester | None) -> str:
        """Start on the flight in ``folder`` (its ``suggest/`` subfolder gets the files); a line for the
        operator."""
        if suggest is None:
            return "refused: suggestions are not available here"
        if folder is None:
            return "refused: Suggest gains needs a saved flight (fly one first)"
        if self._thread is not None and self._thread.is_alive():
            return "refused: a suggestion is already running"
        out = folder / "suggest"
        self.suggestion = Suggestion("running", 0.0, "identifying the plant")

        def progress(fraction: float, line: str) -> None:
            self.suggestion = Suggestion("running", min(max(fraction, 0.0), 1.0), line)

        def work() -> None:
            try:
                self.suggestion = suggest([folder], out, progress)
            except Exception as exc:  # the operator gets one line; the station goes on
                self.suggestion = Suggestion("failed", 1.0, f"suggest failed: {exc}")

        self._thread = threading.Thread(target=work, name="suggest-gains", daemon=True)
        self._thread.start()
        return f"suggesting gains from {folder.name} in the background"


class LiveGainRequests:
    """The gain half of ``app.station.live_station.LiveStation``'s operator port, over its running ``Station``'s
    gain desk. Thread-safe."""

    loop: Station
    suggester: SuggestRunner
    _suggest: Suggester | None

    def _notify(self, text: str) -> None: ...
    def _last_folder(self) -> Path | None: ...

    def preview_gains(self, changes: Mapping[str, float]) -> None:
        self.loop.preview_gains(changes)

    def apply_gain_set(self, name: str) -> None:
        chosen = self.loop.gain_sets.sets.get(name)
        if chosen is None:
            self._notify(f"refused: no gain set {name!r}")
        else:
            self.loop.set_gains(chosen, f"set:{name}")

    def store_gain_set(self, name: str) -> None:
        if name not in STORABLE:
            self._notify(f"refused: only sets {' and '.join(STORABLE)} can be stored")
        else:
            self.loop.store_gain_set(name)

    def suggest_gains(self) -> None:
        self._notify(self.suggester.start(self._last_folder(), self._suggest))

    def apply_suggested(self) -> None:
        s = self.suggester.suggestion
        if s is None or s.gains is None:
            self._notify("refused: no suggested gains to apply")
        else:
            self.loop.set_gains(s.gains, "suggested")

    def gain_fields(self) -> dict[str, Any]:
        """The snapshot's gain fields (the station's desk; any thread)."""
        st = self.loop
        return {
            "gain_preview": st.gain_preview,
            "gain_decision": st.gain_decision,
            "gain_sets": st.gain_sets,
            "gain_history": st.gain_history,
            "suggestion": self.suggester.suggestion,
        }
