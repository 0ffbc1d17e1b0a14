"""The attitude-lag plant: limits of the model, the lag itself, thrust saturation and closed-loop flight."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from app.sim.headless import fly_sim
from core.attitude import (
    AttitudeLimits,
    attitude_from_force,
    quat_angle_between,
    quat_from_euler,
    thrust_axis,
    tilt_angle,
)
from core.metrics import compute_metrics
from core.model import payload_velocity
from core.params import ParameterError, PlantParams
from core.plant import PayloadPlant
from core.plant_attitude import AttitudeLagPlant, AttitudeState, default_limits
from core.plants import simulated_plant
from core.scenarios import apply_overrides, case

P = PlantParams()
W = (P.m_q + P.m_p) * P.g
Q0 = (0.0, 0.0, -1.6, 0.05, -0.03)
DQ0 = (0.1, -0.2, 0.0, 0.0, 0.0)


def _forces(t: float) -> tuple[float, float, float]:
    return (1.5 * math.sin(2.0 * t), -1.0 * math.cos(3.0 * t), W + 0.5 * math.sin(t))


def test_zero_lag_matches_the_point_plant_inside_the_limits() -> None:
    """With ``tau = 0`` and forces inside the limits, ``T b3`` is the force: both plants agree."""
    lag = AttitudeLagPlant(params=P, tau=0.0, limits=default_limits(P))
    point = PayloadPlant(params=P)
    a, b = lag.initial_state(Q0, DQ0), point.initial_state(Q0, DQ0)
    dt = 0.01
    for i in range(100):
        f = _forces(i * dt)
        assert not attitude_from_force(f, 0.0, lag.limits).saturated
        a, b = lag.advance(a, f, dt), point.advance(b, f, dt)
    assert np.allclose(a.payload.q, b.q, atol=1e-10)
    assert np.allclose(a.payload.dq, b.dq, atol=1e-10)


def test_attitude_follows_the_setpoint_as_a_first_order_lag() -> None:
    tau = 0.05
    plant = AttitudeLagPlant(params=P, tau=tau)
    s = plant.initial_state(Q0, DQ0)
    q_sp = quat_from_euler(0.3, -0.2, 0.4)
    total = quat_angle_between(s.q, q_sp)
    t = 0.0
    for _ in range(20):  # 20 ticks of 5 ms: the remaining angle is total * exp(-t / tau) at every tick
        s = plant.advance_setpoint(s, q_sp, W, 0.005)
        t += 0.005
        assert quat_angle_between(s.q, q_sp) == pytest.approx(total * math.exp(-t / tau), rel=1e-6)
    # One step of tau leaves 36.8 % of the error, independently of how the interval is split.
    s1 = plant.advance_setpoint(plant.initial_state(Q0, DQ0), q_sp, W, tau)
    assert quat_angle_between(s1.q, q_sp) == pytest.approx(total * math.exp(-1.0), rel=1e-6)


def test_tilt_lags_a_step_in_the_force() -> None:
    plant = AttitudeLagPlant(params=P, tau=0.1, limits=default_limits(P))
    s = plant.initial_state(Q0, DQ0)
    f = (3.0, 0.0, W)
    target = attitude_from_force(f, 0.0, plant.limits).tilt
    s = plant.advance(s, f, 0.1)
    assert tilt_angle(s.q) == pytest.approx(target * (1.0 - math.exp(-1.0)), rel=1e-6)


def test_thrust_saturates() -> None:
    lim = default_limits(P)
    plant = AttitudeLagPlant(params=P, tau=0.05, limits=lim)
    s = plant.advance_setpoint(plant.initial_state(Q0, DQ0), (1.0, 0.0, 0.0, 0.0), 10.0 * W, 0.01)
    assert s.thrust == pytest.approx(lim.thrust_max)
    assert plant.applied_force(s) == pytest.approx((0.0, 0.0, lim.thrust_max))
    s = plant.advance_setpoint(s, (1.0, 0.0, 0.0, 0.0), -5.0, 0.01)
    assert s.thrust == 0.0
    s = plant.advance_setpoint(s, (1.0, 0.0, 0.0, 0.0), math.nan, 0.01)
    assert s.thrust == 0.0 and all(math.isfinite(c) for c in s.payload.q)


def test_force_on_the_plant_is_thrust_along_b3() -> None:
    """Without drag, the centre of mass gains ``T b3 dt / M`` of horizontal velocity (momentum balance)."""
    p = dataclasses.replace(P, c_x=0.0, c_y=0.0, c_z=0.0, c_gx=0.0, c_gy=0.0)
    plant = AttitudeLagPlant(params=p, tau=0.0, limits=AttitudeLimits(thrust_max=100.0))
    q_sp = quat_from_euler(0.2, -0.15, 0.0)
    s0 = plant.initial_state((0.0, 0.0, 0.0, 0.0, 0.0), (0.0,) * 5)
    s = plant.advance_setpoint(s0, q_sp, W, 0.5)
    m = p.m_q + p.m_p

    def v_cm(st: AttitudeState) -> np.ndarray:
        vq = np.array(st.payload.dq[:3])
        vp = payload_velocity(st.payload.q, st.payload.dq, p)
        return (p.m_q * vq + p.m_p * vp) / m

    b3 = np.array(thrust_axis(q_sp))
    expected = (W * b3 - np.array([0.0, 0.0, m * p.g])) * 0.5 / m
    assert np.allclose(v_cm(s) - v_cm(s0), expected, atol=1e-9)


def test_level_hover_at_the_weight_holds_height() -> None:
    plant = AttitudeLagPlant(params=P, tau=0.05, limits=default_limits(P))
    s = plant.initial_state((0.0, 0.0, -1.6, 0.0, 0.0), (0.0,) * 5)
    for _ in range(200):
        s = plant.advance(s, (0.0, 0.0, W), 0.005)
    assert s.payload.q[2] == pytest.approx(-1.6, abs=1e-9)
    assert tilt_angle(s.q) == pytest.approx(0.0, abs=1e-9)


def test_protocol_extras() -> None:
    plant = AttitudeLagPlant.for_params(P, tau=0.05)
    s = plant.kick(plant.initial_state(Q0, DQ0), 1.0, -2.0)
    assert plant.coordinates(s).dq[3:] == (1.0, -2.0)
    assert plant.with_params(dataclasses.replace(P, m_p=0.2)).params.m_p == 0.2
    assert plant.limits.thrust_max == pytest.approx(2.0 * W)
    s = plant.advance(s, (math.nan, 0.0, 1.0), 0.01)  # a bad force holds the attitude with no thrust
    assert s.thrust == 0.0
    with pytest.raises(ParameterError):
        AttitudeLagPlant(tau=-1.0)


def test_scenario_selects_the_plant() -> None:
    sc = apply_overrides(case(1), {"scenario.plant_model": "attitude", "scenario.attitude_tau": "0.1"})
    plant = simulated_plant(sc)
    assert isinstance(plant, AttitudeLagPlant) and plant.tau == 0.1
    assert isinstance(simulated_plant(case(1)), PayloadPlant)
    with pytest.raises(ParameterError):
        apply_overrides(case(1), {"scenario.plant_model": "rigid"})
    with pytest.raises(ParameterError):
        apply_overrides(case(1), {"scenario.attitude_tau": "-0.1"})


def test_case1_converges_on_the_attitude_plant() -> None:
    sc = apply_overrides(
        case(1),
        {"scenario.plant_model": "attitude", "scenario.control_rate": "200", "scenario.duration": "20"},
    )
    result = fly_sim(sc, "adaptive")
    df = result.recorder.frame()
    assert result.metadata["plant_model"] == "attitude"
    last = df.iloc[-1]
    assert abs(last["x"] - 0.5) < 0.05 and abs(last["y"] + 1.0) < 0.05 and abs(last["z"] + 1.7) < 0.05
    m = compute_metrics(df, t0=0.0)
    assert m["axes"]["x"]["T_a"] is not None and m["axes"]["y"]["T_a"] is not None


def test_wind_or_a_hybrid_cable_give_the_attitude_lag_plant_in_the_richer_plant() -> None:
    from core.cable import cable_reading
    from core.plant_attitude_cable import AttitudeCablePlant

    sc = apply_overrides(
        case(1),
        {"scenario.plant_model": "attitude", "scenario.attitude_tau": "0.1", "scenario.wind": "1,0,0"},
    )
    plant = simulated_plant(sc)
    assert isinstance(plant, AttitudeCablePlant) and plant.tau == 0.1 and plant.cable == "rigid"
    hover = (0.0, 0.0, W)
    s0 = plant.initial_state((0.0, 0.0, -1.6, 0.0, 0.0), (0.0,) * 5)  # at rest, level
    s = plant.advance(s0, hover, 0.5)
    assert s.t == 0.5 and s.thrust == pytest.approx(W)
    assert plant.coordinates(s).dq[0] > 0.0  # the wind pushes along +x
    # The tension is read under T b3 of the present attitude (level at rest: the hover force itself).
    tension, slack = cable_reading(plant, s0, hover)
    assert not slack and tension == pytest.approx(P.m_p * P.g, rel=1e-6)
    kicked = plant.kick(s, 1.0, -2.0)
    assert kicked.q == s.q and plant.coordinates(kicked).dq[3] == pytest.approx(
        plant.coordinates(s).dq[3] + 1.0
    )
    assert plant.advance(s, (math.nan, 0.0, 1.0), 0.01).thrust == 0.0  # a bad force: no thrust
    with pytest.raises(ParameterError):
        AttitudeCablePlant(tau=-1.0)


def test_fly_takes_wind_and_the_hybrid_cable_on_the_attitude_lag_plant(tmp_path: Path) -> None:
    from tests.cli_process import run_cli

    out = tmp_path / "windy"
    args = ("--set", "scenario.plant_model=attitude", "--set", "scenario.wind=1,0,0")
    r = run_cli(
        "fly",
        "--duration",
        "2",
        "--no-report",
        "--out",
        str(out),
        *args,
        "--set",
        "scenario.cable=hybrid",
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert (out / "flight.parquet").exists()
