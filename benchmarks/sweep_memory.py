"""Peak memory of ``swingfree sweep`` against the number of flights: it must not grow with it.

Runs the real CLI as a fresh process (``python -m app.cli sweep``, the local engine, the report on) for a
Monte Carlo over a 10 x 10 grid of gains (``--vary gains.k_dgx``, ``--vary gains.k_px``, ``--random
plant.m_p``), so that the report draws its heat maps, histograms and ranked rows. Every flight is case 1
under the default vehicle limits (the station), ``--duration`` s long (10 s). For each N it prints:

- the process's peak RSS (``os.wait4``'s ``ru_maxrss`` of that child alone), in MB (10^6 bytes);
- simulated s per wall s: the sweep's own (``sweep.json``: flights flown, without the start-up and the
  report) and the whole process's (start-up, imports, kernels from the cache, flights, report);
- the table's size on disk and its row groups;
- the load average before and after (the machine is shared).

Target (issue 27): 1,000,000 flights of 10 s within 1 GB (1000 MB) of peak RSS.
Usage: .venv/bin/python benchmarks/sweep_memory.py [--sizes 2000,20000] [--flights 1000000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
GRID = 100  # 10 x 10 grid points; N / GRID samples each
TARGET_MB = 1000.0


def loadavg() -> str:
    return Path("/proc/loadavg").read_text().split(" ")[0] if Path("/proc/loadavg").exists() else "?"


def sweep_command(n: int, duration: float, out: Path) -> list[str]:
    samples = max(1, n // GRID)
    return [
        sys.executable, "-m", "app.cli", "sweep", "--duration", f"{duration:g}",
        "--vary", "gains.k_dgx=0.5:2:10", "--vary", "gains.k_px=2:5:10",
        "--random", "plant.m_p=U(0.05,0.3)", "--samples", str(samples), "--out", str(out),
    ]  # fmt: skip


def run_one(n: int, duration: float, folder: Path) -> dict[str, float | int | str]:
    """Fly a sweep of about ``n`` flights (a multiple of the grid) in a fresh process and measure it."""
    out = folder / f"n{n}"
    load_before = loadavg()
    start = time.perf_counter()
    proc = subprocess.Popen(
        sweep_command(n, duration, out),
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    _, status, usage = os.wait4(proc.pid, 0)  # this child's own peak RSS, whatever ran before it
    wall = time.perf_counter() - start
    err = proc.stderr.read().decode() if proc.stderr is not None else ""
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"sweep of {n} flights failed: {err.strip().splitlines()[-1:]}")
    info = json.loads((out / "sweep.json").read_text())
    meta = pq.ParquetFile(out / "sweep.parquet").metadata
    flights = int(info["flights_done"])
    return {
        "flights": flights,
        "peak_mb": usage.ru_maxrss * 1024 / 1e6,  # ru_maxrss is in KiB on Linux
        "sweep_rate": float(info["simulated_s_per_wall_s"]),
        "process_rate": flights * duration / wall,
        "wall_s": wall,
        "table_mb": (out / "sweep.parquet").stat().st_size / 1e6,
        "row_groups": meta.num_row_groups,
        "load": f"{load_before} -> {loadavg()}",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="2000,20000", help="numbers of flights, comma-separated")
    ap.add_argument("--flights", type=int, default=None, help="one more, larger size (the target: 1000000)")
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per flight (default 10)")
    ap.add_argument("--keep", action="store_true", help="keep the sweep folders (printed)")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()] + ([args.flights] if args.flights else [])
    if any(n < GRID for n in sizes):
        raise SystemExit(f"every size must be at least {GRID} flights (the grid)")
    folder = Path(tempfile.mkdtemp(prefix="sweep_memory_"))
    print(f"cores {os.cpu_count()}, flights of {args.duration:g} s, folders under {folder}")
    print(
        f"{'flights':>9} {'peak RSS MB':>12} {'sweep sim-s/s':>14} {'process sim-s/s':>16} {'wall s':>8} "
        f"{'table MB':>9} {'row groups':>10}  load average (1 min) before -> after"
    )
    rows = []
    for n in sizes:
        r = run_one(n, args.duration, folder)
        rows.append(r)
        print(
            f"{r['flights']:>9} {r['peak_mb']:>12.0f} {r['sweep_rate']:>14.0f} {r['process_rate']:>16.0f} "
            f"{r['wall_s']:>8.1f} {r['table_mb']:>9.1f} {r['row_groups']:>10}  {r['load']}",
            flush=True,
        )
    small, large = rows[0], rows[-1]
    growth = (float(large["peak_mb"]) - float(small["peak_mb"])) / max(
        1, int(large["flights"]) - int(small["flights"])
    )
    print(
        f"peak RSS grows {growth * 1e3:.3f} kB per flight between {small['flights']} and {large['flights']} "
        f"flights; extrapolated to 1,000,000: {float(small['peak_mb']) + growth * (1e6 - int(small['flights'])):.0f} MB "
        f"(target <= {TARGET_MB:.0f} MB)"
    )
    if not args.keep:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
