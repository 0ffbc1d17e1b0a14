"""What a station publishes to the dashboard: immutable snapshots, decimated plot samples, tick statistics.

The loop's thread builds them; any thread reads them (an atomic reference swap for the ``Snapshot``, a
bounded deque for the ``Sample`` rows). Shared by the simulated session and the live station.
"""

from __future__ import annotations

import collections
import concurrent.futures
import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from app.recording.flight_result import FlightResult
from core.autopilot import AutopilotStatus
from core.gain_sets import GainDecision, GainHistory, GainPreview, GainSets, Suggestion
from core.metrics import MetricsError, leg_metrics
from core.model import Vec5, payload_position
from core.params import Gains, PlantParams, as_dict

Vec3 = tuple[float, float, float]

#: Tick durations kept for the status line and benchmarks.
TICK_HISTORY = 1 << 16


class Sample(NamedTuple):
    """One decimated row for the live plots and the trails (``SAMPLE_RATE`` per simulated second).

    ``flight`` numbers the flight it belongs to; positions in m (world), angles in rad, forces in N, masses in
    kg (``mp_hat`` NaN for the LQR); ``p_x, p_y, p_z`` is the payload position.
    """

    flight: int
    t: float
    x: float
    y: float
    z: float
    x_d: float
    y_d: float
    z_d: float
    gamma_x: float
    gamma_y: float
    f_x: float
    f_y: float
    f_z: float
    mp_hat: float
    true_m_p: float
    p_x: float
    p_y: float
    p_z: float


class PlotSamples:
    """The plot rows the loop thread publishes for the dashboard thread: bounded, oldest dropped first.

    ``add`` (loop thread) builds a ``Sample``, the payload position included; ``drain`` (one consumer)
    takes every row added since its last call. ``collections.deque`` makes both safe without a lock.
    """

    def __init__(self, maxlen: int = 8192) -> None:
        self._rows: collections.deque[Sample] = collections.deque(maxlen=maxlen)

    def add(
        self,
        flight: int,
        t: float,
        q: Sequence[float],
        target: Sequence[float],
        force: Sequence[float],
        mp_hat: float,
        true_m_p: float,
        plant: PlantParams | None,
    ) -> None:
        """One row: flight number, time (s), ``q`` (m, rad), target (m), force (N), masses (kg)."""
        p = payload_position(q, plant) if plant is not None else (math.nan,) * 3
        self._rows.append(
            Sample(
                flight, t, q[0], q[1], q[2], target[0], target[1], target[2], q[3], q[4],
                force[0], force[1], force[2], mp_hat, true_m_p, float(p[0]), float(p[1]), float(p[2]),
            )
        )  # fmt: skip

    def drain(self) -> list[Sample]:
        out: list[Sample] = []
        pop = self._rows.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            return out


@dataclass(frozen=True, slots=True)
class FlightSummary:
    """A saved flight: its folder, a short label and its metrics object (docs/interfaces.md 3.2; None if the
    flight gave none, with ``note`` saying why)."""

    flight: int
    folder: Path
    label: str
    metrics: dict[str, Any] | None
    note: str = ""


@dataclass(frozen=True, slots=True)
class Snapshot:
    """What the dashboard shows, published by the loop thread. Frozen: readers never see a half update.

    ``phase`` is ``ready`` (on the ground at the start pose), ``flying`` or ``finished`` (the flight is over,
    the vehicle at its last state); ``mode`` the loop mode (``core.log_schema.MODES``). ``t`` is flight time
    (s); ``q``, ``dq``, ``force``, ``target``, ``payload`` as in the log (m, rad, N, world frame).
    ``gains_seq`` increases whenever the gains in force change. ``tick_p99_ms`` is the 99th percentile of the
    last ticks' compute time, ``control_rate_hz`` ticks per wall second, ``sim_rate`` simulated s per wall s.
    ``message`` is the last notice for the operator (refusals, saves), numbered by ``message_seq``;
    ``reason`` why the loop is in its mode (live failsafes); ``autopilot`` the MAVLink link's status (None
    without one). ``cable_slack``: the cable is slack now (simulated plant: its own state; live vehicle: the
    measured quad-payload distance is shorter than ``l`` by more than 5 %); ``cable_tension`` its tension in
    N where it is known (the simulated plant; NaN on a live vehicle or on the ground). The gain guard's
    values (``core.gain_sets``): ``gain_preview`` the latest preview, ``gain_decision`` the last change and
    what became of it, ``gain_sets``, ``gain_history`` and ``suggestion`` (*Suggest gains*).
    """

    phase: str = "ready"
    mode: str = "idle"
    source: str = "sim"
    scenario: str = "case1"
    scenario_notes: str = ""
    controller: str = "adaptive"
    speed: str = "real time"
    flight: int = 0
    t: float = 0.0
    duration: float = 30.0
    q: Vec5 = (0.0, 0.0, 0.0, 0.0, 0.0)
    dq: Vec5 = (0.0, 0.0, 0.0, 0.0, 0.0)
    force: Vec3 = (0.0, 0.0, 0.0)
    target: Vec3 = (0.0, 0.0, 0.0)
    start: Vec3 = (0.0, 0.0, 0.0)
    payload: Vec3 = (0.0, 0.0, 0.0)
    initial_error: Vec3 = (0.0, 0.0, 0.0)
    plant: PlantParams | None = None
    gains: Gains = Gains()
    gains_seq: int = 0
    start_gains: Gains = Gains()
    gain_preview: GainPreview | None = None
    gain_decision: GainDecision | None = None
    gain_sets: GainSets = GainSets({})
    gain_history: GainHistory = GainHistory()
    suggestion: Suggestion | None = None
    mp_hat: float = math.nan
    control_rate_hz: float = 0.0
    sim_rate: float = 0.0
    tick_p50_ms: float = 0.0
    tick_p99_ms: float = 0.0
    overruns: int = 0
    recording: bool = False
    recorded_ticks: int = 0
    saving: int = 0
    last: FlightSummary | None = None
    previous: FlightSummary | None = None
    message: str = ""
    message_seq: int = 0
    reason: str = ""
    autopilot: AutopilotStatus | None = None
    cable_slack: bool = False
    cable_tension: float = math.nan
    ground_z: float | None = None
    mission: str = ""
    legs: tuple[Vec3, ...] = ()
    leg: int = 0
    leg_elapsed: float = 0.0
    leg_results: tuple[dict[str, Any], ...] = ()


#: Writes one finished flight into ``folder``; returns its metrics object. ``app.commands.fly.write_flight``.
FlightWriter = Callable[[Path, FlightResult, str], dict[str, Any]]
#: Picks a new flight folder under the library root for a scenario and controller name.
FolderChooser = Callable[[Path, str, str], Path]


def write_summary(
    write_flight: FlightWriter, number: int, folder: Path, controller: str, label: str, result: FlightResult
) -> FlightSummary:
    """Writer thread: finish flight ``number``'s folder with ``write_flight`` (log, metrics, report) and say
    how it went; a failure becomes the summary's note (the operator must hear of any), never an exception."""
    metrics: dict[str, Any] | None = None
    note = ""
    try:
        metrics = write_flight(folder, result, controller)
    except MetricsError as exc:
        note = f"no metrics: {exc}"
    except Exception as exc:  # the loop must hear about any failure; the operator sees it
        note = f"could not save the flight: {type(exc).__name__}: {exc}"
    return FlightSummary(number, folder, label, metrics, note)


class TickStats:
    """Compute time of the last ``TICK_HISTORY`` ticks (s) and the tick rate over the last wall second."""

    def __init__(self, size: int = TICK_HISTORY) -> None:
        self._durations = np.zeros(size)
        self._n = 0
        self._rate_marks: collections.deque[tuple[float, int]] = collections.deque()

    def add(self, seconds: float) -> None:
        self._durations[self._n % self._durations.size] = seconds
        self._n += 1

    @property
    def count(self) -> int:
        return self._n

    def recent(self) -> np.ndarray:
        """The kept durations in s, oldest first (a copy)."""
        size = self._durations.size
        if self._n <= size:
            return self._durations[: self._n].copy()
        i = self._n % size
        return np.concatenate((self._durations[i:], self._durations[:i]))

    def percentiles_ms(self, last: int = 4096) -> tuple[float, float]:
        """Median and 99th percentile of the last ``last`` ticks, ms (0, 0 before any tick)."""
        size = self._durations.size
        n = min(self._n, last, size)
        if n == 0:
            return 0.0, 0.0
        d = np.take(self._durations, np.arange(self._n - n, self._n) % size)
        p50, p99 = np.percentile(d, (50.0, 99.0))
        return float(p50) * 1e3, float(p99) * 1e3

    def rate(self, now: float) -> float:
        """Ticks per wall second over the last second, at wall time ``now`` s."""
        marks = self._rate_marks
        marks.append((now, self._n))
        while len(marks) > 2 and now - marks[0][0] > 1.0:
            marks.popleft()
        span = now - marks[0][0]
        return (self._n - marks[0][1]) / span if span > 0.05 else 0.0


class LegWatch:
    """The legs of one flight as they end: ``add`` (the loop's thread, every recorded tick) keeps the current
    leg's rows; when the leg number changes (or ``finish``), that leg's rows go to ``pool``, which computes
    its metrics (``core.metrics.leg_metrics``: a step response from the leg's start, against its target) off
    the loop's thread. ``results`` (any thread): the finished legs' entries, oldest first; ``leg`` and
    ``since`` (flight time, s) the leg being flown."""

    def __init__(self, pool: concurrent.futures.Executor) -> None:
        self._pool = pool
        self._lock = threading.Lock()
        self._results: tuple[dict[str, Any], ...] = ()
        self.leg = 0
        self.since = 0.0
        self._rows: list[tuple[float, ...]] = []
        self._gains: Gains | None = None

    def add(self, t: float, q: Sequence[float], target: Sequence[float], leg: int, gains: Gains) -> None:
        """One tick at flight time ``t`` (s): ``q`` (m, rad), ``target`` (m), the leg it flies, the gains."""
        if leg != self.leg:
            self.finish()
            self.leg, self.since, self._gains = leg, t, gains
        if leg > 0:
            self._rows.append((t, q[0], q[1], q[2], q[3], q[4], target[0], target[1], target[2]))

    def finish(self) -> None:
        """The leg being flown ended (the flight did): its metrics are computed."""
        rows, self._rows = self._rows, []
        if self.leg > 0 and len(rows) >= 2 and self._gains is not None:
            self._pool.submit(self._compute, self.leg, rows, self._gains)
        self.leg = 0

    def _compute(self, leg: int, rows: list[tuple[float, ...]], gains: Gains) -> None:
        data = np.asarray(rows, dtype=float)
        names = ("t", "x", "y", "z", "gamma_x", "gamma_y", "x_d", "y_d", "z_d")
        columns: dict[str, Any] = {name: data[:, i] for i, name in enumerate(names)}
        columns["leg"] = np.full(len(rows), leg, dtype=np.int64)
        for name, value in as_dict(gains).items():
            columns[f"gain_{name}"] = np.full(len(rows), float(value))
        entries = leg_metrics(columns)
        if not entries:
            entries = [{"leg": leg, "t_start": rows[0][0], "t_end": rows[-1][0], "axes": {}}]
        with self._lock:
            self._results = (*self._results, *entries)

    def results(self) -> tuple[dict[str, Any], ...]:
        with self._lock:
            return self._results
