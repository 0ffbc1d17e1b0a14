"""The compiled engine (core.engine): the same flights as the step-by-step simulator, the metrics of
docs/interfaces.md 3.2 in one pass, vehicle limits, and batches whose rows depend only on their own spec."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.sim.headless import fly_engine, fly_sim
from core.engine import (
    SUMMARY_COLUMNS,
    FlightSpec,
    run_batch,
    run_flight,
    summary_row,
    vehicle_limits,
)
from core.log_schema import NUMERIC_COLUMNS, TRUE_COLUMNS
from core.metrics import AXES, compute_metrics
from core.params import Gains, ParameterError
from core.scenarios import Scenario, apply_overrides, case

ROOT = Path(__file__).resolve().parents[1]
CASES = [(n, c) for n in (1, 2, 3, 4) for c in ("adaptive", "lqr")]


def paper(number: int, **overrides: object) -> Scenario:
    return apply_overrides(case(number), {"scenario.limits": "paper", **overrides})


def log_columns(spec: FlightSpec) -> dict[str, np.ndarray]:
    return fly_engine(spec.scenario, spec.controller).columns()


def assert_close(got: float | bool | None, ref: float | None, what: str) -> None:
    if ref is None:
        assert got is None, what
    else:
        assert got is not None and not isinstance(got, bool), what
        assert abs(got - ref) <= 1e-9 * max(1.0, abs(ref)), f"{what}: {got} != {ref}"


@pytest.mark.parametrize(("number", "controller"), CASES)
def test_metrics_equal_core_metrics_on_the_full_log(number: int, controller: str) -> None:
    spec = FlightSpec(paper(number), controller)
    cols = log_columns(spec)
    ref = compute_metrics(cols, t0=spec.scenario.t0)
    row = summary_row(run_batch([spec]), 0)
    for axis in AXES:
        entry = ref["axes"][axis]
        for key in ("T_a", "sigma_d", "M_r", "mean"):
            assert_close(row[f"{key}.{axis}"], entry[key], f"{key}.{axis}")
        for key in ("sigma_d", "M_r", "mean"):
            assert_close(row[f"tail.{key}.{axis}"], entry["tail"][key], f"tail.{key}.{axis}")
    assert_close(row["mp_hat_final"], ref["mp_hat_final"], "mp_hat_final")
    assert row["ok"] is True and row["limit_fraction"] == 0.0
    swing = np.degrees(np.maximum(np.abs(cols["gamma_x"]), np.abs(cols["gamma_y"])))
    assert_close(row["max_swing_deg"], float(swing.max()), "max_swing_deg")
    f = np.stack([cols["f_x"], cols["f_y"], cols["f_z"]])
    tilt = np.degrees(np.arccos(np.clip(f[2] / np.linalg.norm(f, axis=0), -1.0, 1.0)))
    assert_close(row["max_tilt_deg"], float(tilt.max()), "max_tilt_deg")


@pytest.mark.parametrize(("number", "controller"), CASES)
def test_engine_flies_the_trajectory_of_the_step_by_step_simulator(number: int, controller: str) -> None:
    sc = paper(number)  # 30 s (case 4: 40 s)
    ref = fly_sim(sc, controller).recorder.frame()
    got = fly_engine(sc, controller).columns()
    for name in (*NUMERIC_COLUMNS, *TRUE_COLUMNS):
        want = ref[name].to_numpy()
        assert np.allclose(got[name], want, rtol=0.0, atol=1e-9, equal_nan=True), name
    assert ref["t"].iloc[-1] == sc.duration


def test_vehicle_limits_hold_the_tilt_and_thrust_and_match_the_step_by_step_simulator() -> None:
    sc = apply_overrides(case(1), {"scenario.limits": "vehicle", "scenario.duration": 8.0})
    lim = vehicle_limits(sc)
    flight = run_flight(FlightSpec(sc, "adaptive"))
    f = flight.force
    tilt = np.arctan2(np.hypot(f[:, 0], f[:, 1]), f[:, 2])
    assert tilt.max() <= lim.tilt_max + 1e-12
    assert np.linalg.norm(f, axis=1).max() <= lim.thrust_max * (1.0 + 1e-12)
    assert lim.tilt_max == pytest.approx(math.radians(35.0))
    assert lim.thrust_max == pytest.approx(2.0 * (sc.plant.m_q + sc.plant.m_p) * sc.plant.g)
    # Case 1 starts at a 56 deg tilt: the limit acts at the start, so the fraction is positive.
    assert flight.at_limit[0] and 0.0 < flight.summary["limit_fraction"] < 1.0  # type: ignore[operator]
    assert flight.summary["max_tilt_deg"] == pytest.approx(35.0, abs=1e-9)
    ref = fly_sim(sc, "adaptive").recorder.frame()
    assert np.allclose(f[:, 0], ref["f_x"], rtol=0.0, atol=1e-9)
    assert np.allclose(flight.q[:, 4], ref["gamma_y"], rtol=0.0, atol=1e-9)
    unlimited = run_flight(FlightSpec(dataclasses.replace(sc, limits="paper"), "adaptive"))
    assert unlimited.summary["max_tilt_deg"] > 50.0  # type: ignore[operator]


def test_a_tighter_tilt_limit_is_obeyed() -> None:
    sc = apply_overrides(case(3), {"scenario.limits": "vehicle", "scenario.duration": 5.0})
    flight = run_flight(FlightSpec(dataclasses.replace(sc, max_tilt_deg=20.0), "lqr"))
    assert flight.summary["max_tilt_deg"] == pytest.approx(20.0, abs=1e-9)
    assert np.degrees(flight.tilt).max() <= 20.0 + 1e-9


def test_attitude_plant_matches_the_step_by_step_simulator() -> None:
    for limits in ("paper", "vehicle"):
        sc = apply_overrides(
            case(3), {"scenario.plant_model": "attitude", "scenario.duration": 4.0, "scenario.limits": limits}
        )
        ref = fly_sim(sc, "adaptive").recorder.frame()
        got = fly_engine(sc, "adaptive").columns()
        for name in ("x", "y", "gamma_x", "dgamma_y", "f_x", "f_z", "mp_hat"):
            assert np.allclose(got[name], ref[name].to_numpy(), rtol=0.0, atol=1e-9), (limits, name)


def _mixed_specs() -> list[FlightSpec]:
    specs = []
    for i in range(12):
        sc = apply_overrides(
            case(1 + i % 4),
            {
                "scenario.duration": 21.0,
                "scenario.limits": ("paper", "vehicle")[i % 2],
                "gains.k_dgx": 0.5 + 0.1 * i,
                "plant.m_p": 0.05 + 0.01 * i,
            },
        )
        specs.append(FlightSpec(sc, ("adaptive", "lqr")[(i // 2) % 2], seed=i))
    return specs


def test_a_batch_row_depends_only_on_its_spec() -> None:
    specs = _mixed_specs()
    whole = run_batch(specs)
    one_thread = run_batch(specs, threads=1)
    halves = [run_batch(specs[:5], threads=2), run_batch(specs[5:], threads=1)]
    reversed_order = run_batch(specs[::-1])
    assert list(whole.columns) == list(SUMMARY_COLUMNS) and len(whole) == len(specs)
    for name in SUMMARY_COLUMNS:
        col = whole.columns[name]
        assert np.array_equal(col, one_thread.columns[name], equal_nan=True), name
        split = np.concatenate([halves[0].columns[name], halves[1].columns[name]])
        assert np.array_equal(col, split, equal_nan=True), name
        assert np.array_equal(col, reversed_order.columns[name][::-1], equal_nan=True), name
    assert whole.columns["ok"].dtype == np.bool_
    # Different gains and plants give different flights (the rows are not copies of each other).
    assert len(set(np.round(whole.columns["tail.sigma_d.x"], 12))) == len(specs)
    # A single flight's summary is the batch row.
    assert run_flight(specs[3]).summary == summary_row(whole, 3)


def test_summary_row_gives_none_for_what_did_not_settle() -> None:
    sc = paper(1, **{"scenario.duration": 3.0})  # too short for the swing to settle
    row = summary_row(run_batch([FlightSpec(sc, "lqr")]), 0)
    assert row["T_a.gamma_y"] is None and row["sigma_d.gamma_y"] is None
    assert row["mp_hat_final"] is None  # the LQR estimates nothing
    assert isinstance(row["tail.M_r.gamma_y"], float) and row["ok"] is True


def test_bad_specs_raise_parameter_errors() -> None:
    with pytest.raises(ParameterError, match="controller"):
        run_batch([FlightSpec(paper(1), "pid")])
    with pytest.raises(ParameterError, match="eps_x"):
        run_flight(FlightSpec(dataclasses.replace(paper(1), gains=Gains(eps_x=0.5)), "adaptive"))
    with pytest.raises(ParameterError, match="tilt"):
        run_batch([FlightSpec(dataclasses.replace(paper(1), max_tilt_deg=95.0), "adaptive")])
    with pytest.raises(ParameterError, match="threads"):
        run_batch([FlightSpec(paper(1), "lqr")], threads=0)
    assert len(run_batch([])) == 0


_SHORT_FLIGHTS = """
import dataclasses
from core.engine import FlightSpec
from core.scenarios import Disturbance, apply_overrides, case

def short_flights():
    kick = Disturbance(t=0.2, dgamma_x=1.723, dgamma_y=1.730)
    return {
        "case4-kick/adaptive": FlightSpec(
            dataclasses.replace(case(4), duration=0.4, disturbance=kick, t0=0.2, limits="paper"), "adaptive"
        ),
        "case3-vehicle/lqr": FlightSpec(
            apply_overrides(case(3), {"scenario.duration": 0.3, "scenario.limits": "vehicle"}), "lqr"
        ),
        "case1-attitude/adaptive": FlightSpec(
            apply_overrides(case(1), {"scenario.duration": 0.2, "scenario.plant_model": "attitude"}), "adaptive"
        ),
    }
"""

_INTERPRETED = (
    _SHORT_FLIGHTS
    + """
import json
from core.engine import run_flight
from core.kernels.jit import jit_enabled
out = {"jit": jit_enabled()}
for name, spec in short_flights().items():
    f = run_flight(spec)
    out[name] = {"q": f.q.tolist(), "force": f.force.tolist(), "summary": f.summary}
print(json.dumps(out))
"""
)


def test_numba_disabled_runs_the_same_kernels_in_the_interpreter() -> None:
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    res = subprocess.run(
        [sys.executable, "-c", _INTERPRETED],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=600,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    slow = json.loads(res.stdout)
    assert slow.pop("jit") is False
    namespace: dict[str, object] = {}
    exec(_SHORT_FLIGHTS, namespace)
    flights = namespace["short_flights"]()  # type: ignore[operator]
    assert set(slow) == set(flights)
    for name, spec in flights.items():
        fast = run_flight(spec)
        got = slow[name]
        assert np.allclose(np.array(got["q"]), fast.q, rtol=0.0, atol=1e-12), name
        assert np.allclose(np.array(got["force"]), fast.force, rtol=0.0, atol=1e-12), name
        for key, value in fast.summary.items():
            other = got["summary"][key]
            if value is None or isinstance(value, bool):
                assert other == value, (name, key)
            else:
                assert other == pytest.approx(value, rel=1e-12, abs=1e-12), (name, key)
