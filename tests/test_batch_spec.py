"""Sweep specifications: ranges, lists, distributions, grids and seeds (app/batch/spec.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.batch.spec import (
    SweepSpec,
    check_spec,
    flight_seed,
    flight_values,
    parse_random,
    parse_vary,
    random_draws,
)
from core.params import ParameterError


def test_range_gives_n_values_from_a_to_b_inclusive() -> None:
    v = parse_vary("gains.k_dgx=0.5:2:4")
    assert v.name == "gains.k_dgx"
    assert v.values == pytest.approx((0.5, 1.0, 1.5, 2.0), abs=1e-15)
    assert v.values[0] == 0.5 and v.values[-1] == 2.0


def test_list_of_numbers_and_of_words() -> None:
    assert parse_vary("plant.m_p=0.05, 0.1,0.2").values == (0.05, 0.1, 0.2)
    assert parse_vary("scenario.plant_model=point,attitude").values == ("point", "attitude")


@pytest.mark.parametrize(
    "text",
    [
        "gains.k_dgx",
        "gains.k_dgx=",
        "k_dgx=1,2",
        "gains.k_dgx=0.5:2",
        "gains.k_dgx=1:2:x",
        "gains.k_dgx=1:2:0",
        "gains.k_dgx=1:2:1",
        "gains.k_dgx=1,,2",
        "gains.k_dgx=1,fast",
        "gains.k_dgx=nan,1",
    ],
)
def test_malformed_vary_is_a_parameter_error(text: str) -> None:
    with pytest.raises(ParameterError):
        parse_vary(text)


@pytest.mark.parametrize(
    "text",
    ["plant.m_p=U(1,0)", "plant.m_p=LogU(0,1)", "plant.m_p=N(1,0)", "plant.m_p=X(1,2)", "plant.m_p=U(1)"],
)
def test_malformed_random_is_a_parameter_error(text: str) -> None:
    with pytest.raises(ParameterError):
        parse_random(text)


def test_distributions_have_their_support_and_moments() -> None:
    rng = np.random.default_rng(1)
    u = parse_random("plant.m_p=U(0.05,0.2)").draw(rng, 20000)
    assert u.min() >= 0.05 and u.max() <= 0.2 and abs(u.mean() - 0.125) < 0.002
    lu = parse_random("plant.l=LogU(0.5,2)").draw(rng, 20000)
    assert lu.min() >= 0.5 and lu.max() <= 2.0
    assert abs(np.mean(np.log(lu))) < 0.02  # log-uniform on [1/2, 2]: log is uniform around 0
    n = parse_random("gains.k_px=N(4.9,0.3)").draw(rng, 20000)
    assert abs(n.mean() - 4.9) < 0.01 and abs(n.std() - 0.3) < 0.01


def test_grid_is_row_major_with_samples_per_point_and_the_same_seed_gives_the_same_draws() -> None:
    spec = SweepSpec(
        case=1,
        controller="adaptive",
        base={},
        vary=(parse_vary("gains.k_px=1,2"), parse_vary("gains.k_dgx=0.5,1,1.5")),
        random=(parse_random("plant.m_p=U(0.05,0.2)"),),
        samples=2,
        seed=7,
    )
    assert spec.n_flights == 12
    values = flight_values(spec)
    assert values["gains.k_px"] == [1.0] * 6 + [2.0] * 6
    assert values["gains.k_dgx"][:6] == [0.5, 0.5, 1.0, 1.0, 1.5, 1.5]
    assert len(set(values["plant.m_p"])) == 12
    assert values == flight_values(spec)
    other = flight_values(SweepSpec(**{**{f: getattr(spec, f) for f in spec.__slots__}, "seed": 8}))
    assert other["plant.m_p"] != values["plant.m_p"]
    assert random_draws(spec)["plant.m_p"].shape == (12,)


def test_flight_seeds_are_distinct_and_depend_only_on_the_sweep_seed_and_flight() -> None:
    seeds = [flight_seed(3, i) for i in range(1000)]
    assert len(set(seeds)) == 1000
    assert flight_seed(3, 17) == seeds[17] and flight_seed(4, 17) != seeds[17]


def test_check_spec_names_the_option_and_refuses_unknown_or_out_of_range_names() -> None:
    with pytest.raises(ParameterError, match=r"--vary gains\.k_zz"):
        check_spec(SweepSpec(case=1, controller="adaptive", base={}, vary=(parse_vary("gains.k_zz=1,2"),)))
    with pytest.raises(ParameterError, match="safe range"):
        check_spec(SweepSpec(case=1, controller="adaptive", base={}, vary=(parse_vary("gains.k_px=-1,2"),)))
    with pytest.raises(ParameterError, match="varied twice"):
        check_spec(
            SweepSpec(
                case=1,
                controller="adaptive",
                base={},
                vary=(parse_vary("gains.k_px=1,2"),),
                random=(parse_random("gains.k_px=U(1,2)"),),
            )
        )
    assert math.isfinite(parse_vary("scenario.gamma_x0=0:20:3").values[1])
