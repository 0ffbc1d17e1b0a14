"""What the richer plant costs in the compiled engine: wind, Dryden turbulence and the hybrid cable.

Flies the same batch of case-1 flights (30 s, varied position gains) four ways, in one process, after a
warm-up that compiles every variant:

- the **baseline**: the paper's model in still air with the rigid cable (``core.engine.run_batch``);
- a mean wind only (``scenario.wind = 1.5,0,0``);
- mean wind + moderate Dryden turbulence + a gust, rigid cable;
- the same air with ``scenario.cable = hybrid``.

Prints simulated seconds per wall second and each variant's ratio to the baseline, plus the cost of drawing
a flight's turbulence alone (``core.wind.wind_series``, 30 s at 100 Hz).
Usage: .venv/bin/python benchmarks/richer_plant.py [--flights N] [--threads T]   (the machine is shared)
"""

from __future__ import annotations

import argparse
import os
import time

from core.engine import FlightSpec, run_batch
from core.scenarios import Scenario, apply_overrides, case
from core.wind import WindSpec, dryden_low_altitude, wind_series

VARIANTS: dict[str, dict[str, object]] = {
    "still air, rigid (baseline)": {},
    "mean wind, rigid": {"scenario.wind": "1.5,0,0"},
    "wind + turbulence + gust, rigid": {
        "scenario.wind": "1.5,0,0",
        "scenario.turbulence": "moderate",
        "scenario.gust": "10:2:0,1.5,0",
    },
    "wind + turbulence + gust, hybrid": {
        "scenario.wind": "1.5,0,0",
        "scenario.turbulence": "moderate",
        "scenario.gust": "10:2:0,1.5,0",
        "scenario.cable": "hybrid",
    },
}


def specs(base: Scenario, n: int) -> list[FlightSpec]:
    out = []
    for i in range(n):
        k = 4.0 + 2.0 * i / max(1, n - 1)
        sc = apply_overrides(base, {"gains.k_px": k, "gains.k_py": k})
        out.append(FlightSpec(sc, "adaptive", seed=i))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=40)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    print(
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.flights} flights of 30 s each"
    )
    batches = {name: specs(apply_overrides(case(1), over), args.flights) for name, over in VARIANTS.items()}
    for b in batches.values():  # compile (or load from the cache) every variant
        run_batch(b[:2], threads=args.threads)
    rates: dict[str, float] = {}
    for name, b in batches.items():
        t = time.perf_counter()
        summary = run_batch(b, threads=args.threads)
        wall = time.perf_counter() - t
        rates[name] = 30.0 * len(b) / wall
        slack = float(summary.columns["slack_fraction"].mean())
        print(f"{name:34s} {rates[name]:10.0f} sim s / wall s   mean slack_fraction {slack:.4f}")
    base = rates["still air, rigid (baseline)"]
    for name, r in rates.items():
        print(f"  {name:34s} {r / base:5.2f} x the baseline's speed")
    spec = WindSpec(mean=(1.5, 0.0, 0.0), turbulence=dryden_low_altitude("moderate"))
    wind_series(spec, 0, 30.0)
    t = time.perf_counter()
    for s in range(200):
        wind_series(spec, s, 30.0)
    print(f"turbulence for one 30 s flight (3002 samples): {(time.perf_counter() - t) / 200 * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
