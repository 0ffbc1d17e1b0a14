"""A sweep against the batch it flies: ``swingfree sweep`` of N flights beside the bare ``run_batch`` of the
same N specs, in this process, turn about, so that both meet the same load (the machine is shared).

The sweep is the real command (``app.cli.main(["sweep", ..., "--no-report"])``): parsing, the lazy specs,
the chunks of the local engine, the rows streamed to ``sweep.parquet`` and ``sweep.json``; the clock runs
from the call to its return. The bare batch is ``core.engine.run_batch`` of the same specs (built
beforehand, not timed) in one call. Both fly case 1 under the default vehicle limits (the station), over a
10 x 10 grid of gains with the payload mass drawn (``--random plant.m_p``). Rates in simulated s per wall s.

Target (issue 27): the sweep reaches at least 0.9 of the batch. Also printed, being steadier on a shared
machine than two threads that other processes preempt:

- the same pair on one thread (``run_sweep`` on ``LocalEngine(threads=1)``): the sweep's serial cost alone;
- the share of two threads' time lost to the batch handing each thread a contiguous block, computed from
  each flight's own time on one thread: in blocks as the flights come, and dealt in turn (``engines.dealt``);
- where the sweep's own time goes (CPU per flight: building the specs; the engine's records, which the
  bare batch builds too; the rows).
Usage: .venv/bin/python benchmarks/sweep_speed.py [--flights 1000] [--duration 10] [--rounds 5]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

TARGET_RATIO = 0.9
GRID = ("gains.k_dgx=0.5:2:10", "gains.k_px=2:5:10")
DRAW = "plant.m_p=U(0.05,0.3)"


def load() -> str:
    return f"{os.getloadavg()[0]:.2f}"


def sweep_args(n: int, duration: float, out: Path) -> list[str]:
    return [
        "sweep", "--duration", f"{duration:g}", "--vary", GRID[0], "--vary", GRID[1], "--random", DRAW,
        "--samples", str(max(1, n // 100)), "--no-report", "--out", str(out),
    ]  # fmt: skip


@dataclass
class Round:
    load: str
    bare: float  # simulated s per wall s
    sweep: float
    sweep_json: float  # the sweep's own figure (sweep.json: from its first chunk to its last row)

    @property
    def ratio(self) -> float:
        return self.sweep / self.bare


def blocks_lost(cost: np.ndarray, chunk: int, threads: int, dealt: bool) -> float:
    """The share of ``threads`` threads' time spent waiting when each chunk of flights of single-thread cost
    ``cost`` (s) is split into one contiguous block per thread (``dealt``: the flights dealt in turn first)."""
    span = 0.0
    for start in range(0, cost.size, chunk):
        part = cost[start : start + chunk]
        blocks = [part[r::threads] for r in range(threads)] if dealt else np.array_split(part, threads)
        span += max(float(b.sum()) for b in blocks)
    return 1.0 - cost.sum() / threads / span


def one_thread(spec: Any, specs: list[Any], folder: Path) -> tuple[float, float]:
    """Wall s of the bare batch and of the sweep (``run_sweep``, no report) on one thread."""
    from app.batch.engines import LocalEngine
    from app.batch.sweep import run_sweep
    from core.engine import run_batch

    t0 = time.perf_counter()
    run_batch(specs, threads=1)
    bare = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_sweep(spec, LocalEngine(threads=1), folder, report=False)
    return bare, time.perf_counter() - t0


def measure(n: int, duration: float, rounds: int) -> tuple[list[Round], dict[str, float]]:
    """``rounds`` pairs (bare batch, then sweep), the single-thread pairs, the block losses and the sweep's
    costs per flight in us."""
    import json

    from app.batch.spec import SweepSpec, parse_random, parse_vary
    from app.batch.sweep import chunk_table, flight_chunks, metric_columns, table_schema
    from app.cli import main
    from core.engine import flight_records, run_batch

    spec = SweepSpec(
        case=1,
        controller="adaptive",
        base={"scenario.duration": duration},
        vary=tuple(parse_vary(v) for v in GRID),
        random=(parse_random(DRAW),),
        samples=max(1, n // 100),
    )
    tmp = Path(tempfile.mkdtemp(prefix="sweep_speed_"))
    start = time.process_time()
    chunks = list(flight_chunks(spec, 256))
    costs = {"specs": (time.process_time() - start) / spec.n_flights * 1e6}
    specs = [s for c in chunks for s in c.specs]
    start = time.process_time()
    flight_records(specs)
    costs["records"] = (time.process_time() - start) / len(specs) * 1e6
    summary = run_batch(chunks[0].specs)  # also loads the kernels
    schema = table_schema(spec, metric_columns(spec))
    start = time.process_time()
    for _ in range(20):
        chunk_table(chunks[0], summary, schema)
    costs["rows"] = (time.process_time() - start) / 20 / len(chunks[0].specs) * 1e6
    del chunks
    out: list[Round] = []
    simulated = len(specs) * duration
    for k in range(rounds):
        before = load()
        t0 = time.perf_counter()
        run_batch(specs)
        bare = time.perf_counter() - t0
        folder = tmp / f"sweep{k}"
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            assert main(sweep_args(n, duration, folder)) == 0
        swept = time.perf_counter() - t0
        rate = float(json.loads((folder / "sweep.json").read_text())["simulated_s_per_wall_s"])
        out.append(Round(f"{before}-{load()}", simulated / bare, simulated / swept, rate))
    small = SweepSpec(**{**{f: getattr(spec, f) for f in spec.__slots__}, "samples": max(1, n // 200)})
    small_specs = [s for c in flight_chunks(small, small.n_flights) for s in c.specs]
    pairs = [one_thread(small, small_specs, tmp / f"one{k}") for k in range(rounds)]
    costs["one_thread_ratio"] = min(b for b, _ in pairs) / min(w for _, w in pairs)
    costs["one_thread_load"] = float(load())
    cost = np.array([best_wall(lambda s=s: run_batch([s], threads=1)) for s in small_specs])
    for dealt in (False, True):
        costs[f"lost_dealt_{dealt}"] = blocks_lost(cost, 256, 2, dealt)
    costs["lost_whole"] = blocks_lost(cost, cost.size, 2, False)
    return out, costs


def best_wall(fn: Any, repeat: int = 2) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def report(rounds: list[Round], costs: dict[str, float], n: int, duration: float) -> list[str]:
    best_bare = max(r.bare for r in rounds)
    best_sweep = max(r.sweep for r in rounds)
    lines = [
        f"sweep vs bare batch, {n} flights of {duration:g} s (station, vehicle limits), {len(rounds)} rounds:",
        *(
            f"  round {k}: bare {r.bare:7.0f}, sweep {r.sweep:7.0f} (sweep.json {r.sweep_json:7.0f}) simulated s "
            f"per wall s; sweep/batch {r.ratio:.3f}   load {r.load}"
            for k, r in enumerate(rounds)
        ),
        f"  best of each: bare {best_bare:.0f}, sweep {best_sweep:.0f}; sweep/batch {best_sweep / best_bare:.3f}, "
        f"median of the rounds' ratios {sorted(r.ratio for r in rounds)[len(rounds) // 2]:.3f}   "
        f"target >= {TARGET_RATIO}",
        f"  the sweep's own CPU per flight: specs {costs['specs']:.0f} us, rows {costs['rows']:.1f} us; the engine's "
        f"records (bare batch too) {costs['records']:.0f} us; a flight of {duration:g} s at the bare batch's best "
        f"rate takes {duration / best_bare * 1e6:.0f} us of wall time",
        f"  on one thread, {max(1, n // 200) * 100} flights (best of {len(rounds)} each): sweep/batch "
        f"{costs['one_thread_ratio']:.3f}   load {costs['one_thread_load']:.2f}",
        f"  two threads' time lost to contiguous blocks (from each flight's single-thread time): chunks of 256 as "
        f"they come {costs['lost_dealt_False']:.1%}, dealt in turn {costs['lost_dealt_True']:.1%}; the bare "
        f"batch of them all {costs['lost_whole']:.1%}",
    ]
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=10.0, help="s per flight (default 10)")
    ap.add_argument("--rounds", type=int, default=5, help="pairs, each short enough to meet one load")
    args = ap.parse_args()
    rounds, costs = measure(args.flights, args.duration, args.rounds)
    print("\n".join(report(rounds, costs, args.flights, args.duration)))


if __name__ == "__main__":
    main()
