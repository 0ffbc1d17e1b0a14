"""Recorder append cost: microseconds per control tick, amortised, flushing to the crash-safe journal included.

Prints, for a flight of ``--seconds`` s at ``--rate`` Hz (default one hour at 240 Hz, 864,000 ticks):
- the baseline measured in the same run: ``list.append`` of a tuple of the same width (the least any
  in-memory recorder can do per tick);
- ``FlightRecorder.append`` without a journal (in memory) and with the journal (flushes every 0.25 s of
  flight time: an Arrow record batch handed to the operating system);
- ``save`` (the journal streamed into ``flight.parquet``), which happens once, after landing;
- the worst single appends (those that flush), since a control loop cares about its longest tick.
Target: <= 20 us amortised for the journaling recorder.
Usage: .venv/bin/python benchmarks/recorder_append.py [--seconds 3600] [--rate 240]
"""

from __future__ import annotations

import argparse
import gc
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from app.recording.recorder import FlightRecorder
from core.controllers.base import ControlOutput, Estimates, Measurement
from core.log_schema import NUMERIC_COLUMNS, TRUE_COLUMNS
from core.params import Gains

TARGET_US = 20.0


def ticks(n: int, rate: float) -> list[tuple[float, Measurement, ControlOutput]]:
    """Pre-built tick inputs, so the timing covers the recorder only."""
    out = []
    for i in range(n):
        t = i / rate
        s = math.sin(t)
        meas = Measurement((s, -s, -1.7, 0.01 * s, 0.02 * s), (0.1 * s, 0.2, 0.3, 0.4, 0.5))
        out.append((t, meas, ControlOutput((s, 2.0, 10.7), Estimates(0.07, 0.1, 0.2, 0.3))))
    return out


def baseline(inputs: list[tuple[float, Measurement, ControlOutput]]) -> float:
    width = len(NUMERIC_COLUMNS) + len(TRUE_COLUMNS)
    filler = (0.0,) * (width - 1)
    rows: list[tuple[float, ...]] = []
    start = time.perf_counter()
    for t, _meas, _out in inputs:
        rows.append((t, *filler))
    return time.perf_counter() - start


def run(rec: FlightRecorder, inputs: list[tuple[float, Measurement, ControlOutput]]) -> float:
    gains = Gains()
    target = (0.5, -1.0, -1.7)
    start = time.perf_counter()
    for t, meas, out in inputs:
        rec.append(t, meas, target, out, "track", gains, None, 0.0761)
    rec.flush()
    return time.perf_counter() - start


def worst_ticks(folder: Path, inputs: list[tuple[float, Measurement, ControlOutput]]) -> np.ndarray:
    rec = FlightRecorder(with_truth=True, journal=folder, metadata={"scenario": "bench"})
    gains = Gains()
    target = (0.5, -1.0, -1.7)
    lat = np.empty(len(inputs))
    clock = time.perf_counter_ns
    for i, (t, meas, out) in enumerate(inputs):
        t0 = clock()
        rec.append(t, meas, target, out, "track", gains, None, 0.0761)
        lat[i] = clock() - t0
    rec.abort()
    return lat / 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3600.0)
    ap.add_argument("--rate", type=float, default=240.0)
    a = ap.parse_args()
    n = round(a.seconds * a.rate)
    print(
        f"recorder append: {n} ticks ({a.seconds:g} s at {a.rate:g} Hz), {len(NUMERIC_COLUMNS) + 1 + len(TRUE_COLUMNS)} columns"
    )
    inputs = ticks(n, a.rate)
    gc.freeze()  # the pre-built inputs are not the recorder's: keep the collector from rescanning them
    base = baseline(inputs) / n * 1e6
    print(f"  baseline list.append(tuple)     {base:7.3f} us/tick")
    mem = run(FlightRecorder(with_truth=True), inputs) / n * 1e6
    print(f"  recorder, in memory             {mem:7.3f} us/tick  ({mem / base:5.1f}x baseline)")
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d) / "flight"
        rec = FlightRecorder(with_truth=True, journal=folder, metadata={"scenario": "bench"})
        journaled = run(rec, inputs) / n * 1e6
        size = (folder / "journal.arrows").stat().st_size
        verdict = "OK" if journaled <= TARGET_US else "OVER TARGET"
        print(
            f"  recorder, journaling            {journaled:7.3f} us/tick  ({journaled / base:5.1f}x baseline; "
            f"target <= {TARGET_US:g} us: {verdict}); journal {size / 1e6:.0f} MB"
        )
        start = time.perf_counter()
        written = rec.save(folder / "flight.parquet")
        save_s = time.perf_counter() - start
        print(
            f"  save -> flight.parquet          {save_s:7.3f} s once after landing ({written.rows} rows, "
            f"{(folder / 'flight.parquet').stat().st_size / 1e6:.0f} MB)"
        )
        m = min(n, round(600 * a.rate))
        lat = worst_ticks(Path(d) / "lat", inputs[:m])
        print(
            f"  single append over {m} ticks:  median {np.median(lat):.2f} us, p99.9 {np.percentile(lat, 99.9):.1f} us, "
            f"max {lat.max():.0f} us (a flush every {0.25 * a.rate:.0f} ticks)"
        )


if __name__ == "__main__":
    main()
