"""Metrics and report speed on a one-hour 240 Hz log (864,000 rows), the issue's targets: <= 1 s and <= 10 s.

The log is synthetic but shaped like a flight (a step response that settles, a swing that decays, a
disturbance every ten minutes, noise, a slowly converging mass estimate, a gain change) and is written by the
product's own Parquet writer. Printed, each measured in this run:
- baseline: ``pyarrow.parquet.read_table`` of the file (the I/O any reader pays);
- ``read_log`` + ``compute_metrics`` in process, and ``swingfree metrics LOG --json`` end to end (a new
  process: interpreter start and imports included);
- ``render_report`` in process (log read included), and ``swingfree report LOG`` end to end.
Usage: .venv/bin/python benchmarks/report_speed.py [--hours 1] [--rate 240] [--keep DIR]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from app.recording.flight_result import flight_metadata
from app.recording.journal import log_schema, write_parquet
from app.recording.logfile import read_log
from app.recording.report import render_report
from core.log_schema import GAIN_COLUMNS, NUMERIC_COLUMNS, TRUE_COLUMNS
from core.metrics import compute_metrics
from core.params import Gains, as_dict
from core.scenarios import case

METRICS_TARGET_S = 1.0
REPORT_TARGET_S = 10.0


def synthetic_log(path: Path, hours: float, rate: float) -> int:
    n = round(hours * 3600 * rate)
    t = np.arange(n) / rate
    rng = np.random.default_rng(7)
    sc = case(1)
    cols: dict[str, np.ndarray] = {"t": t}
    start, target = sc.q0, sc.target
    for k, axis in enumerate("xyz"):
        settle = np.exp(-t / (1.5 + k))
        cols[axis] = target[k] + (start[k] - target[k]) * settle + 0.004 * rng.standard_normal(n)
        cols[f"{axis}_d"] = np.full(n, target[k])
        cols[f"d{axis}"] = np.gradient(cols[axis], t)
    kick = np.mod(t, 600.0)
    for k, axis in enumerate(("gamma_x", "gamma_y")):
        amp = np.radians(20.0 + 5 * k) * np.exp(-kick / 12.0)
        cols[axis] = amp * np.sin(2 * np.pi * 0.48 * kick) + np.radians(0.2) * rng.standard_normal(n)
        cols[f"d{axis}"] = np.gradient(cols[axis], t)
    cols["f_x"] = -2.0 * (cols["x"] - cols["x_d"]) + 0.05 * rng.standard_normal(n)
    cols["f_y"] = -2.0 * (cols["y"] - cols["y_d"]) + 0.05 * rng.standard_normal(n)
    cols["f_z"] = 10.64 + 0.1 * rng.standard_normal(n)
    cols["mp_hat"] = 0.0761 * (1 - np.exp(-t / 40.0))
    cols["cx_hat"] = 0.2 * (1 - np.exp(-t / 5.0))
    cols["cy_hat"] = 0.2 * (1 - np.exp(-t / 5.0))
    cols["cz_hat"] = 0.3 * (1 - np.exp(-t / 5.0))
    gains = as_dict(Gains())
    for name in GAIN_COLUMNS:
        cols[name] = np.full(n, gains[name.removeprefix("gain_")])
    cols["gain_k_px"][t >= 1800.0] = 5.2
    for name in TRUE_COLUMNS:
        base = name.removeprefix("true_")
        cols[name] = cols[base] if base in cols else np.full(n, 0.0761)
    schema = log_schema(with_truth=True)
    arrays = [pa.array(cols[c]) for c in NUMERIC_COLUMNS]
    arrays.append(pa.array(np.full(n, "track", dtype=object), type=pa.string()))
    arrays += [pa.array(cols[c]) for c in TRUE_COLUMNS]
    table = pa.Table.from_arrays(arrays, schema=schema)
    meta = flight_metadata(sc, "adaptive", "sim")
    meta["control_rate"] = rate
    meta["duration"] = float(t[-1])
    events = [
        {"t": float(s), "kind": "disturbance", "details": {"dgamma_x": 1.7}}
        for s in np.arange(600, t[-1], 600)
    ]
    events.append({"t": 1800.0, "kind": "gain_change", "details": {"changed": {"k_px": [4.9, 5.2]}}})
    write_parquet(path, lambda: table.to_batches(max_chunksize=60), schema, meta, events, recovered=False)
    return n


def best_of(fn, repeat: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def cli(*args: str) -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "app.cli", *args], check=True, capture_output=True)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--rate", type=float, default=240.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--keep", type=Path, default=None, help="write the log and report into this folder")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        folder = a.keep or Path(d)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / "flight.parquet"
        n = synthetic_log(path, a.hours, a.rate)
        print(f"log: {n} rows ({a.hours:g} h at {a.rate:g} Hz), {path.stat().st_size / 1e6:.0f} MB")
        base = best_of(lambda: pq.read_table(path), a.repeat)
        print(f"  baseline pq.read_table                {base:6.3f} s")

        def metrics() -> None:
            log = read_log(path)
            compute_metrics(log.frame, t0=0.0)

        log = read_log(path)
        only = best_of(lambda: compute_metrics(log.frame, t0=0.0), a.repeat)
        m = best_of(metrics, a.repeat)
        verdict = "OK" if m <= METRICS_TARGET_S else "OVER TARGET"
        print(f"  compute_metrics alone                 {only:6.3f} s")
        print(
            f"  read_log + compute_metrics            {m:6.3f} s  ({m / base:4.1f}x baseline; "
            f"target <= {METRICS_TARGET_S:g} s: {verdict})"
        )
        m_cli = min(cli("metrics", str(path), "--json") for _ in range(a.repeat))
        print(f"  swingfree metrics LOG --json          {m_cli:6.3f} s  (new process, imports included)")

        def report() -> None:
            (folder / "report.html").write_text(render_report([read_log(path)]))

        r = best_of(report, a.repeat)
        verdict = "OK" if r <= REPORT_TARGET_S else "OVER TARGET"
        print(
            f"  read_log + render_report              {r:6.3f} s  ({r / base:4.1f}x baseline; "
            f"target <= {REPORT_TARGET_S:g} s: {verdict}); {(folder / 'report.html').stat().st_size / 1e6:.1f} MB HTML"
        )
        r_cli = min(cli("report", str(path), "--out", str(folder / "cli.html")) for _ in range(a.repeat))
        print(f"  swingfree report LOG                  {r_cli:6.3f} s  (new process, imports included)")


if __name__ == "__main__":
    main()
