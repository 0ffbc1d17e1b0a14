"""Gain changes as values: what the guard decided, the history of changes, the named gain sets (pure).

Every change of the station's gains, from any source (sliders, number boxes, *Load gains file*, a gain set,
``gains/set`` over zenoh, a mission leg, *Apply suggested*), ends as a ``GainDecision``: applied, refused
with a reason (``core.gain_guard``) or reverted after it flew (``core.gain_watch``). The station keeps the
last decisions and a ``GainHistory``; the dashboard shows both. Gains are plain ``{name: value}`` maps in the
units of ``core.params.Gains``. Times are flight times (s from the start of the recorded flight; NaN when
no flight is recorded).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from core.gain_guard import GainPrediction
from core.params import Gains, as_dict

#: The fixed names of ``GainSets``; a loaded file adds ``file:<name>``.
PAPER, TUNED, LAST_GOOD, SET_A, SET_B = "paper", "tuned", "last good", "A", "B"
STORABLE: tuple[str, ...] = (SET_A, SET_B)

#: What became of a change.
OUTCOMES: tuple[str, ...] = ("applied", "refused", "reverted", "confirmed")


@dataclass(frozen=True, slots=True)
class GainDecision:
    """One change and what became of it: ``seq`` (counts every request from 1), ``source`` (``dashboard``,
    ``zenoh``, ``file:NAME``, ``set:NAME``, ``leg N``, ``suggested``), ``changes`` (the values asked for),
    ``outcome`` (one of ``OUTCOMES``), ``reason`` (why refused or reverted; empty when applied or confirmed),
    ``t`` (s, flight time) and the ``prediction`` it was judged on (None: not predicted, e.g. a value outside
    its range, or no flight)."""

    seq: int
    source: str
    changes: Mapping[str, float]
    outcome: str
    reason: str = ""
    t: float = math.nan
    prediction: GainPrediction | None = field(default=None, compare=False)

    def message(self) -> dict[str, object]:
        """The ``gains/result`` message (docs/interfaces.md section 4): JSON-ready, without the traces."""
        msg: dict[str, object] = {
            "seq": self.seq,
            "source": self.source,
            "changes": dict(self.changes),
            "outcome": self.outcome,
            "reason": self.reason,
            "t": self.t if math.isfinite(self.t) else None,
        }
        p = self.prediction
        if p is not None:
            cur, new = p.margin
            msg["prediction"] = {
                "max_real": [cur.max_real, new.max_real],
                "min_damping": [cur.min_damping, new.min_damping],
                "step_T_a": [dict(p.step[0].t_a), dict(p.step[1].t_a)],
                "step_max_swing_deg": [p.step[0].max_swing_deg, p.step[1].max_swing_deg],
                "step_max_tilt_deg": [p.step[0].max_tilt_deg, p.step[1].max_tilt_deg],
            }
        return msg


@dataclass(frozen=True, slots=True)
class GainChange:
    """One entry of the history: the gains in force from ``t_start`` (s, flight time) to ``t_end`` (NaN while
    in force), how they came (``source``, ``outcome`` of their decision), the legs flown under them
    (1-based) and those legs' metrics once known (``{leg: {"T_a": {axis: s or None}, ...}}``)."""

    t_start: float
    gains: Mapping[str, float]
    source: str
    outcome: str
    t_end: float = math.nan
    legs: tuple[int, ...] = ()
    metrics: Mapping[int, Mapping[str, object]] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class GainHistory:
    """The changes of one station run, oldest first (at most ``limit`` kept)."""

    changes: tuple[GainChange, ...] = ()
    limit: int = 200


def note_change(history: GainHistory, t: float, gains: Gains, source: str, outcome: str) -> GainHistory:
    """``history`` with the gains now in force from flight time ``t`` (s): the previous entry ends at ``t``."""
    changes = list(history.changes)
    if changes and not math.isfinite(changes[-1].t_end):
        changes[-1] = dataclasses.replace(changes[-1], t_end=t)
    changes.append(GainChange(t_start=t, gains=as_dict(gains), source=source, outcome=outcome))
    return dataclasses.replace(history, changes=tuple(changes[-history.limit :]))


def note_leg(history: GainHistory, leg: int) -> GainHistory:
    """``history`` with ``leg`` (1-based) flown under the gains in force."""
    if not history.changes or leg <= 0 or leg in history.changes[-1].legs:
        return history
    last = history.changes[-1]
    return dataclasses.replace(
        history, changes=(*history.changes[:-1], dataclasses.replace(last, legs=(*last.legs, leg)))
    )


def note_metrics(history: GainHistory, leg_metrics: Mapping[int, Mapping[str, object]]) -> GainHistory:
    """``history`` with each entry's legs' metrics (``core.metrics.leg_metrics``, keyed by leg number)."""
    out = []
    for change in history.changes:
        mine = {n: leg_metrics[n] for n in change.legs if n in leg_metrics}
        out.append(dataclasses.replace(change, metrics=mine) if mine else change)
    return dataclasses.replace(history, changes=tuple(out))


@dataclass(frozen=True, slots=True)
class GainSets:
    """Named gain sets: ``paper`` (``Gains()``), ``tuned`` (the shipped tuned gains), each loaded file
    (``file:<name>``), ``last good`` (the last gains that flew their watch without a revert), ``A`` and
    ``B`` (stored by the operator). ``sets`` maps each name to its full ``{gain: value}``."""

    sets: Mapping[str, Mapping[str, float]]

    def names(self) -> tuple[str, ...]:
        return tuple(self.sets)


def initial_sets(tuned: Mapping[str, float] | None, start: Gains) -> GainSets:
    """The sets a station starts with: ``paper``, ``tuned`` (if given: a partial map over the paper's
    gains) and ``last good`` = the gains the flight starts with."""
    paper = as_dict(Gains())
    sets: dict[str, Mapping[str, float]] = {PAPER: paper}
    if tuned is not None:
        sets[TUNED] = {**paper, **{k: float(v) for k, v in tuned.items()}}
    sets[LAST_GOOD] = as_dict(start)
    return GainSets(sets)


def with_set(sets: GainSets, name: str, gains: Gains) -> GainSets:
    """``sets`` with ``name`` (``A``, ``B``, ``last good`` or ``file:<name>``) holding ``gains``."""
    return GainSets({**sets.sets, name: as_dict(gains)})


@dataclass(frozen=True, slots=True)
class GainPreview:
    """A prediction asked for without applying (a slider being dragged): ``seq`` counts previews from 1,
    ``changes`` the values previewed, ``prediction`` (None while it is computed, or on ``error``, a one-line
    reason such as a value outside its range) and ``latency_s`` (s, from the request to the answer)."""

    seq: int
    changes: Mapping[str, float]
    prediction: GainPrediction | None = field(default=None, compare=False)
    error: str = ""
    latency_s: float = math.nan


@dataclass(frozen=True, slots=True)
class Suggestion:
    """A *Suggest gains* run: ``state`` (``running``, ``done``, ``failed``), ``progress`` (0-1), ``message``
    (one line: what it does now, why it failed, or that the current gains are as good), ``gains`` the
    suggested full set (None: nothing proposed), ``predicted`` the predicted metrics of the ``current`` and
    the ``suggested`` gains on the identified plant (``{"current": {...}, "suggested": {...}}``) and
    ``folder`` where it wrote ``suggested.toml`` and its report."""

    state: str
    progress: float = 0.0
    message: str = ""
    gains: Mapping[str, float] | None = None
    predicted: Mapping[str, Mapping[str, object]] = field(default_factory=dict)
    folder: str = ""
