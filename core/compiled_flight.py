"""One compiled flight flown chunk by chunk: a log of any length in memory bounded by the chunk.

``CompiledFlight(spec, chunk_ticks)`` flies what ``core.engine.run_flight(spec)`` flies, but hands its
recorded ticks out a chunk at a time (at most ``chunk_ticks`` rows, the ``C_*`` columns of
``core.kernels.layout``): the kernel (``core.kernels.flight.fly`` or
``core.kernels.station_flight.fly_supervised``) runs until its record buffer is full, returns, and
resumes from its state record (``core.kernels.flight_state``) at the next call. The ticks, the summary and
the metrics are therefore those of the flight flown in one go, bit for bit; the caller writes each chunk
away (``app.sim.long_flight``) before asking for the next. Nothing here does I/O.

The metrics of ``metrics.json`` come from the kernel's one-pass accumulators (``metrics``), in the form
``core.metrics.compute_metrics`` gives them from a whole log.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np

from core.engine import FlightSpec, flight_arrays, flight_records, metric_bands
from core.flight_arrays import FlightArrays
from core.kernels import flight_state as fs
from core.kernels import layout as lay
from core.kernels import supervision as sv
from core.kernels.flight import flight_ticks
from core.kernels.metrics import N_ACCUMULATORS
from core.kernels.mission_tick import mission_out_width
from core.kernels.station_batch import fly_flight, start_state
from core.log_metrics import accumulated_metrics
from core.metrics import MetricsError
from core.params import ParameterError

Array = np.ndarray


class CompiledFlight:
    """The flight of ``spec`` in compiled code, ``chunk_ticks`` recorded ticks at a time (None: all at once).
    ``ParameterError`` for an invalid spec or a chunk of fewer than one tick."""

    def __init__(self, spec: FlightSpec, chunk_ticks: int | None = None) -> None:
        rec = flight_records([spec])
        sc = spec.scenario
        most = flight_ticks(sc.duration, sc.control_rate) + 1
        if chunk_ticks is not None and chunk_ticks < 1:
            raise ParameterError(f"a chunk holds at least one tick, got {chunk_ticks}")
        self.spec = spec
        #: Flown as the station flies it (modes, failsafes; the log's q is the station's estimate).
        self.supervised = bool(rec.supervision[0, sv.V_ON] != 0.0)
        #: The most ticks the record can hold (a mission may end earlier).
        self.planned_ticks = most
        self._rec = rec
        self._bands = metric_bands()
        self._buffer = np.zeros((most if chunk_ticks is None else min(chunk_ticks, most), lay.N_RECORD))
        self._summary = np.zeros(lay.N_SUMMARY)
        self._mission_out = np.zeros(mission_out_width(rec.n_legs) if sc.mission is not None else 0)
        self._series = fs.flight_wind(rec.setup[0])  # drawn once, read by every chunk
        self.state = start_state(rec.setup[0], rec.gains[0], rec.supervision[0], rec.mission[0])

    @property
    def done(self) -> bool:
        """The flight has ended (its summary is known)."""
        return bool(self.state[fs.FS_DONE] != 0.0)

    @property
    def sanitized_ticks(self) -> int:
        """Ticks so far whose law force the station replaced by the hold force (0 for a plain flight)."""
        return int(self.state[fs.ST_SANITIZED]) if self.supervised else 0

    def next_chunk(self) -> Array:
        """Fly on until the record buffer is full or the flight ends: the ticks recorded (``C_*`` rows; a
        view of the buffer, overwritten by the next call; no rows once the flight is done)."""
        if self.done:
            return self._buffer[:0]
        r = self._rec
        n = fly_flight(
            r.setup[0], r.plant[0], r.gains[0], r.lqr_gain[0], r.supervision[0], self._bands, self._series,
            self.state, self._summary, self._buffer, r.mission[0], self._mission_out,
        )  # fmt: skip
        return self._buffer[:n]

    def chunks(self) -> Iterator[Array]:
        """Every chunk of recorded ticks until the flight ends (each valid until the next is asked for)."""
        while not self.done:
            ticks = self.next_chunk()
            if ticks.shape[0]:
                yield ticks

    def arrays(self, ticks: Array) -> FlightArrays:
        """``ticks`` as ``FlightArrays``; their summary and mission outcome are the flight's once it is done
        (empty before)."""
        summary = self._summary.reshape(1, -1) if self.done else None
        return flight_arrays(ticks, self.spec, self.supervised, summary, self._mission_out, self._rec.n_legs)

    def metrics(self, thresholds: Mapping[str, float]) -> dict[str, Any]:
        """The metrics of the flown flight (docs/interfaces.md 3.2) as ``core.metrics.compute_metrics``
        gives them from its whole log (to rounding: one pass, Welford's update): from the accumulators at
        the last tick, without the blanking of a diverged flight (the sweep table's, not the log's).
        ``thresholds``: the bands per axis (m, deg) of the log's metadata. ``MetricsError`` when no
        tick follows ``t0`` (s)."""
        if not self.done:
            raise MetricsError("the flight has not ended")
        acc = self.state[fs.FS_ACC : fs.FS_ACC + fs.N_ACC].reshape(lay.N_AXES, N_ACCUMULATORS)
        mp = float(self.state[fs.FS_MP_FINAL])
        return accumulated_metrics(
            acc, float(self.spec.scenario.t0), float(self.state[fs.FS_T_END]), thresholds, mp
        )
