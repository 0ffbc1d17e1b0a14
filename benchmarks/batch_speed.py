"""Speed of the compiled engine beside today's pure-Python simulator, measured in one run.

Prints, in simulated seconds per wall second (``x real time`` for one flight):

- the **baseline**: the pure-Python ``fly_sim`` as it was before the engine (closed-form accelerations,
  unrolled RK4, the adaptive law and the LQR in Python, the recorder on), copied below and labelled
  ``BASELINE``; the engine's trajectories are checked against it (max |difference| over 30 s);
- one case-1 flight in the engine (``core.engine.run_flight``, every tick kept);
- ``swingfree fly`` end to end (120 s of case 1, paper limits, log and metrics written; in-process after a
  warm-up, and as a fresh process), and with the default vehicle limits (the compiled station) beside the
  Python station (``fly_supervised``) it replaces;
- batches of 100, 1000 and 10,000 flights (``core.engine.run_batch``, case 1 with varied gains), and of 1000
  under vehicle limits: the law alone under the limits, and as the station flies them (sweeps and tune);
- ``swingfree sweep`` of N flights beside the bare batch of the same N specs, turn about (``sweep_speed.py``);
- the compile time cold (an empty ``NUMBA_CACHE_DIR``) and from the cache (a second process);
- one adaptive step through the public API (``AdaptiveController.step``) beside the baseline's.

Targets (2-core machine): one flight >= 2000x; fly of 120 s >= 300x including the log; batch of 1000
>= 15,000 simulated s per wall s, as the station too (issue 27); a sweep >= 0.9 of the batch it flies;
from the cache, a second run starts in < 2 s.
Usage: .venv/bin/python benchmarks/batch_speed.py [--quick]   (the machine is shared: the load is printed)
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import sweep_speed  # benchmarks/sweep_speed.py, beside this file

from app.recording.flight_result import FlightResult, flight_metadata
from app.recording.recorder import FlightRecorder
from app.sim.headless import fly_engine
from core.controllers.adaptive import AdaptiveController, AdaptiveState
from core.controllers.base import NO_ESTIMATES, ControlOutput, Estimates, Measurement
from core.controllers.lqr import LQRController
from core.engine import FlightSpec, run_batch, run_flight
from core.loop import LoopInput, initial_loop_state, loop_step
from core.params import Gains, PlantParams
from core.scenarios import Scenario, apply_overrides, case, validate

ROOT = Path(__file__).resolve().parents[1]
Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]


# ========================================================================================================
# BASELINE: the pure-Python simulator as it was before the compiled engine (core/model.py, core/plant.py,
# core/controllers/*.py and app/flight.fly_sim of git 4b3284f). Kept only as the reference to beat.
# ========================================================================================================


def baseline_accelerations(
    q: Sequence[float], dq: Sequence[float], f: Sequence[float], p: PlantParams
) -> Vec5:
    """Generalised accelerations ``ddq`` of eq (1) for the world force ``f = [f_x, f_y, f_z]`` in N.

    Closed form: the pendulum equations decouple after eliminating the quadrotor acceleration, because
    ``J^T J = diag(cos^2 gy, 1)`` for the cable direction Jacobian ``J``. Returns m/s^2 and rad/s^2.
    Equivalent to ``solve(M_c, f + f_d - C dq - G)``; singular at ``gamma_y = +-90 deg``.
    """
    gx, gy = q[3], q[4]
    xd, yd, zd, gxd, gyd = dq
    sx, cx = math.sin(gx), math.cos(gx)
    sy, cy = math.sin(gy), math.cos(gy)
    m_p, l = p.m_p, p.l
    mt = p.m_q + m_p
    # w = dJ/dt gamma_dot: the centripetal part of the payload acceleration per unit cable length.
    gxd2, gyd2, gxy2 = gxd * gxd, gyd * gyd, 2.0 * gxd * gyd
    wx = -sx * cy * (gxd2 + gyd2) - cx * sy * gxy2
    wy = -sy * gyd2
    wz = cx * cy * (gxd2 + gyd2) - sx * sy * gxy2
    mpl = m_p * l
    # Right-hand side of the translational equations: forces, drag, weight, payload centripetal reaction.
    r1x = f[0] - p.c_x * xd - mpl * wx
    r1y = f[1] - p.c_y * yd - mpl * wy
    r1z = f[2] - p.c_z * zd - mt * p.g - mpl * wz
    # Cable-direction Jacobian columns J0 = du/dgx, J1 = du/dgy.
    j0x, j0z = cx * cy, sx * cy
    j1x, j1y, j1z = -sx * sy, cy, cx * sy
    lwz_g = l * wz + p.g
    r2x = -mpl * (j0x * l * wx + j0z * lwz_g) - p.c_gx * gxd
    r2y = -mpl * (j1x * l * wx + j1y * l * wy + j1z * lwz_g) - p.c_gy * gyd
    k = mpl / mt
    denom = m_p * l * l * (p.m_q / mt)
    ggx = (r2x - k * (j0x * r1x + j0z * r1z)) / (denom * cy * cy)
    ggy = (r2y - k * (j1x * r1x + j1y * r1y + j1z * r1z)) / denom
    ax = (r1x - mpl * (j0x * ggx + j1x * ggy)) / mt
    ay = (r1y - mpl * (j1y * ggy)) / mt
    az = (r1z - mpl * (j0z * ggx + j1z * ggy)) / mt
    return (ax, ay, az, ggx, ggy)


def baseline_rk4(x: tuple[float, ...], force: Vec3, p: PlantParams, dt: float, n: int) -> tuple[float, ...]:
    """``n`` classical RK4 steps of ``dt`` s on ``x = q + dq`` with ``force`` held.

    The same arithmetic as a textbook RK4 on ``dq + accelerations``, unrolled over the ten
    state entries because this is the simulator's hot path (tests check the two agree to rounding).
    """
    h2, h6 = 0.5 * dt, dt / 6.0
    x0, x1, x2, x3, x4, v0, v1, v2, v3, v4 = x
    for _ in range(n):
        a1 = baseline_accelerations((x0, x1, x2, x3, x4), (v0, v1, v2, v3, v4), force, p)
        b0, b1, b2, b3, b4 = (
            v0 + h2 * a1[0],
            v1 + h2 * a1[1],
            v2 + h2 * a1[2],
            v3 + h2 * a1[3],
            v4 + h2 * a1[4],
        )
        a2 = baseline_accelerations(
            (x0 + h2 * v0, x1 + h2 * v1, x2 + h2 * v2, x3 + h2 * v3, x4 + h2 * v4),
            (b0, b1, b2, b3, b4),
            force,
            p,
        )
        c0, c1, c2, c3, c4 = (
            v0 + h2 * a2[0],
            v1 + h2 * a2[1],
            v2 + h2 * a2[2],
            v3 + h2 * a2[3],
            v4 + h2 * a2[4],
        )
        a3 = baseline_accelerations(
            (x0 + h2 * b0, x1 + h2 * b1, x2 + h2 * b2, x3 + h2 * b3, x4 + h2 * b4),
            (c0, c1, c2, c3, c4),
            force,
            p,
        )
        d0, d1, d2, d3, d4 = (
            v0 + dt * a3[0],
            v1 + dt * a3[1],
            v2 + dt * a3[2],
            v3 + dt * a3[3],
            v4 + dt * a3[4],
        )
        a4 = baseline_accelerations(
            (x0 + dt * c0, x1 + dt * c1, x2 + dt * c2, x3 + dt * c3, x4 + dt * c4),
            (d0, d1, d2, d3, d4),
            force,
            p,
        )
        x0 += h6 * (v0 + 2.0 * (b0 + c0) + d0)
        x1 += h6 * (v1 + 2.0 * (b1 + c1) + d1)
        x2 += h6 * (v2 + 2.0 * (b2 + c2) + d2)
        x3 += h6 * (v3 + 2.0 * (b3 + c3) + d3)
        x4 += h6 * (v4 + 2.0 * (b4 + c4) + d4)
        v0 += h6 * (a1[0] + 2.0 * (a2[0] + a3[0]) + a4[0])
        v1 += h6 * (a1[1] + 2.0 * (a2[1] + a3[1]) + a4[1])
        v2 += h6 * (a1[2] + 2.0 * (a2[2] + a3[2]) + a4[2])
        v3 += h6 * (a1[3] + 2.0 * (a2[3] + a3[3]) + a4[3])
        v4 += h6 * (a1[4] + 2.0 * (a2[4] + a3[4]) + a4[4])
    return (x0, x1, x2, x3, x4, v0, v1, v2, v3, v4)


def baseline_rho(s: float) -> float:
    if s > 0.5 * math.pi:
        return 1.0
    if s < -0.5 * math.pi:
        return -1.0
    return math.sin(s)


def baseline_error_barrier(e: float, eps: float) -> float:
    e_eff = min(abs(e), 0.999 * eps)
    gap = eps * eps - e_eff * e_eff
    return 2.0 * eps * eps / (gap * gap)


@dataclasses.dataclass(frozen=True, slots=True)
class BaselineAdaptive:
    """The adaptive law of eqs 16-22 in Python (error barrier, ``s_z`` in ``Delta_z``)."""

    m_q: float = 1.0082
    g: float = 9.81

    @property
    def name(self) -> str:
        return "adaptive"

    def initial_state(self) -> AdaptiveState:
        return AdaptiveState()

    def estimates(self, state: AdaptiveState) -> Estimates:
        return Estimates(state.m_p_hat, state.c_x_hat, state.c_y_hat, state.c_z_hat)

    def step(
        self, state: AdaptiveState, meas: Measurement, target: Vec3, gains: Gains, dt: float
    ) -> tuple[ControlOutput, AdaptiveState]:
        x, y, z, _gx, _gy = meas.q
        xd, yd, zd, gxd, gyd = meas.dq
        e_x, e_y, e_z = x - target[0], y - target[1], z - target[2]
        k = gains
        s_x = baseline_error_barrier(e_x, k.eps_x)
        s_y = baseline_error_barrier(e_y, k.eps_y)
        s_z = baseline_error_barrier(e_z, k.eps_z)
        delta_x = k.kappa_x * s_x * e_x
        delta_y = k.kappa_y * s_y * e_y
        delta_z = k.kappa_z * s_z * e_z
        weight_hat = (self.m_q + state.m_p_hat) * self.g
        f_x = -k.k_px * e_x - k.k_dx * xd - delta_x + k.k_dgx * gxd + xd * state.c_x_hat
        f_y = -k.k_py * e_y - k.k_dy * yd - delta_y + k.k_dgy * gyd + yd * state.c_y_hat
        f_z = -k.k_pz * e_z - k.k_dz * zd - delta_z + weight_hat + zd * state.c_z_hat
        w_x = k.alpha * xd + baseline_rho(0.5 * e_x)
        w_y = k.alpha * yd + baseline_rho(0.5 * e_y)
        w_z = k.alpha * zd + baseline_rho(0.5 * e_z)
        new_state = AdaptiveState(
            m_p_hat=state.m_p_hat - dt * k.mu_mp * w_z / self.g,
            c_x_hat=state.c_x_hat - dt * k.mu_x * xd * w_x,
            c_y_hat=state.c_y_hat - dt * k.mu_y * yd * w_y,
            c_z_hat=state.c_z_hat - dt * k.mu_z * zd * w_z,
        )
        return ControlOutput(force=(f_x, f_y, f_z), estimates=self.estimates(state)), new_state


@dataclasses.dataclass(frozen=True, slots=True)
class BaselineLQR:
    """The hover LQR in Python, with the product's gain matrix ``K``."""

    m_q: float = 1.0082
    g: float = 9.81
    m_p_nominal: float = 0.0761
    k: tuple[tuple[float, ...], ...] = dataclasses.field(default_factory=lambda: LQRController().k)

    @property
    def name(self) -> str:
        return "lqr"

    def initial_state(self) -> None:
        return None

    def estimates(self, state: None) -> Estimates:
        return NO_ESTIMATES

    def step(
        self, state: None, meas: Measurement, target: Vec3, gains: Gains, dt: float
    ) -> tuple[ControlOutput, None]:
        q, dq = meas.q, meas.dq
        x = (
            q[0] - target[0],
            q[1] - target[1],
            q[2] - target[2],
            dq[0],
            dq[1],
            dq[2],
            q[3],
            q[4],
            dq[3],
            dq[4],
        )
        fx, fy, fz = (-sum(kij * xj for kij, xj in zip(row, x, strict=True)) for row in self.k)
        fz += (self.m_q + self.m_p_nominal) * self.g
        return ControlOutput(force=(fx, fy, fz), estimates=NO_ESTIMATES), None


def baseline_fly_sim(sc: Scenario, controller_name: str) -> FlightResult:
    """``fly_sim`` as it was: the point plant, paper limits, every tick recorded."""
    validate(sc)
    p = sc.plant
    controller: Any = (
        BaselineAdaptive(p.m_q, p.g) if controller_name == "adaptive" else BaselineLQR(p.m_q, p.g)
    )
    rec = FlightRecorder(with_truth=True)
    dt_ctrl = 1.0 / sc.control_rate
    physics_dt = 1.0 / sc.physics_rate
    n_ticks = math.floor(sc.duration * sc.control_rate + 1e-9)
    x = tuple(map(float, (*sc.q0, *sc.dq0)))
    loop = initial_loop_state(controller, sc.gains, sc.target)
    kicked = sc.disturbance is None
    for i in range(n_ticks + 1):
        t = i * dt_ctrl
        if not kicked and sc.disturbance is not None and t >= sc.disturbance.t - 1e-12:
            d = sc.disturbance
            x = (*x[:8], x[8] + d.dgamma_x, x[9] + d.dgamma_y)
            rec.event(t, "disturbance", {"dgamma_x": d.dgamma_x, "dgamma_y": d.dgamma_y})
            kicked = True
        meas = Measurement(x[:5], x[5:])  # type: ignore[arg-type]
        out, loop = loop_step(controller, loop, LoopInput(t, meas), dt_ctrl)
        rec.append(t, meas, loop.target, out.control, out.mode, loop.gains, None, p.m_p)
        if i < n_ticks:
            n = max(1, math.ceil(dt_ctrl / physics_dt - 1e-9))
            x = baseline_rk4(x, out.force, p, dt_ctrl / n, n)
    return FlightResult(recorder=rec, metadata=flight_metadata(sc, controller_name, "sim"))


# ========================================================================================================
# Measurements.
# ========================================================================================================


def paper_case(number: int, duration: float | None = None) -> Scenario:
    overrides: dict[str, object] = {"scenario.limits": "paper"}
    if duration is not None:
        overrides["scenario.duration"] = duration
    return apply_overrides(case(number), overrides)


def best_of(repeat: int, fn: Any) -> float:
    """The smallest wall time (s) of ``repeat`` calls of ``fn()``."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def baseline_difference(numbers: Sequence[int]) -> float:
    """Largest |engine - baseline| over q, dq, force and estimates of the given cases, both controllers."""
    worst = 0.0
    names = ("x", "y", "z", "gamma_x", "gamma_y", "dx", "dy", "dz", "dgamma_x", "dgamma_y")
    for number in numbers:
        for controller in ("adaptive", "lqr"):
            sc = paper_case(number)
            ref = baseline_fly_sim(sc, controller).recorder.frame()
            got = fly_engine(sc, controller).columns()
            for name in (*names, "f_x", "f_y", "f_z", "mp_hat", "cz_hat"):
                d = np.abs(got[name] - ref[name].to_numpy())
                worst = max(worst, float(np.nanmax(d)) if np.isfinite(d).any() else 0.0)
    return worst


def batch_specs(n: int, limits: str = "paper", seed: int = 1, station: bool = False) -> list[FlightSpec]:
    """``n`` case-1 flights (30 s, adaptive) with the swing and position gains drawn at random; ``station``:
    vehicle flights as the station flies them (what sweeps and tune fly)."""
    rng = np.random.default_rng(seed)
    base = apply_overrides(case(1), {"scenario.limits": limits})
    specs = []
    for _ in range(n):
        k_dg, k_p, k_d = rng.uniform(0.3, 3.0), rng.uniform(2.0, 6.0), rng.uniform(3.0, 9.0)
        gains = dataclasses.replace(
            base.gains, k_dgx=k_dg, k_dgy=k_dg, k_px=k_p, k_py=k_p, k_dx=k_d, k_dy=k_d
        )
        specs.append(FlightSpec(dataclasses.replace(base, gains=gains), "adaptive", station=station))
    return specs


def fly_in_process(folder: Path, seconds: float, report: bool, limits: str = "paper") -> float:
    """Wall time (s) of ``swingfree fly`` (case 1; ``limits`` ``paper``, or ``vehicle``: the default, the
    compiled station) run in this process, output discarded."""
    import contextlib
    import io

    from app.cli import main

    args = ["fly", "--duration", f"{seconds:g}", "--set", f"scenario.limits={limits}", "--out", str(folder)]
    if not report:
        args.append("--no-report")
    start = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(args) == 0
    return time.perf_counter() - start


def fly_as_process(folder: Path, seconds: float) -> float:
    """Wall time (s) of ``swingfree fly`` as a fresh process (interpreter start and imports included)."""
    cmd = [sys.executable, "-m", "app.cli", "fly", "--duration", f"{seconds:g}", "--no-report"]
    cmd += ["--set", "scenario.limits=paper", "--out", str(folder)]
    start = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    return time.perf_counter() - start


_START_SCRIPT = """
import time
t0 = time.perf_counter()
import dataclasses
from core.engine import FlightSpec, run_batch, run_flight
from core.scenarios import case
t1 = time.perf_counter()
specs = [FlightSpec(dataclasses.replace(case(n), duration=0.5, limits=lim), c)
         for n in (1, 3) for c in ("adaptive", "lqr") for lim in ("paper", "vehicle")]
run_batch(specs)
run_flight(specs[0])
t2 = time.perf_counter()
print(t1 - t0, t2 - t1)
"""


def process_start(cache_dir: str) -> tuple[float, float, float]:
    """(process wall s, import s, first batch and flight s) of a fresh process with ``NUMBA_CACHE_DIR``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    start = time.perf_counter()
    res = subprocess.run(
        [sys.executable, "-c", _START_SCRIPT], cwd=ROOT, env=env, check=True, capture_output=True, text=True
    )
    wall = time.perf_counter() - start
    imp, first = (float(v) for v in res.stdout.split())
    return wall, imp, first


def step_us(controller: Any, n: int) -> float:
    """Microseconds per ``controller.step`` through its public API."""
    sc = case(1)
    state = controller.initial_state()
    meas = Measurement((0.1, 0.2, -1.6, 0.05, -0.02), (0.3, -0.1, 0.02, 0.2, 0.1))
    controller.step(state, meas, sc.target, sc.gains, 1e-3)
    start = time.perf_counter()
    for _ in range(n):
        _, state = controller.step(state, meas, sc.target, sc.gains, 1e-3)
    return (time.perf_counter() - start) / n * 1e6


def load() -> str:
    one, five, _ = os.getloadavg()
    return f"load average {one:.1f} (1 min), {five:.1f} (5 min) on {os.cpu_count()} cores"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smaller batches, no 10,000-flight batch")
    args = ap.parse_args()
    print(f"start: {load()}")
    tmp = Path(tempfile.mkdtemp(prefix="batch_speed_"))

    # Compile time first, in fresh processes: cold (empty cache), then from that cache.
    cold = process_start(str(tmp / "cache"))
    warm = process_start(str(tmp / "cache"))
    print(
        f"compile, cold cache:   process {cold[0]:6.2f} s (imports {cold[1]:.2f} s, compile + first run {cold[2]:.2f} s)"
    )
    print(
        f"start, from the cache: process {warm[0]:6.2f} s (imports {warm[1]:.2f} s, load + first run {warm[2]:.2f} s)   target < 2 s"
    )

    run_flight(FlightSpec(paper_case(1, 0.5), "adaptive"))  # load the kernels in this process
    # load every batch kernel once, so that no timed batch below includes its first-call load from the cache
    run_batch(batch_specs(2))
    run_batch(batch_specs(2, limits="vehicle"))
    run_batch(batch_specs(2, limits="vehicle", station=True))
    base_s = 10.0
    base = best_of(1, lambda: baseline_fly_sim(paper_case(1, base_s), "adaptive")) / base_s
    print(f"baseline pure-Python fly_sim (case 1, recorder on): {1 / base:9.0f}x real time")
    one = best_of(3, lambda: run_flight(FlightSpec(paper_case(1), "adaptive"))) / 30.0
    print(
        f"engine, one case-1 flight (30 s, ticks kept):       {1 / one:9.0f}x real time   ({base / one:.0f}x the baseline; target >= 2000x)"
    )

    fly_in_process(tmp / "warm", 1.0, report=False)
    fly_s = min(fly_in_process(tmp / f"fly{i}", 120.0, report=False) for i in range(2))
    print(
        f"swingfree fly, 120 s, log + metrics (in process):   {120 / fly_s:9.0f}x real time   ({fly_s:.2f} s; target >= 300x)"
    )
    # The default flight (vehicle limits): the compiled station, beside the Python station it replaces.
    from app.station.settings import LiveSettings
    from app.station.sim_port import fly_supervised

    fly_in_process(tmp / "warmv", 1.0, report=False, limits="vehicle")
    fly_v = min(fly_in_process(tmp / f"flyv{i}", 120.0, report=False, limits="vehicle") for i in range(2))
    station_sc = apply_overrides(case(1), {"scenario.duration": 20.0})
    station_s = best_of(1, lambda: fly_supervised(station_sc, "adaptive", LiveSettings())) / 20.0
    print(
        f"swingfree fly, 120 s, default (vehicle limits):     {120 / fly_v:9.0f}x real time   ({fly_v:.2f} s; "
        f"the Python station it replaces: {1 / station_s:.0f}x, so {120 * station_s / fly_v:.0f}x faster)"
    )
    fly_r = fly_in_process(tmp / "flyr", 120.0, report=True)
    print(
        f"swingfree fly, 120 s, log + metrics + report.html:  {120 / fly_r:9.0f}x real time   ({fly_r:.2f} s)"
    )
    fly_p = fly_as_process(tmp / "flyp", 120.0)
    print(
        f"swingfree fly, 120 s, as a fresh process:           {120 / fly_p:9.0f}x real time   ({fly_p:.2f} s)"
    )

    sizes = (100, 1000) if args.quick else (100, 1000, 10_000)
    for n in sizes:
        specs = batch_specs(n)
        wall = best_of(1 if n >= 10_000 else 2, lambda specs=specs: run_batch(specs))
        note = "   target >= 15,000" if n == 1000 else ""
        print(
            f"batch of {n:6d} flights (30 s each, paper):       {n * 30.0 / wall:9.0f} simulated s per wall s{note}"
        )
    specs = batch_specs(1000, limits="vehicle")
    wall = best_of(2, lambda: run_batch(specs))
    print(
        f"batch of   1000 flights, vehicle limits, law only:  {30_000.0 / wall:9.0f} simulated s per wall s"
    )
    specs = batch_specs(1000, limits="vehicle", station=True)
    wall = best_of(2, lambda: run_batch(specs))
    rate = 30_000.0 / wall
    verdict = "met" if rate >= 15_000 else f"NOT met ({rate / 15_000:.2f} of it)"
    print(
        f"batch of   1000 flights, as the station (sweeps):   {rate:9.0f} simulated s per wall s   target >= 15,000: {verdict}"
    )
    n_sweep, n_rounds = (500, 3) if args.quick else (1000, 5)  # short pairs: each meets one load
    rounds, costs = sweep_speed.measure(n_sweep, 10.0, n_rounds)
    print("\n".join(sweep_speed.report(rounds, costs, n_sweep, 10.0)))
    one_thread = best_of(1, lambda: run_batch(batch_specs(200), threads=1))
    print(
        f"batch of    200 flights on one thread:              {6_000.0 / one_thread:9.0f} simulated s per wall s"
    )

    api = step_us(AdaptiveController(), 100_000)
    old = step_us(BaselineAdaptive(), 100_000)
    print(
        f"adaptive step, public API (compiled law):           {api:9.2f} us   (baseline pure Python {old:.2f} us)"
    )

    diff = baseline_difference((1, 2, 3, 4) if not args.quick else (1,))
    print(
        f"engine vs baseline trajectories (30 s, cases {'1-4' if not args.quick else '1'}, both laws): max |diff| {diff:.1e}   (must be <= 1e-9)"
    )
    print(f"end: {load()}")


if __name__ == "__main__":
    main()
