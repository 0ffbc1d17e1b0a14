"""The paper's gain conditions (core.conditions, ``swingfree check-gains``) against independent computations."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from core.conditions import MassPrior, default_prior, evaluate, inertia_bounds
from core.controllers.adaptive import error_barrier
from core.params import Gains, ParameterError, PlantParams, with_values

PLANT = PlantParams()
PAPER_GAINS = Gains()
RANGE_40 = math.radians(40.0)
STEP_1 = math.radians(1.0)


def inertia_eq2(gx: float, gy: float, m_q: float, m_p: float, l: float) -> np.ndarray:
    """``M_c`` typed again from the paper's eq (2), independent of core.model."""
    sx, cx, sy, cy = math.sin(gx), math.cos(gx), math.sin(gy), math.cos(gy)
    mt = m_q + m_p
    return np.array(
        [
            [mt, 0, 0, m_p * l * cx * cy, -m_p * l * sx * sy],
            [0, mt, 0, 0, m_p * l * cy],
            [0, 0, mt, m_p * l * sx * cy, m_p * l * cx * sy],
            [m_p * l * cx * cy, 0, m_p * l * sx * cy, m_p * l * l * cy * cy, 0],
            [-m_p * l * sx * sy, m_p * l * cy, m_p * l * cx * sy, 0, m_p * l * l],
        ]
    )


def eig_extremes(masses: list[float], deg: float = 40.0, n: int = 81) -> tuple[float, float]:
    """Smallest and largest eigenvalue of eq (2) over an n x n grid on +-deg and the given masses."""
    angles = np.radians(np.linspace(-deg, deg, n))
    lo, hi = math.inf, -math.inf
    for m in masses:
        for gx in angles:
            for gy in angles:
                ev = np.linalg.eigvalsh(inertia_eq2(gx, gy, PLANT.m_q, m, PLANT.l))
                lo, hi = min(lo, ev[0]), max(hi, ev[-1])
    return lo, hi


def test_inertia_bounds_match_eq2_eigenvalues_over_the_grid_and_the_prior() -> None:
    prior = default_prior(PLANT)
    ib = inertia_bounds(PLANT, prior, RANGE_40, STEP_1)
    assert ib.grid_points == 81
    # A denser search over the masses finds nothing beyond the ends: the eigenvalues grow with m_p.
    masses = list(np.linspace(prior.m_p_min, prior.m_p_max, 4))
    lam_m, lam_M = eig_extremes(masses)
    assert ib.lambda_m == pytest.approx(lam_m, rel=1e-12)
    assert ib.lambda_M == pytest.approx(lam_M, rel=1e-12)
    assert 0.0 < ib.lambda_m < ib.lambda_M


def test_wider_swing_range_lowers_lambda_m() -> None:
    prior = MassPrior(PLANT.m_p, PLANT.m_p)
    narrow = inertia_bounds(PLANT, prior, math.radians(10.0), STEP_1)
    wide = inertia_bounds(PLANT, prior, math.radians(60.0), STEP_1)
    assert wide.lambda_m < narrow.lambda_m


def test_paper_gains_fail_34_against_an_independent_bound() -> None:
    prior = default_prior(PLANT)
    lam_m, _ = eig_extremes([prior.m_p_min])
    _, lam_M = eig_extremes([prior.m_p_max])
    bound = lam_M / (2.0 * math.sqrt(lam_m * prior.m_p_min * PLANT.g * PLANT.l))
    row = evaluate(PAPER_GAINS, PLANT, prior, RANGE_40, STEP_1).by_name("alpha (34)")
    assert row.rhs == pytest.approx(bound, rel=1e-12)
    assert row.lhs == PAPER_GAINS.alpha
    assert not row.passed
    # Even with the payload mass known exactly, alpha = 0.5 is far below the bound.
    lam_m1, lam_M1 = eig_extremes([PLANT.m_p])
    exact = lam_M1 / (2.0 * math.sqrt(lam_m1 * PLANT.m_p * PLANT.g * PLANT.l))
    known = evaluate(PAPER_GAINS, PLANT, MassPrior(PLANT.m_p, PLANT.m_p)).by_name("alpha (34)")
    assert known.rhs == pytest.approx(exact, rel=1e-12)
    assert PAPER_GAINS.alpha < exact < bound


def test_34_passes_with_alpha_above_the_bound() -> None:
    res = evaluate(PAPER_GAINS, PLANT)
    bound = res.by_name("alpha (34)").rhs
    assert evaluate(with_values(PAPER_GAINS, {"alpha": 1.01 * bound}), PLANT).by_name("alpha (34)").passed
    assert not evaluate(with_values(PAPER_GAINS, {"alpha": 0.99 * bound}), PLANT).by_name("alpha (34)").passed


def test_paper_gains_fail_49_because_the_damping_gains_differ() -> None:
    res = evaluate(PAPER_GAINS, PLANT)
    row = res.by_name("k_d equal (49)")
    assert not row.passed
    assert row.lhs == pytest.approx(PAPER_GAINS.k_dz - PAPER_GAINS.k_dx)
    assert res.r == pytest.approx((0.5 / 8.0, 0.5 / 8.0, 0.5 / 9.0))
    assert not res.by_name("alpha lower (49)").passed
    assert not res.by_name("r (50)").passed
    equal = evaluate(with_values(PAPER_GAINS, {"k_dz": PAPER_GAINS.k_dx}), PLANT).by_name("k_d equal (49)")
    assert equal.passed


@pytest.mark.parametrize("excess", [1.01, 1.5, 4.0, 16.0])
def test_eta1_is_negative_whenever_kd_exceeds_2_alpha(excess: float) -> None:
    alpha = 0.5
    gains = with_values(PAPER_GAINS, {"alpha": alpha, "k_dx": excess * 2.0 * alpha})
    row = evaluate(gains, PLANT).by_name("eta_1 (65)")
    assert row.lhs < 0.0
    assert not row.passed


def test_eta1_threshold_is_alpha_squared_over_two() -> None:
    # max over k_d of alpha k_d - k_d^2/2 is alpha^2/2 (at k_d = alpha): eta_1 > 0 iff alpha^2/2 exceeds the rest.
    prior = default_prior(PLANT)
    _, lam_M = eig_extremes([prior.m_p_max])
    alpha_star = math.sqrt(lam_M + 4.0 * prior.m_p_max**2)
    for factor, expect in ((1.01, True), (0.99, False)):
        a = factor * alpha_star
        row = evaluate(with_values(PAPER_GAINS, {"alpha": a, "k_dx": a}), PLANT, prior).by_name("eta_1 (65)")
        assert row.lhs == pytest.approx(a * a / 2.0 - lam_M / 2.0 - 2.0 * prior.m_p_max**2, rel=1e-9)
        assert row.passed is expect


def test_eta4_needs_a_swing_drag_of_several_newton_metre_seconds() -> None:
    prior = default_prior(PLANT)
    _, lam_M = eig_extremes([prior.m_p_max])
    l = PLANT.l
    needed = (lam_M / 2 + 2 * l * l + prior.m_p_max * l * l + PAPER_GAINS.k_dgx**2 / 2) / PAPER_GAINS.alpha
    assert (
        5.0 < needed < 9.0
    )  # docs/paper-notes.md section 3: "about 7 N m s"; physical values are ~0.005-0.05
    assert not evaluate(PAPER_GAINS, PLANT, prior).by_name("eta_4 (65)").passed
    # With alpha = 1 the needed drag halves and fits the plant's admissible range: the threshold is exact.
    gains = with_values(PAPER_GAINS, {"alpha": 1.0})
    for factor, expect in ((1.01, True), (0.99, False)):
        plant = with_values(PLANT, {"c_gx": factor * needed * PAPER_GAINS.alpha})
        assert evaluate(gains, plant, prior).by_name("eta_4 (65)").passed is expect


def test_50_is_evaluated_as_printed_with_c_gamma_squared() -> None:
    prior = default_prior(PLANT)
    _, lam_M = eig_extremes([prior.m_p_max])
    plant = with_values(PLANT, {"c_gx": 0.4, "c_gy": 0.3})
    l = PLANT.l
    printed = max(
        0.5,
        math.sqrt(4 * l * l + 2 * prior.m_p_max * l * l + lam_M) / 0.4**2,
        math.sqrt(6 * l * l + lam_M) / 0.3**2,
    )
    assert evaluate(PAPER_GAINS, plant, prior).by_name("r (50)").rhs == pytest.approx(printed, rel=1e-12)


def test_zeta_is_the_minimum_of_the_error_barrier() -> None:
    res = evaluate(PAPER_GAINS, PLANT)
    for eps, zeta in zip((PAPER_GAINS.eps_x, PAPER_GAINS.eps_y, PAPER_GAINS.eps_z), res.zeta, strict=True):
        samples = [error_barrier(e, eps) for e in np.linspace(-0.99 * eps, 0.99 * eps, 401)]
        assert min(samples) == pytest.approx(zeta, rel=1e-12)


# Gains chosen to satisfy every condition: r = alpha/k_d = 1, alpha inside the beta window, and a swing drag of
# 5 N m s/rad (the largest the plant admits; real cables have ~0.005-0.05).
SATISFYING = {"alpha": 8.0, "k_dx": 8.0, "k_dy": 8.0, "k_dz": 8.0}
DRAGGY = {"c_gx": 5.0, "c_gy": 5.0}


def test_gains_chosen_to_satisfy_every_condition_pass_them_all() -> None:
    gains = with_values(PAPER_GAINS, SATISFYING)
    plant = with_values(PLANT, DRAGGY)
    prior = default_prior(plant)
    res = evaluate(gains, plant, prior, initial_error=(-1.0, 2.5, 0.1))
    assert [c.name for c in res.failed] == []
    assert res.all_passed
    # The alpha window of (49)/(75), computed here from independent eigenvalues.
    _, lam_M = eig_extremes([prior.m_p_max])
    l, r = PLANT.l, 1.0
    kx = 4 * l * l + 2 * prior.m_p_max * l * l + lam_M
    ky = 6 * l * l + lam_M
    b1, b2 = 5.0 - math.sqrt(25.0 - kx), 5.0 + math.sqrt(25.0 - kx)
    b3, b4 = 5.0 - math.sqrt(25.0 - ky), 5.0 + math.sqrt(25.0 - ky)
    assert res.by_name("alpha upper (49)").rhs == pytest.approx(min(b2, b4), rel=1e-12)
    lower = res.by_name("alpha lower (49)").rhs
    assert lower >= max(b1, b3, r * math.sqrt(lam_M + 4 * prior.m_p_max**2)) - 1e-12
    assert lower < 8.0 < min(b2, b4)


def test_true_positive_definiteness_of_P_catches_what_the_appendix_drops() -> None:
    # All eta_1..eta_5 > 0, yet P is indefinite because of p_14 = -alpha k_dgx / 2 (dropped in (70)-(71)).
    gains = with_values(PAPER_GAINS, SATISFYING)
    base = evaluate(gains, with_values(PLANT, DRAGGY))
    lam_M, m_hi, l = base.inertia.lambda_M, base.prior.m_p_max, PLANT.l
    c_edge = (lam_M / 2 + 2 * l * l + m_hi * l * l + gains.k_dgx**2 / 2) / gains.alpha
    res = evaluate(gains, with_values(PLANT, {"c_gx": c_edge + 0.01 / gains.alpha, "c_gy": 5.0}))
    eta1, eta4 = res.by_name("eta_1 (65)").lhs, res.by_name("eta_4 (65)").lhs
    assert 0.0 < eta4 < 0.02 and eta1 > 0.0
    assert eta1 * eta4 < (gains.alpha * gains.k_dgx / 2) ** 2
    assert all(res.by_name(f"eta_{i} (65)").passed for i in range(1, 9))
    assert not res.by_name("P > 0 (67)").passed


def test_bad_prior_and_swing_range_are_parameter_errors() -> None:
    with pytest.raises(ParameterError):
        evaluate(PAPER_GAINS, PLANT, MassPrior(0.2, 0.1))
    with pytest.raises(ParameterError):
        evaluate(PAPER_GAINS, PLANT, MassPrior(0.0, 0.1))
    with pytest.raises(ParameterError):
        evaluate(PAPER_GAINS, PLANT, swing_range=math.radians(95.0))


def _strict_json(text: str) -> dict:
    def reject(token: str) -> None:
        raise ValueError(f"non-JSON number {token}")

    return json.loads(text, parse_constant=reject)


def test_check_gains_json_reports_the_paper_gains_failing(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-gains", "--json"]) == 0
    out = _strict_json(capsys.readouterr().out)
    assert out["all_passed"] is False
    failed = set(out["failed"])
    assert {"alpha (34)", "k_d equal (49)", "eta_1 (65)", "eta_4 (65)"} <= failed
    assert out["swing_range_deg"] == pytest.approx(40.0)
    assert out["lambda_m"] < out["lambda_M"]
    assert "sufficient, not necessary" in out["sufficient_not_necessary"]
    names = [c["name"] for c in out["conditions"]]
    assert len(names) == len(set(names))
    assert {f"eta_{i} (65)" for i in range(1, 9)} <= set(names)
    row34 = next(c for c in out["conditions"] if c["name"] == "alpha (34)")
    assert row34["passed"] is False and row34["lhs"] == 0.5 and row34["rhs"] > 0.5


def test_check_gains_text_table_and_exit_zero_when_everything_passes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    config = tmp_path / "gains.toml"
    config.write_text(
        "[gains]\n"
        + "".join(f"{k} = {v}\n" for k, v in SATISFYING.items())
        + "[plant]\n"
        + "".join(f"{k} = {v}\n" for k, v in DRAGGY.items())
    )
    assert main(["check-gains", "--config", str(config)]) == 0
    text = capsys.readouterr().out
    assert "FAIL" not in text and "PASS" in text
    assert "0 of " in text and "sufficient, not necessary" in text
    assert main(["check-gains"]) == 0
    text = capsys.readouterr().out
    assert "FAIL" in text and "lambda_m" in text and "lambda_M" in text


def test_check_gains_swing_range_and_prior_options_change_lambda(capsys: pytest.CaptureFixture[str]) -> None:
    main(["check-gains", "--json", "--swing-range", "20", "--mp-min", "0.07", "--mp-max", "0.08"])
    narrow = _strict_json(capsys.readouterr().out)
    main(["check-gains", "--json"])
    default = _strict_json(capsys.readouterr().out)
    assert narrow["mass_prior"]["m_p_min"] == 0.07
    assert narrow["lambda_m"] > default["lambda_m"]
    assert narrow["lambda_M"] < default["lambda_M"]


def test_eps_inside_the_start_error_is_a_failing_row_not_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-gains", "--json", "--set", "gains.eps_x=0.5"]) == 0
    out = _strict_json(capsys.readouterr().out)
    assert "eps_x (17)" in out["failed"]


@pytest.mark.parametrize(
    "argv",
    [
        ["--set", "gains.nope=1"],
        ["--set", "gains.alpha=-1"],
        ["--set", "plant.m_p=abc"],
        ["--mp-min", "0"],
        ["--mp-min", "0.3", "--mp-max", "0.1"],
        ["--swing-range", "90"],
        ["--case", "7"],
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-gains", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err
