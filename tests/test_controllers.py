"""The adaptive law (eqs 16-22) and the LQR baseline: algebraic facts and closed-loop behaviour."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.sim.headless import fly_sim
from core.controllers.adaptive import AdaptiveController, AdaptiveState, error_barrier, literal_barrier, rho
from core.controllers.base import Measurement
from core.controllers.lqr import LQRController, linearised_hover
from core.metrics import compute_metrics
from core.params import SWAPPED_GAMMA_Z, Gains, PlantParams
from core.scenarios import apply_overrides, case

TARGET = (0.5, -1.0, -1.7)
AT_TARGET = Measurement(q=(*TARGET, 0.0, 0.0), dq=(0.0,) * 5)


def test_rho_is_bounded_and_satisfies_property_3() -> None:
    for s in np.linspace(-6, 6, 241):
        r = rho(float(s))
        assert abs(r) <= 1.0
        assert r * r <= s * r + 1e-15
    assert rho(2.0) == 1.0 and rho(-2.0) == -1.0 and rho(0.3) == pytest.approx(math.sin(0.3))


def test_error_barrier_is_gradient_of_the_lyapunov_barrier_term() -> None:
    eps = 0.15
    for e in (-0.1, -0.02, 0.0, 0.05, 0.12):
        h = 1e-7
        barrier = lambda v: v * v / (eps * eps - v * v)  # noqa: E731
        grad = (barrier(e + h) - barrier(e - h)) / (2 * h)
        assert error_barrier(e, eps) * e == pytest.approx(grad, rel=1e-6, abs=1e-9)
    assert error_barrier(0.0, eps) == pytest.approx(2 / eps**2)


def test_error_barrier_stays_finite_outside_the_barrier() -> None:
    assert math.isfinite(error_barrier(5.0, 0.15))
    assert error_barrier(5.0, 0.15) == error_barrier(0.15, 0.15)


def test_literal_barrier_is_singular_where_the_paper_puts_it() -> None:
    # Denominator (x_d + eps)^2 - x^2 vanishes at |x| = x_d + eps, about the frame origin.
    assert literal_barrier(0.99, 0.5, 0.5) > 1e3 * literal_barrier(0.0, 0.5, 0.5)
    assert math.isfinite(literal_barrier(1.0, 0.5, 0.5))


def test_adaptive_gives_hover_force_at_zero_error() -> None:
    ctrl = AdaptiveController(m_q=1.0, g=9.81)
    out, _ = ctrl.step(AdaptiveState(m_p_hat=0.2), AT_TARGET, TARGET, Gains(), 1e-3)
    assert out.force == pytest.approx((0.0, 0.0, 1.2 * 9.81))


def test_lqr_gives_nominal_hover_force_at_zero_error() -> None:
    ctrl = LQRController()
    out, _ = ctrl.step(None, AT_TARGET, TARGET, Gains(), 1e-3)
    assert out.force == pytest.approx((0.0, 0.0, (1.0082 + 0.0761) * 9.81))
    assert all(math.isnan(v) for v in dataclasses.astuple(out.estimates))


def test_adaptive_step_is_deterministic_and_leaves_its_inputs_alone() -> None:
    ctrl = AdaptiveController()
    meas = Measurement(q=(0.1, 0.2, -1.6, 0.1, -0.05), dq=(0.3, -0.2, 0.05, 0.4, 0.1))
    state = AdaptiveState(0.01, 0.02, 0.03, 0.04)
    a = ctrl.step(state, meas, TARGET, Gains(), 1e-3)
    b = ctrl.step(state, meas, TARGET, Gains(), 1e-3)
    assert a == b
    assert state == AdaptiveState(0.01, 0.02, 0.03, 0.04)


def test_mass_estimate_rises_when_the_quad_sags_below_target() -> None:
    ctrl = AdaptiveController()
    below = Measurement(q=(0.5, -1.0, -1.75, 0.0, 0.0), dq=(0.0,) * 5)
    _, state = ctrl.step(AdaptiveState(), below, TARGET, Gains(), 0.01)
    # Eq (21): d/dt[(m_q + m_p_hat) g] = -mu_mp (alpha zdot + rho(e_z / 2)), e_z < 0 -> estimate grows.
    assert state.m_p_hat == pytest.approx(-0.01 * Gains().mu_mp * math.sin(-0.025) / 9.81)


def test_swing_feedback_pushes_force_along_the_swing_rate() -> None:
    ctrl = AdaptiveController()
    swinging = Measurement(q=(*TARGET, 0.0, 0.0), dq=(0.0, 0.0, 0.0, 1.0, -1.0))
    out, _ = ctrl.step(AdaptiveState(), swinging, TARGET, Gains(), 1e-3)
    assert out.force[0] == pytest.approx(Gains().k_dgx)
    assert out.force[1] == pytest.approx(-Gains().k_dgy)


def test_lqr_closed_loop_is_stable_and_its_position_gains_match_the_adaptive_ones() -> None:
    ctrl = LQRController()
    a, b = linearised_hover(PlantParams(c_x=0, c_y=0, c_z=0, c_gx=0, c_gy=0))
    k = np.array(ctrl.k)
    assert np.linalg.eigvals(a - b @ k).real.max() < 0
    g = Gains()
    assert k[0, 0] == pytest.approx(g.k_px, rel=0.1)
    assert k[2, 2] == pytest.approx(g.k_pz, rel=0.05)
    assert k[2, 5] == pytest.approx(g.k_dz, rel=0.25)


@pytest.mark.parametrize("number", [1, 2, 3, 4])
@pytest.mark.parametrize("controller", ["adaptive", "lqr"])
def test_paper_cases_converge_and_respect_the_barrier(number: int, controller: str) -> None:
    sc = case(number)
    df = fly_sim(sc, controller).recorder.frame()
    g = sc.gains
    for axis, eps in zip("xyz", (g.eps_x, g.eps_y, g.eps_z), strict=True):
        err = (df[axis] - df[f"{axis}_d"]).abs()
        assert err.max() < eps  # the overshoot bound of eq (26) with the error barrier
    m = compute_metrics(df, t0=sc.t0)
    assert m["axes"]["x"]["T_a"] is not None and m["axes"]["y"]["T_a"] is not None
    final = df.iloc[-1]
    assert abs(final["x"] - 0.5) < 0.02 and abs(final["y"] + 1.0) < 0.02
    # Swing stays bounded well inside the model's range and ends small.
    assert np.degrees(df[["gamma_x", "gamma_y"]].abs().max()).max() < 45
    assert max(abs(final["gamma_x"]), abs(final["gamma_y"])) < math.radians(8)


def test_swapped_gamma_z_estimates_the_mass_closer_than_the_literal_reading() -> None:
    literal = fly_sim(case(1), "adaptive").recorder.frame()["mp_hat"].iloc[-1]
    swapped_sc = apply_overrides(case(1), {f"gains.{k}": v for k, v in SWAPPED_GAMMA_Z.items()})
    swapped = fly_sim(swapped_sc, "adaptive").recorder.frame()["mp_hat"].iloc[-1]
    assert 0 < literal < 0.0761  # docs/paper-notes.md 5: the literal reading leaves it short after 30 s
    assert abs(swapped - 0.0761) < 0.004 < abs(literal - 0.0761)


def test_100hz_zero_order_hold_changes_settling_by_little() -> None:
    fast = compute_metrics(fly_sim(case(1), "adaptive").recorder.frame())
    slow_sc = apply_overrides(case(1), {"scenario.control_rate": 100})
    slow = compute_metrics(fly_sim(slow_sc, "adaptive").recorder.frame())
    for axis in ("x", "y", "z"):
        assert abs(fast["axes"][axis]["T_a"] - slow["axes"][axis]["T_a"]) < 0.02
