"""Long flights in bounded memory (issue 27): the real CLI, ``swingfree fly --case 1 --duration D --no-report``,
for D = 300 and 3000 s (and 36000 s, ten hours, with ``--ten-hours``), each in a process of its own.

Printed per flight: the peak resident memory of that process (``ru_maxrss`` of its own rusage, from
``os.wait4``; the same figure ``resource.getrusage(RUSAGE_CHILDREN)`` gives for the largest child), the wall
time, simulated seconds per wall second, the log's size on disk and its bytes per tick (what
``app.recording.log_writer.LOG_BYTES_PER_TICK`` budgets for, with margin), and ``/proc/loadavg`` beside them
(the machine is shared: a busy one slows the flight, not its memory). The target: the ten-hour flight within
600 MB, its log on disk. Before issue 27 (one record array of every tick): 0.77 GB at 300 s, 4.0 GB at
3000 s, a MemoryError at 20000 s.

Usage: .venv/bin/python benchmarks/long_flight.py [--ten-hours] [--durations 300,3000] [--report] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET_MB = 600.0
TEN_HOURS_S = 36000.0


def loadavg() -> str:
    try:
        return Path("/proc/loadavg").read_text().strip()
    except OSError:
        return "n/a"


def fly(duration: float, out: Path, report: bool) -> tuple[float, float, int]:
    """One ``swingfree fly`` in a new process: (peak RSS in MB, wall time in s, exit status)."""
    args = [sys.executable, "-m", "app.cli", "fly", "--case", "1", "--duration", f"{duration:g}"]
    args += ["--out", str(out)] + ([] if report else ["--no-report"])
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with tempfile.TemporaryFile() as err:  # a file, not a pipe: wait4 below must not wait on a full pipe
        start = time.perf_counter()
        proc = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=err)
        _, status, usage = os.wait4(proc.pid, 0)  # this child's own rusage
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            err.seek(0)
            text = err.read().decode(errors="replace").strip()
            print(f"  swingfree fly --duration {duration:g} failed ({proc.returncode}): {text}")
    return usage.ru_maxrss / 1024.0, wall, proc.returncode  # ru_maxrss: KiB on Linux


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ten-hours", action="store_true", help="also fly 36000 s (about a minute here)")
    ap.add_argument("--durations", default="300,3000", help="flight lengths in s (default 300,3000)")
    ap.add_argument("--report", action="store_true", help="write report.html too (a decimated copy)")
    ap.add_argument("--keep", type=Path, default=None, help="fly into this folder and keep the logs")
    a = ap.parse_args()
    durations = [float(d) for d in a.durations.split(",") if d]
    if a.ten_hours:
        durations.append(TEN_HOURS_S)
    print(f"swingfree fly --case 1 --duration D {'' if a.report else '--no-report'} (a new process each)")
    print(f"loadavg before: {loadavg()}")
    with tempfile.TemporaryDirectory() as tmp:
        root = a.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        fly(0.3, root / "warm", report=False)  # the kernels loaded once into their cache, not timed
        for d in durations:
            out = root / f"fly-{d:g}"
            peak, wall, status = fly(d, out, a.report)
            log = out / "flight.parquet"
            size = log.stat().st_size if log.exists() else 0
            ticks = round(d * 1000) + 1
            verdict = ""
            if d >= TEN_HOURS_S:
                ok = status == 0 and size > 0 and peak <= TARGET_MB
                verdict = f"  target <= {TARGET_MB:g} MB with the log on disk: {'OK' if ok else 'MISSED'}"
            print(
                f"D = {d:7g} s: peak RSS {peak:7.1f} MB, wall {wall:7.1f} s ({d / wall:6.0f} sim s/s), "
                f"log {size / 1e6:7.1f} MB ({size / ticks:5.1f} B/tick){verdict}  [loadavg {loadavg()}]"
            )
            if not a.keep:
                log.unlink(missing_ok=True)
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    print(f"largest child's peak RSS (RUSAGE_CHILDREN): {children:.1f} MB")


if __name__ == "__main__":
    main()
