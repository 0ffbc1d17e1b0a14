"""Scenarios as data, dotted overrides, and the one table of parameter ranges."""

from __future__ import annotations

import math

import pytest

from core.params import GAIN_NAMES, Gains, ParameterError, PlantParams, check_value, field_meta, with_values
from core.scenarios import CASES, apply_overrides, case, validate


def test_defaults_are_the_papers_and_paper_notes() -> None:
    g, p = Gains(), PlantParams()
    assert (p.m_q, p.m_p, p.l, p.g) == (1.0082, 0.0761, 1.085, 9.81)
    assert (g.alpha, g.k_px, g.k_dx, g.k_pz, g.k_dz, g.k_dgx, g.mu_x, g.mu_mp, g.mu_z) == (
        0.5,
        4.9,
        8.0,
        16.0,
        9.0,
        0.7,
        2.0,
        1.2,
        10.0,
    )
    # docs/paper-notes.md 4: barrier stiffness at e = 0, 2 kappa / eps^2, is 10 % of k_p.
    for k, kappa, eps in (
        (g.k_px, g.kappa_x, g.eps_x),
        (g.k_py, g.kappa_y, g.eps_y),
        (g.k_pz, g.kappa_z, g.eps_z),
    ):
        assert 2 * kappa / eps**2 == pytest.approx(0.1 * k)


def test_cases_as_in_the_paper() -> None:
    assert CASES[2].plant.m_p == 0.1789
    assert math.degrees(CASES[3].q0[3]) == pytest.approx(22.1)
    assert CASES[4].disturbance is not None and CASES[4].t0 == 19.5
    for sc in CASES.values():
        validate(sc)
        # eps = 1.5 |e(0)| (docs/paper-notes.md 4)
        assert sc.gains.eps_x == pytest.approx(1.5 * abs(sc.initial_error()[0]))


def test_overrides_change_only_what_is_named() -> None:
    sc = apply_overrides(
        case(1),
        {"gains.k_px": "5.2", "plant.m_p": 0.1789, "scenario.duration": "12", "scenario.gamma_x0": "10"},
    )
    assert sc.gains.k_px == 5.2 and sc.gains.k_py == 4.9
    assert sc.plant.m_p == 0.1789 and sc.duration == 12.0
    assert sc.q0[3] == pytest.approx(math.radians(10))


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"gains.k_qq": 1}, "unknown gain"),
        ({"plant.mass": 1}, "unknown plant parameter"),
        ({"foo.bar": 1}, "unknown key"),
        ({"gains.k_px": "abc"}, "must be a number"),
        ({"gains.k_px": "nan"}, "finite"),
        ({"plant.m_p": -0.1}, "outside its safe range"),
        ({"plant.m_p": 0}, "outside its safe range"),
        ({"gains.k_px": 1e6}, "outside its safe range"),
        ({"scenario.duration": "-3"}, "positive"),
        ({"scenario.barrier": "round"}, "barrier"),
    ],
)
def test_bad_overrides_are_refused_with_a_message(overrides: dict, message: str) -> None:
    with pytest.raises(ParameterError, match=message):
        apply_overrides(case(1), overrides)


def test_start_outside_the_barrier_is_refused() -> None:
    with pytest.raises(ParameterError, match="eq 17"):
        validate(apply_overrides(case(1), {"gains.eps_z": 0.05}))


def test_every_gain_has_unit_group_and_range() -> None:
    for name in GAIN_NAMES:
        meta = field_meta(Gains, name)
        assert meta["unit"] and meta["group"] in {"position", "swing", "barrier", "adaptation"}
        assert meta["min"] < getattr(Gains(), name) <= meta["max"]


def test_check_value_refuses_non_numbers_and_bools() -> None:
    for bad in ("1", None, True, [1.0], math.inf):
        with pytest.raises(ParameterError):
            check_value(Gains, "k_px", bad)
    assert with_values(Gains(), {"k_px": 3}).k_px == 3.0
