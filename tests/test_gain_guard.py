"""The gain guard (core.gain_guard) and the watch (core.gain_watch): the linearised closed loop against the
analytic height loop and against the engine's flights, the guard's verdicts, the watch's bounds."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from core.engine import FlightSpec, run_flight
from core.gain_guard import FlightNow, GuardConfig, closed_loop_margin, predict_change, swing_energy
from core.gain_watch import WatchBounds, default_bounds, measured, start_watch, watch_step
from core.params import Gains, with_values
from core.scenarios import case

TUNED = tomllib.loads((Path(__file__).parents[1] / "docs" / "tuned-gains.toml").read_text())["gains"]


def tuned_case1() -> tuple:
    sc = case(1)
    return sc, with_values(sc.gains, TUNED)


def hover(sc, est=(0.0761, 0.0, 0.0, 0.0)) -> FlightNow:
    return FlightNow((*sc.target, 0.0, 0.0), (0.0,) * 5, est, sc.target, 20.0, True)


def test_height_loop_eigenvalues_are_the_roots_of_its_characteristic_cubic() -> None:
    # At hover the height decouples: M e'' = -K e - (k_dz + c_z) e' + g dm, g dm' = -mu_mp (alpha e' + e/2)
    # (eq 16 and eq 21 with rho'(0) = 1/2), K = k_pz + 2 kappa_z / eps_z^2 (the error barrier's slope).
    sc = case(1)
    for gains in (Gains(), with_values(Gains(), TUNED), with_values(Gains(), {"mu_mp": 40.0, "k_dz": 2.0})):
        p, k = sc.plant, gains
        big_k = k.k_pz + 2.0 * k.kappa_z / k.eps_z**2
        cubic = [p.m_q + p.m_p, k.k_dz + p.c_z, big_k + k.mu_mp * k.alpha, 0.5 * k.mu_mp]
        lam = np.array(closed_loop_margin(sc, gains, sc.target, (p.m_p, 0.0, 0.0, 0.0)).eigenvalues)
        for root in np.roots(cubic):
            assert np.min(np.abs(lam - root)) < 1e-4 * max(1.0, abs(root)), (root, lam)


def _envelope_rate(t: np.ndarray, y: np.ndarray, t_from: float) -> float:
    """The growth rate (1/s) of a decaying or growing oscillation: a line through the log of its peaks."""
    keep = t >= t_from
    t, a = t[keep], np.abs(y[keep])
    peaks = [i for i in range(1, len(a) - 1) if a[i] >= a[i - 1] and a[i] > a[i + 1]]
    assert len(peaks) >= 6
    return float(np.polyfit(t[peaks], np.log(a[peaks]), 1)[0])


@pytest.mark.parametrize("k_py", [4.9, 10.0])
def test_the_slowest_swing_mode_decays_or_grows_in_the_engine_as_linearised(k_py: float) -> None:
    # A small y nudge from hover, flown in the compiled engine on the unlimited model (the law as the paper
    # flies it): its envelope grows or decays at the rate of the least-damped y-swing eigenvalue.
    sc, tuned = tuned_case1()
    gains = with_values(tuned, {"k_py": k_py})
    est = (sc.plant.m_p, 0.0, 0.0, 0.0)
    margin = closed_loop_margin(sc, gains, sc.target, est)
    t = sc.target
    nudged = dataclasses.replace(
        sc, gains=gains, q0=(t[0], t[1] + 0.002, t[2], 0.0, 0.0), target=t, duration=60.0, limits="paper"
    )
    fa = run_flight(FlightSpec(nudged, "adaptive", estimates=est))
    rate = _envelope_rate(fa.t, fa.q[:, 4], 20.0)  # gamma_y: the y swing mode after the fast ones died
    oscillatory = [v for v in margin.eigenvalues if abs(v.imag) > 0.5]
    expected = max(v.real for v in oscillatory)
    assert rate == pytest.approx(expected, abs=0.01 + 0.15 * abs(expected))
    assert (k_py > 7.9) == (not margin.stable)


def test_k_py_10_on_the_tuned_gains_is_refused_and_the_tuned_gains_are_not() -> None:
    sc, tuned = tuned_case1()
    cfg = GuardConfig()
    bad = predict_change(sc, "adaptive", hover(sc), tuned, with_values(tuned, {"k_py": 10.0}), cfg)
    assert bad.refused is not None and "unstable" in bad.refused and bad.watch is None
    assert bad.margin[1].max_real > 0.0 > bad.margin[0].max_real
    good = predict_change(sc, "adaptive", hover(sc), tuned, with_values(tuned, {"k_dgy": 2.0}), cfg)
    assert good.refused is None and good.watch is not None
    # the step's prediction: 1 m on x and y from hover, settled by the tuned gains, both sets flown
    cur, new = good.step
    assert cur.ok and new.ok and cur.failsafe is None
    assert cur.t_a["x"] is not None and cur.t_a["x"] < 10.0 and cur.max_swing_deg < 20.0
    e0 = cur.trace.e[0]
    assert e0[0] == pytest.approx(-1.0) and e0[1] == pytest.approx(-1.0)
    assert len(good.watch.t) == pytest.approx(cfg.watch_s * sc.control_rate, abs=2)


def test_a_stable_change_whose_step_trips_the_swing_failsafe_is_refused() -> None:
    # No y swing damping and a stiff y: stable at the target (every eigenvalue decays), but the 1 m step
    # swings the payload past the station's 60 deg swing limit, so the station would hold.
    sc, tuned = tuned_case1()
    risky = with_values(tuned, {"k_dgy": 0.0, "k_py": 7.0, "k_dy": 0.3})
    pred = predict_change(sc, "adaptive", hover(sc), tuned, risky, GuardConfig())
    assert pred.margin[1].stable
    assert pred.step[1].max_swing_deg > 60.0 and pred.step[1].failsafe is not None
    assert pred.refused is not None and "step trips a failsafe: hold" in pred.refused
    assert pred.step[0].failsafe is None and pred.step[0].max_swing_deg < 20.0


def test_watch_bounds_measured_equal_to_predicted_never_reverts() -> None:
    sc, tuned = tuned_case1()
    now = FlightNow(
        (-0.5, 1.5, -1.6, 0.1, -0.05), (0.0, 0.0, 0.0, 0.3, 0.0), (0.0761, 0, 0, 0), sc.target, 20, True
    )
    pred = predict_change(sc, "adaptive", now, tuned, with_values(tuned, {"k_dgx": 3.0}), GuardConfig())
    ref = pred.watch
    assert ref is not None
    bounds = default_bounds(sc.plant)
    w = start_watch(10.0, 10.0, 4.0, tuned, pred.proposed, ref, ref.energy[0], bounds)
    for i in range(0, len(ref.t) - 1, 10):  # the prediction itself, fed back as the measurement
        w2, reason = watch_step(w, 10.0 + ref.t[i], (ref.energy[i], ref.error[i], ref.force[i]))
        assert reason is None and w2 is not None
    done, reason = watch_step(w, 14.0, (ref.energy[-1], ref.error[-1], ref.force[-1]))
    assert done is None and reason is None  # the watch is over: confirmed

    # a departure that lasts reverts, a short spike (the estimate's noise) does not
    def feed(values: tuple[float, float, float], t0: float, seconds: float) -> str | None:
        watch, t = w, t0
        while t < t0 + seconds:
            watch, reason = watch_step(watch, t, values)
            if watch is None:
                return reason
            t += 0.001
        return None

    spike = (10.0 * max(ref.energy) + 1.0, ref.error[0], ref.force[0])
    reason = feed(spike, 11.0, 0.3)
    assert reason is not None and "swing energy" in reason
    assert feed(spike, 11.0, 0.5 * bounds.persist_s) is None
    reason = feed((ref.energy[0], 1.5 * max(ref.error) + 0.3, ref.force[0]), 11.0, 0.3)
    assert reason is not None and "position error" in reason
    _, reason = watch_step(w, 11.0, (math.nan, 0.0, 0.0))
    assert reason is not None


def test_measured_swing_energy_is_the_model_s_energy_about_hanging() -> None:
    sc = case(1)
    p = sc.plant
    q, dq = np.array([[0.0, 0.0, -1.0, 0.3, -0.2]]), np.array([[0.0, 0.0, 0.0, 0.5, 0.4]])
    e = swing_energy(q, dq, p)[0]
    e2, err, force = measured(tuple(q[0]), tuple(dq[0]), (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), p)
    assert e == pytest.approx(e2)
    # potential: the payload's height above hanging, m_p g l (1 - cos gx cos gy)
    assert e2 > p.m_p * p.g * p.l * (1 - math.cos(0.3) * math.cos(0.2))
    assert err == 0.0 and force == pytest.approx((p.m_q + p.m_p) * p.g)
    assert WatchBounds().energy_factor > 1.0
