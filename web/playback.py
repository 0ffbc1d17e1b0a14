"""Playback of a recorded flight: its timeline (sample at a time, events, trails) and the player's state.

``playback_log`` turns a ``FlightData`` of the ``Library`` port (the log's columns as arrays) into a
``PlaybackLog``: what the controller saw (the ``x y z gamma_x gamma_y`` columns, as the live view shows),
the payload from them by ``core.model.payload_position`` (for the samples drawn only), the target, the commanded force and the barrier
per tick, and the log's events. Everything here is pure: ``PlayerState`` is a frozen value and ``advance``,
``seek`` return new ones; ``pose_at`` gives what the 3D scene draws at a flight time.

Units: SI, world frame z up (docs/interfaces.md 1); times are flight time in s; angles in rad unless named deg.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.model import payload_position
from core.params import PlantParams
from web.ports import FlightData, Vec3
from web.scene import TRAIL_SECONDS, TRAIL_SPACING, ScenePose

#: Playback speeds offered, as multiples of flight time per wall time.
SPEEDS: tuple[float, ...] = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
#: Two times closer than this are the same instant, s (far below any control period; above rounding).
TIME_TOLERANCE = 1e-9
#: Columns the playback reads from the log.
COLUMNS: tuple[str, ...] = (
    "t",
    "x",
    "y",
    "z",
    "gamma_x",
    "gamma_y",
    "x_d",
    "y_d",
    "z_d",
    "f_x",
    "f_y",
    "f_z",
    "mp_hat",
    "gain_eps_x",
    "gain_eps_y",
    "gain_eps_z",
)
#: Short names of the events on the time line (any other kind is shown under its own name).
EVENT_MARKS: Mapping[str, str] = {
    "gain_change": "gains",
    "failsafe": "failsafe",
    "disturbance": "kick",
    "kick": "kick",
    "mode_change": "mode",
    "plant_change": "plant",
    "start": "",  # always at the start of the record: no mark
}


class PlaybackError(ValueError):
    """A flight that cannot be played back (no samples, times out of order); the message is one line."""


@dataclass(frozen=True, slots=True)
class PlaybackEvent:
    """One event of the log at flight time ``t`` (s): its ``kind`` and a one-line description."""

    t: float
    kind: str
    text: str


@dataclass(frozen=True, eq=False)
class PlaybackLog:
    """A recorded flight, ready to play: per-tick arrays (row ``i`` is the tick at ``t[i]``, s, increasing).

    ``quad`` (n, 3) m and ``gamma`` (n, 2) rad are what the controller saw; the payload follows from them
    and the logged ``plant`` (``payload``); ``target`` (n, 3) m; ``force`` (n, 3) N world frame; ``eps``
    (n, 3) m the barrier half-widths; ``mp_hat`` (n,) kg (NaN for a law without an estimate). ``start`` is
    the initial quad position (m), ``m_p`` the payload mass of the logged plant (kg, None: not logged).
    """

    folder: Path
    label: str
    t: np.ndarray
    quad: np.ndarray
    gamma: np.ndarray
    target: np.ndarray
    force: np.ndarray
    eps: np.ndarray
    mp_hat: np.ndarray
    start: Vec3
    plant: PlantParams
    m_p: float | None
    events: tuple[PlaybackEvent, ...]
    sample_interval: float

    def payload(self, index: np.ndarray) -> np.ndarray:
        """Payload positions (len(index), 3) in m at the samples ``index``."""
        q = np.column_stack((self.quad[index], self.gamma[index]))
        return np.array([payload_position(row, self.plant) for row in q]).reshape(-1, 3)

    @property
    def t_start(self) -> float:
        return float(self.t[0])

    @property
    def t_end(self) -> float:
        return float(self.t[-1])

    @property
    def dt(self) -> float:
        """The log's median sample interval, s (one sample: the playback's time resolution)."""
        return self.sample_interval


def _column(columns: Mapping[str, Any], name: str, n: int, default: float = math.nan) -> np.ndarray:
    value = columns.get(name)
    if value is None:
        return np.full(n, default)
    return np.asarray(value, dtype=float).reshape(-1)


def _plant(metadata: Mapping[str, Any]) -> PlantParams:
    """The logged plant (live flights log the controller's model of it); defaults where a field is absent."""
    raw = metadata.get("plant")
    known = {k: float(v) for k, v in raw.items() if k in PlantParams.__dataclass_fields__} if raw else {}
    return PlantParams(**known)


def event_text(event: Mapping[str, Any]) -> str:
    """One line for an event ``{"t", "kind", "details"}`` of the log: its kind and details."""
    details = event.get("details") or {}
    if not isinstance(details, Mapping):
        return str(event.get("kind", ""))
    if "changed" in details and isinstance(details["changed"], Mapping):
        shown = ", ".join(
            f"{k}={v:g}" if isinstance(v, int | float) else f"{k}={v}" for k, v in details["changed"].items()
        )
        return f"{event.get('kind')}: {shown}"
    parts = [f"{k}={v}" for k, v in details.items() if not isinstance(v, Mapping | list)]
    return f"{event.get('kind')}: {', '.join(parts)}" if parts else str(event.get("kind", ""))


def log_events(metadata: Mapping[str, Any]) -> tuple[PlaybackEvent, ...]:
    """The events of the log metadata, in time order (malformed entries are left out)."""
    found = []
    for e in metadata.get("events") or ():
        if isinstance(e, Mapping) and isinstance(e.get("t"), int | float) and isinstance(e.get("kind"), str):
            found.append(PlaybackEvent(float(e["t"]), e["kind"], event_text(e)))
    return tuple(sorted(found, key=lambda e: e.t))


def flight_label(folder: Path, metadata: Mapping[str, Any]) -> str:
    """``case1 · adaptive · sim · 2026-12-16 16:12:31`` (what the flight was), else the folder name."""
    parts = [str(metadata[k]) for k in ("scenario", "controller", "source") if metadata.get(k)]
    started = metadata.get("started_at")
    if isinstance(started, str) and len(started) >= 19:
        parts.append(started[:10] + " " + started[11:19])
    return " · ".join(parts) if parts else folder.name


def playback_log(data: FlightData) -> PlaybackLog:
    """The ``PlaybackLog`` of a loaded flight; ``PlaybackError`` if it has no samples or its time goes back."""
    cols = data.columns
    if cols.get("t") is None:
        raise PlaybackError(f"{data.folder}: the log has no time column")
    t = np.asarray(cols["t"], dtype=float).reshape(-1)
    n = len(t)
    if n == 0:
        raise PlaybackError(f"{data.folder}: the flight has no samples")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0.0):
        raise PlaybackError(f"{data.folder}: the log's times are not increasing")
    meta = data.metadata
    plant = _plant(meta)
    quad = np.column_stack([_column(cols, c, n) for c in ("x", "y", "z")])
    gamma = np.column_stack([_column(cols, c, n, 0.0) for c in ("gamma_x", "gamma_y")])
    gains = meta.get("gains") or {}
    eps = np.column_stack(
        [_column(cols, f"gain_{c}", n, float(gains.get(c, 1.0))) for c in ("eps_x", "eps_y", "eps_z")]
    )
    q0 = meta.get("q0")
    start = tuple(float(v) for v in q0[:3]) if isinstance(q0, Sequence) and len(q0) >= 3 else tuple(quad[0])
    return PlaybackLog(
        folder=data.folder,
        label=flight_label(data.folder, meta),
        t=t,
        quad=quad,
        gamma=gamma,
        target=np.column_stack([_column(cols, c, n) for c in ("x_d", "y_d", "z_d")]),
        force=np.column_stack([_column(cols, c, n) for c in ("f_x", "f_y", "f_z")]),
        eps=eps,
        mp_hat=_column(cols, "mp_hat", n),
        start=(float(start[0]), float(start[1]), float(start[2])),
        plant=plant,
        m_p=plant.m_p if meta.get("plant") else None,
        events=log_events(meta),
        sample_interval=float(np.median(np.diff(t))) if n > 1 else 0.0,
    )


def sample_index(t: np.ndarray, time: float) -> int:
    """Index of the sample in force at flight time ``time`` (s): the last one at or before it, clamped to
    the record (the log holds each tick's state until the next). A time within ``TIME_TOLERANCE`` of a
    sample is on it (``0.1 * 3`` is the sample logged at 0.3 s)."""
    i = int(np.searchsorted(t, time + TIME_TOLERANCE, side="right")) - 1
    return min(max(i, 0), len(t) - 1)


def trail_indices(
    t: np.ndarray, i: int, dt: float, seconds: float = TRAIL_SECONDS, spacing: float = TRAIL_SPACING
) -> np.ndarray:
    """Samples of the trail ending at sample ``i`` of a record sampled every ``dt`` s: the last ``seconds``
    s, about one every ``spacing`` s, picked on a grid counted from the first sample (so the points do not
    shift as playback advances), and always ``i`` itself."""
    first = sample_index(t, float(t[i]) - seconds)
    if t[first] < t[i] - seconds:
        first += 1
    stride = max(1, round(spacing / dt)) if dt > 0 else 1
    start = first + (-first) % stride
    picked = np.arange(start, i + 1, stride, dtype=np.int64)
    if len(picked) == 0 or picked[-1] != i:
        picked = np.append(picked, i)
    return picked


def pose_at(log: PlaybackLog, time: float) -> tuple[int, ScenePose]:
    """The sample index in force at ``time`` (s) and what the 3D scene draws then."""
    i = sample_index(log.t, time)
    trail = trail_indices(log.t, i, log.dt)
    payload_trail = log.payload(trail)

    def vec(a: np.ndarray) -> Vec3:
        return (float(a[i, 0]), float(a[i, 1]), float(a[i, 2]))

    return i, ScenePose(
        start=log.start,
        target=vec(log.target),
        cable=log.plant.l,
        eps=vec(log.eps),
        quad=vec(log.quad),
        payload=(float(payload_trail[-1, 0]), float(payload_trail[-1, 1]), float(payload_trail[-1, 2])),
        force=vec(log.force),
        m_p=log.m_p,
        quad_trail=log.quad[trail].astype(np.float32),
        payload_trail=payload_trail.astype(np.float32),
    )


def events_until(log: PlaybackLog, time: float) -> tuple[PlaybackEvent, ...]:
    """The events that have happened by flight time ``time`` (s), oldest first."""
    times = np.fromiter((e.t for e in log.events), dtype=float, count=len(log.events))
    return log.events[: int(np.searchsorted(times, time, side="right"))]


def event_marks(log: PlaybackLog) -> tuple[tuple[float, str], ...]:
    """Marks for the time slider: ``(t, short name)`` per event, at most one per kind within 2 % of the
    flight's span (a burst of gain changes from a dragged slider is one mark)."""
    span = max(log.t_end - log.t_start, 1e-9)
    marks: list[tuple[float, str]] = []
    last: dict[str, float] = {}
    for e in log.events:
        name = EVENT_MARKS.get(e.kind, e.kind)
        if not name or (name in last and e.t - last[name] < 0.02 * span):
            continue
        last[name] = e.t
        marks.append((e.t, name))
    return tuple(marks)


@dataclass(frozen=True, slots=True)
class PlayerState:
    """Where playback is: flight time ``t`` (s), ``playing`` or paused, and ``speed`` (flight s per wall s)."""

    t: float
    playing: bool = False
    speed: float = 1.0


def seek(state: PlayerState, log: PlaybackLog, time: float) -> PlayerState:
    """``state`` moved to ``time`` (s), clamped to the record."""
    return PlayerState(min(max(float(time), log.t_start), log.t_end), state.playing, state.speed)


def advance(state: PlayerState, log: PlaybackLog, wall_seconds: float) -> PlayerState:
    """``state`` after ``wall_seconds`` of wall time: flight time moves by ``speed`` times that while
    playing; at the end of the record playback pauses there."""
    if not state.playing:
        return state
    t = state.t + state.speed * max(wall_seconds, 0.0)
    if t >= log.t_end:
        return PlayerState(log.t_end, False, state.speed)
    return PlayerState(t, True, state.speed)


def play(state: PlayerState, log: PlaybackLog, playing: bool) -> PlayerState:
    """``state`` playing (from the start again if it stood at the end) or paused."""
    t = log.t_start if playing and state.t >= log.t_end else state.t
    return PlayerState(t, playing, state.speed)


def decimate(t: np.ndarray, max_points: int) -> np.ndarray:
    """Indices of at most about ``max_points`` evenly strided samples, the last one included (charts)."""
    stride = max(1, math.ceil(len(t) / max_points))
    index = np.arange(0, len(t), stride, dtype=np.int64)
    if index[-1] != len(t) - 1:
        index = np.append(index, len(t) - 1)
    return index
