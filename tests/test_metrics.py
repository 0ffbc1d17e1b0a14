"""Metrics of docs/interfaces.md 3.2 on synthetic signals whose answers are known in closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.metrics import AXES, MetricsError, compute_metrics

H = 0.01  # s, sample spacing


def log(t: np.ndarray, **signals: np.ndarray) -> dict[str, np.ndarray]:
    """Columns for compute_metrics: every axis at its target unless given."""
    cols = {"t": t, "x_d": np.full_like(t, 0.5), "y_d": np.full_like(t, -1.0), "z_d": np.full_like(t, -1.7)}
    defaults = {"x": 0.5, "y": -1.0, "z": -1.7, "gamma_x": 0.0, "gamma_y": 0.0}
    for axis in AXES:
        cols[axis] = signals.get(axis, np.full_like(t, defaults[axis]))
    return cols


def test_exponential_decay_matches_the_geometric_series() -> None:
    n_samples, amp, tau, band = 3000, 0.9, 1.7, 0.08
    t = np.arange(n_samples) * H
    x = 0.5 + amp * np.exp(-t / tau)
    m = compute_metrics(log(t, x=x))["axes"]["x"]
    t_exit = tau * math.log(amp / band)  # the envelope leaves the band here (not on a sample)
    k0 = math.floor(t_exit / H) + 1  # first sample inside the band
    r = math.exp(-H / tau)
    n = n_samples - k0
    mean_d = amp * r**k0 * (1 - r**n) / ((1 - r) * n)
    mean_sq = amp**2 * r ** (2 * k0) * (1 - r ** (2 * n)) / ((1 - r * r) * n)
    assert m["T_a"] == pytest.approx(k0 * H)
    assert m["M_r"] == pytest.approx(amp * r**k0)
    assert m["mean"] == pytest.approx(0.5 + mean_d)
    assert m["sigma_d"] == pytest.approx(math.sqrt(mean_sq - mean_d**2), rel=1e-9)


def test_step_into_the_band() -> None:
    t = np.arange(1000) * H
    y = np.where(t < 2.0 - 1e-9, -1.0 + 0.5, -1.0 + 0.01)
    m = compute_metrics(log(t, y=y))["axes"]["y"]
    assert m["T_a"] == pytest.approx(2.0)
    assert m["M_r"] == pytest.approx(0.01)
    assert m["sigma_d"] == pytest.approx(0.0, abs=1e-12)
    assert m["mean"] == pytest.approx(-0.99)


def test_noise_of_known_std_never_leaves_the_band() -> None:
    rng = np.random.default_rng(7)
    t = np.arange(20000) * H
    z = -1.7 + rng.normal(0.0, 0.004, t.size)
    m = compute_metrics(log(t, z=z))["axes"]["z"]
    assert m["T_a"] == 0.0
    assert m["sigma_d"] == pytest.approx(0.004, rel=0.03)
    assert m["mean"] == pytest.approx(-1.7, abs=1e-3)


def test_angles_are_measured_in_degrees() -> None:
    t = np.arange(1000) * H
    gx = np.radians(np.where(t < 3.0 - 1e-9, 10.0, 2.0))  # 2 deg is inside the 3 deg band
    m = compute_metrics(log(t, gamma_x=gx))["axes"]["gamma_x"]
    assert m["T_a"] == pytest.approx(3.0)
    assert m["M_r"] == pytest.approx(2.0)
    assert m["mean"] == pytest.approx(2.0)


def test_not_settled_when_the_last_sample_is_outside() -> None:
    t = np.arange(500) * H
    x = np.full_like(t, 0.5)
    x[-1] = 0.7
    m = compute_metrics(log(t, x=x))["axes"]["x"]
    assert m["T_a"] is None and m["sigma_d"] is None and m["M_r"] is None and m["mean"] is None
    assert m["tail"]["M_r"] == pytest.approx(0.2)


def test_not_settled_with_less_than_one_second_left() -> None:
    t = np.arange(500) * H  # ends at 4.99 s
    x = np.where(t < 4.2 - 1e-9, 1.0, 0.5)
    assert compute_metrics(log(t, x=x))["axes"]["x"]["T_a"] is None
    x = np.where(t < 3.9 - 1e-9, 1.0, 0.5)
    assert compute_metrics(log(t, x=x))["axes"]["x"]["T_a"] == pytest.approx(3.9)


def test_t0_discards_earlier_samples_and_offsets_t_a() -> None:
    t = np.arange(4000) * H
    x = np.where(t < 5.0 - 1e-9, 1.0, 0.5)  # outside before 5 s
    x = np.where((t >= 20.0 - 1e-9) & (t < 23.0 - 1e-9), 0.7, x)  # a disturbance at 20 s
    m = compute_metrics(log(t, x=x), t0=19.5)
    assert m["t0"] == 19.5
    assert m["axes"]["x"]["T_a"] == pytest.approx(23.0 - 19.5)


def test_tail_is_the_last_ten_seconds() -> None:
    t = np.arange(3000) * H  # 0..29.99 s
    x = 0.5 + np.where(t >= 29.99 - 10.0 - 1e-9, 0.01, 0.05)
    tail = compute_metrics(log(t, x=x))["axes"]["x"]["tail"]
    assert tail["M_r"] == pytest.approx(0.01)
    assert tail["mean"] == pytest.approx(0.51)


def test_window_tail_moves_the_main_window() -> None:
    t = np.arange(3000) * H
    x = 0.5 + np.where(t >= 29.99 - 5.0 - 1e-9, 0.01, 0.05)
    m = compute_metrics(log(t, x=x), window="tail:5")
    assert m["window"] == "tail:5"
    assert m["axes"]["x"]["M_r"] == pytest.approx(0.01)
    assert m["axes"]["x"]["T_a"] == 0.0


def test_mass_estimate_final_value_and_thresholds_reported() -> None:
    t = np.arange(300) * H
    cols = log(t)
    cols["mp_hat"] = np.linspace(0, 0.07, t.size)
    m = compute_metrics(cols)
    assert m["mp_hat_final"] == pytest.approx(0.07)
    assert m["thresholds"] == {"x": 0.08, "y": 0.1, "z": 0.03, "gamma_x": 3.0, "gamma_y": 3.5}


@pytest.mark.parametrize(
    ("t", "message"),
    [(np.array([]), "no samples"), (np.array([0.0, 0.1, 0.1]), "strictly increasing")],
)
def test_bad_signals_are_refused(t: np.ndarray, message: str) -> None:
    with pytest.raises(MetricsError, match=message):
        compute_metrics(log(t))


@pytest.mark.parametrize("window", ["tail", "tail:-1", "tail:x", "last:5"])
def test_bad_window_is_refused(window: str) -> None:
    t = np.arange(300) * H
    with pytest.raises(MetricsError):
        compute_metrics(log(t), window=window)
