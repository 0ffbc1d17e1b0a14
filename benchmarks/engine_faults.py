"""What the mocap faults cost in the compiled engine, and what the engine gains over the Python station.

Flies the same batch of case-1 flights (20 s at 1000 Hz, vehicle limits, varied position gains) in one
process, after a warm-up that compiles every variant:

- the **baseline**: the plain engine flight on the true state (``core.engine.run_batch``, no faults);
- noise (3 mm) + latency (12 ms): the supervised flight through frames, gate, estimator and failsafes;
- noise + latency + a 0.3 s mocap loss (hold) + a 0.5 s payload loss (degraded);
- one flight of the last kind through the Python station (``app.station.sim_port.fly_supervised``), the
  path ``swingfree fly`` takes, for the ratio of the compiled supervised flight to it.

Prints simulated seconds per wall second and each variant's ratio to the baseline.
Usage: .venv/bin/python benchmarks/engine_faults.py [--flights N] [--threads T]   (the machine is shared)
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time

from app.station.settings import LiveSettings
from app.station.sim_port import fly_supervised
from core.engine import FlightSpec, run_batch
from core.scenarios import Scenario, apply_overrides, case

DURATION = 20.0
VARIANTS: dict[str, dict[str, object]] = {
    "no faults, true state (baseline)": {},
    "noise 3 mm + latency 12 ms": {"scenario.mocap_noise": 0.003, "scenario.mocap_latency": 0.012},
    "noise + latency + mocap loss + payload loss": {
        "scenario.mocap_noise": 0.003,
        "scenario.mocap_latency": 0.012,
        "scenario.mocap_loss": "8:0.3",
        "scenario.payload_loss": "12:0.5",
    },
}


def scenario(over: dict[str, object]) -> Scenario:
    base = {"scenario.limits": "vehicle", "scenario.duration": DURATION}
    return apply_overrides(case(1), {**base, **over})


def specs(base: Scenario, n: int) -> list[FlightSpec]:
    out = []
    for i in range(n):
        k = 4.0 + 2.0 * i / max(1, n - 1)
        out.append(FlightSpec(apply_overrides(base, {"gains.k_px": k, "gains.k_py": k}), "adaptive", seed=i))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", type=int, default=100)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    print(
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.flights} flights of {DURATION:g} s"
    )
    batches = {name: specs(scenario(over), args.flights) for name, over in VARIANTS.items()}
    for batch in batches.values():  # compile (or load) every variant first
        run_batch(
            [dataclasses.replace(batch[0], scenario=dataclasses.replace(batch[0].scenario, duration=0.2))]
        )
    rates: dict[str, float] = {}
    for name, batch in batches.items():
        t = time.perf_counter()
        summary = run_batch(batch, threads=args.threads)
        wall = time.perf_counter() - t
        rates[name] = args.flights * DURATION / wall
        ok = int(summary.columns["ok"].sum())
        print(f"{name:45s} {rates[name]:9.0f} sim s/wall s  {wall:6.2f} s  ok {ok}/{args.flights}")
    base = rates["no faults, true state (baseline)"]
    for name, rate in rates.items():
        print(f"  ratio to baseline: {name:45s} {rate / base:5.2f}")
    last = batches["noise + latency + mocap loss + payload loss"][0].scenario
    t = time.perf_counter()
    fly_supervised(last, "adaptive", LiveSettings())
    station = DURATION / (time.perf_counter() - t)
    t = time.perf_counter()
    run_batch([FlightSpec(last, "adaptive")], threads=1)
    one = DURATION / (time.perf_counter() - t)
    print(
        f"one faulty flight: Python station {station:.0f} sim s/wall s, engine (1 thread) {one:.0f}: {one / station:.0f}x"
    )


if __name__ == "__main__":
    main()
