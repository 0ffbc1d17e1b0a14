"""Wind: the Dryden series has the MIL-F-8785C intensities and scale lengths, is seeded, and gusts are 1-cosine."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from core.kernels import wind as kw
from core.params import ParameterError
from core.wind import (
    FOOT,
    KNOT,
    Gust,
    Turbulence,
    WindSpec,
    dryden_low_altitude,
    parse_gusts,
    parse_mean,
    parse_turbulence,
    wind_record,
    wind_series,
)

DT = 0.01


def autocorrelation(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Sample autocorrelation of ``x`` for lags ``0..max_lag`` (FFT, biased estimator)."""
    x = x - x.mean()
    n = len(x)
    spec = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[: max_lag + 1] / n
    return acf / acf[0]


def fitted_length(rho: np.ndarray, speed: float, second_order: bool) -> float:
    """The Dryden scale length L (m) whose autocorrelation shape best fits ``rho`` (lags of ``DT`` s)."""
    tau = np.arange(len(rho)) * DT

    def model(length: float) -> np.ndarray:
        r = speed * tau / length
        return (1.0 - 0.5 * r) * np.exp(-r) if second_order else np.exp(-r)

    res = minimize_scalar(
        lambda L: float(np.sum((model(L) - rho) ** 2)), bounds=(0.1, 500.0), method="bounded"
    )
    return float(res.x)


def test_named_levels_follow_the_low_altitude_form() -> None:
    h_ft = 10.0
    for level, w20 in (("light", 15.0), ("moderate", 30.0), ("severe", 45.0)):
        t = dryden_low_altitude(level, h_ft * FOOT)
        assert t is not None
        assert t.sigma_w == pytest.approx(0.1 * w20 * KNOT, rel=1e-12)
        assert (
            t.sigma_u == t.sigma_v == pytest.approx(t.sigma_w / (0.177 + 0.000823 * h_ft) ** 0.4, rel=1e-12)
        )
        assert t.length_w == pytest.approx(h_ft * FOOT, rel=1e-12)
        assert (
            t.length_u
            == t.length_v
            == pytest.approx(h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * FOOT, rel=1e-12)
        )
    assert dryden_low_altitude("none") is None
    numeric = dryden_low_altitude(0.4)
    assert numeric is not None and numeric.sigma_u == 0.4 and numeric.sigma_w < 0.4


def test_sample_sigma_and_scale_length_match_the_spec() -> None:
    """A long seeded run: per axis, the sample sigma within 5 % and the fitted L within 10 % of the spec.

    V = 10 m/s makes the correlation times 2.3 s (u, v) and 0.3 s (w); 20000 s of wind hold about 4000 of
    them, so the standard error of the sample sigma is under 1 % and the tolerances are several of them.
    """
    turb = Turbulence(sigma_u=1.2, sigma_v=0.9, sigma_w=0.5, length_u=23.0, length_v=15.0, length_w=3.0)
    spec = WindSpec(mean=(8.0, 6.0, 0.0), turbulence=turb)
    speed = spec.transport_speed
    assert speed == pytest.approx(10.0)
    series = wind_series(spec, seed=12345, duration=20000.0) - np.array(spec.mean)
    u_axis, v_axis = np.array([0.8, 0.6, 0.0]), np.array([-0.6, 0.8, 0.0])
    axes = {"u": series @ u_axis, "v": series @ v_axis, "w": series[:, 2]}
    expected = {"u": (1.2, 23.0, False), "v": (0.9, 15.0, True), "w": (0.5, 3.0, True)}
    for name, x in axes.items():
        sigma, length, second = expected[name]
        assert abs(x.mean()) < 0.05 * sigma
        assert x.std() == pytest.approx(sigma, rel=0.05), name
        rho = autocorrelation(x, int(2.0 * length / speed / DT))
        assert fitted_length(rho, speed, second) == pytest.approx(length, rel=0.10), name
    # The axes are independent: cross-correlation at lag 0 is small.
    assert abs(np.corrcoef(axes["u"], axes["v"])[0, 1]) < 0.05


def test_same_seed_same_wind_other_seed_other_wind() -> None:
    spec = WindSpec(mean=(1.0, 0.0, 0.0), turbulence=dryden_low_altitude("moderate"))
    a = wind_series(spec, seed=3, duration=20.0)
    b = wind_series(spec, seed=3, duration=20.0)
    c = wind_series(spec, seed=4, duration=20.0)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


def test_mean_wind_alone_is_constant() -> None:
    series = wind_series(WindSpec(mean=(1.5, -0.5, 0.2)), seed=0, duration=3.0)
    assert series.shape == (302, 3)
    assert np.array_equal(series, np.tile([1.5, -0.5, 0.2], (302, 1)))


def test_gust_is_a_one_cosine_pulse() -> None:
    spec = WindSpec(gusts=(Gust(t=1.0, duration=2.0, velocity=(2.0, 0.0, -1.0)),))
    rec = wind_record(spec)
    assert kw.gust_velocity(rec, 0.99) == (0.0, 0.0, 0.0)
    assert kw.gust_velocity(rec, 3.01) == (0.0, 0.0, 0.0)
    assert kw.gust_velocity(rec, 2.0) == pytest.approx((2.0, 0.0, -1.0), abs=1e-15)
    quarter = kw.gust_velocity(rec, 1.5)  # 1/2 (1 - cos(pi/2)) = 1/2
    assert quarter == pytest.approx((1.0, 0.0, -0.5), abs=1e-12)
    series = wind_series(spec, seed=0, duration=4.0)
    assert series[200] == pytest.approx([2.0, 0.0, -1.0], abs=1e-12)
    assert np.all(series[:100] == 0.0) and np.all(series[301:] == 0.0)


def test_wind_at_interpolates_and_holds_the_ends() -> None:
    series = np.array([[0.0, 1.0, 2.0], [1.0, 3.0, 2.0], [2.0, 5.0, 2.0]])
    assert kw.wind_at(series, 0.5, 0.25) == pytest.approx((0.5, 2.0, 2.0))
    assert kw.wind_at(series, 0.5, -1.0) == (0.0, 1.0, 2.0)
    assert kw.wind_at(series, 0.5, 9.0) == (2.0, 5.0, 2.0)


def test_parsing_and_bad_input() -> None:
    assert parse_mean("1, -2, 0.5") == (1.0, -2.0, 0.5)
    assert parse_gusts("2:0.5:1,0,0; 5:1:0,2,0") == (
        Gust(2.0, 0.5, (1.0, 0.0, 0.0)),
        Gust(5.0, 1.0, (0.0, 2.0, 0.0)),
    )
    assert parse_turbulence("light") == "light" and parse_turbulence("0.3") == 0.3
    for bad in ("1,2", "a,b,c", "nan,0,0", "100,0,0"):
        with pytest.raises(ParameterError):
            parse_mean(bad)
    for bad in ("1:2", "1:0:1,0,0", "-1:1:1,0,0", "x:1:1,0,0"):
        with pytest.raises(ParameterError):
            parse_gusts(bad)
    for bad in ("gale", "-1", "nan"):
        with pytest.raises(ParameterError):
            parse_turbulence(bad)
    assert math.isfinite(wind_record(WindSpec(turbulence=dryden_low_altitude("severe"))).sum())


def test_scenario_keys_for_the_wind_and_the_cable() -> None:
    from core.scenarios import apply_overrides, case

    sc = apply_overrides(
        case(1),
        {
            "scenario.wind": "1,2,0",
            "scenario.wind_x": "-1.5",
            "scenario.turbulence": "light",
            "scenario.gust": "3:1:0,1,0",
            "scenario.seed": "7",
            "scenario.cable": "hybrid",
        },
    )
    assert sc.wind == (-1.5, 2.0, 0.0) and sc.turbulence == "light" and sc.seed == 7
    assert sc.gusts == (Gust(3.0, 1.0, (0.0, 1.0, 0.0)),) and sc.cable == "hybrid"
    assert apply_overrides(case(1), {"scenario.wind_z": 0.5}).wind == (0.0, 0.0, 0.5)
    slack = case("slack")
    assert slack.cable == "hybrid" and slack.thrust_cut == (0.3, 0.3) and case("2") is case(2)
    for key, bad in (
        ("cable", "elastic"),
        ("seed", "-1"),
        ("seed", "nan"),
        ("wind_y", "x"),
        ("turbulence", "gale"),
    ):
        with pytest.raises(ParameterError):
            apply_overrides(case(1), {f"scenario.{key}": bad})
    with pytest.raises(ParameterError):
        case("storm")


@pytest.mark.parametrize(("length", "speed"), [(15.0, 10.0), (3.0, 1.0), (23.0, 1.0), (0.3, 30.0)])
def test_the_closed_form_discretisation_is_the_matrix_exponential_and_van_loans(
    length: float, speed: float
) -> None:
    import scipy.linalg

    from core.wind import _second_order

    tc, dt, sigma = length / speed, DT, 0.7
    a = np.array([[0.0, 1.0], [-1.0 / tc**2, -2.0 / tc]])
    bbt = np.array([[0.0, 0.0], [0.0, 1.0]])
    c0 = np.array([1.0 / tc**2, math.sqrt(3.0) / tc])
    p = scipy.linalg.solve_continuous_lyapunov(a, -bbt)
    van_loan = scipy.linalg.expm(np.block([[-a, bbt], [np.zeros((2, 2)), a.T]]) * dt)
    qd = van_loan[2:, 2:].T @ van_loan[:2, 2:]
    lq, lp = np.linalg.cholesky(0.5 * (qd + qd.T)), np.linalg.cholesky(0.5 * (p + p.T))
    c = c0 * sigma / math.sqrt(float(c0 @ p @ c0))
    ref = [*scipy.linalg.expm(a * dt).ravel(), lq[0, 0], lq[1, 0], lq[1, 1], lp[0, 0], 0.0, lp[1, 1], *c]
    np.testing.assert_allclose(_second_order(sigma, length, speed, dt), ref, rtol=1e-12, atol=1e-15)
