"""Simulator speed: simulated seconds per wall second for case 1 (adaptive, 30 s, 1 kHz physics and control).

Prints the step-by-step headless flight (``app.sim.headless.fly_sim``: the compiled kernels called tick by tick
through the dataclass API, recording included) and the compiled engine (``app.sim.headless.fly_engine``, every
tick kept) beside a straightforward implementation measured in the same run (``numpy.linalg.solve`` of
``M_c`` at every RK4 stage, no recording), their ratios, and microseconds per controller step. The paper's
model (``scenario.limits=paper``). Target: at least 50x real time for fly_sim; see batch_speed.py for more.
Usage: .venv/bin/python benchmarks/sim_speed.py [--seconds 30] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from app.sim.headless import fly_engine, fly_sim
from core.controllers.adaptive import AdaptiveController, AdaptiveState
from core.controllers.base import Measurement
from core.model import accelerations_by_solve
from core.scenarios import apply_overrides, case


def straightforward(seconds: float) -> float:
    """Case 1 with an array-based RK4 that solves M_c at every stage; returns wall seconds."""
    sc = case(1)
    p, g = sc.plant, sc.gains
    ctrl = AdaptiveController(m_q=p.m_q, g=p.g)
    state = AdaptiveState()
    x = np.array(sc.q0 + sc.dq0, dtype=float)
    dt = 1e-3

    def deriv(x: np.ndarray, f: tuple[float, float, float]) -> np.ndarray:
        return np.concatenate([x[5:], accelerations_by_solve(x[:5], x[5:], f, p)])

    start = time.perf_counter()
    for _ in range(round(seconds / dt)):
        meas = Measurement(tuple(x[:5]), tuple(x[5:]))  # type: ignore[arg-type]
        out, state = ctrl.step(state, meas, sc.target, g, dt)
        f = out.force
        k1 = deriv(x, f)
        k2 = deriv(x + 0.5 * dt * k1, f)
        k3 = deriv(x + 0.5 * dt * k2, f)
        k4 = deriv(x + dt * k3, f)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return time.perf_counter() - start


def product(seconds: float) -> float:
    sc = apply_overrides(case(1), {"scenario.duration": seconds, "scenario.limits": "paper"})
    start = time.perf_counter()
    fly_sim(sc, "adaptive")
    return time.perf_counter() - start


def engine(seconds: float) -> float:
    sc = apply_overrides(case(1), {"scenario.duration": seconds, "scenario.limits": "paper"})
    start = time.perf_counter()
    fly_engine(sc, "adaptive")
    return time.perf_counter() - start


def controller_step_us(n: int = 100_000) -> float:
    sc = case(1)
    ctrl = AdaptiveController()
    state = AdaptiveState()
    meas = Measurement((0.1, 0.2, -1.6, 0.05, -0.02), (0.3, -0.1, 0.02, 0.2, 0.1))
    start = time.perf_counter()
    for _ in range(n):
        _, state = ctrl.step(state, meas, sc.target, sc.gains, 1e-3)
    return (time.perf_counter() - start) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    base = min(straightforward(min(args.seconds, 10.0)) for _ in range(max(1, args.repeat // 2))) / min(
        args.seconds, 10.0
    )
    prod = min(product(args.seconds) for _ in range(args.repeat)) / args.seconds
    engine(0.5)  # load the compiled flight
    eng = min(engine(args.seconds) for _ in range(args.repeat)) / args.seconds
    print(f"straightforward (np.linalg.solve per RK4 stage): {1 / base:7.1f}x real time")
    print(f"swingfree fly_sim (kernels tick by tick, rec.):  {1 / prod:7.1f}x real time   target >= 50x")
    print(f"compiled engine (fly_engine, ticks kept):        {1 / eng:7.1f}x real time")
    print(f"ratio fly_sim / straightforward:                 {base / prod:7.1f}")
    print(f"adaptive controller step:                        {controller_step_us():7.2f} us")


if __name__ == "__main__":
    main()
