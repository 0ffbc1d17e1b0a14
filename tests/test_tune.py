"""``swingfree tune``: objectives, plant sampling, the search box, and a short real run through the CLI whose
``tuned.toml`` flies with ``--config``."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from app.batch.score import t_a_total
from app.batch.tune import SEARCH_BOX, aggregate, parse_objective, sampled_plants, search_box
from app.batch.tune_report import PAPER_ADAPTIVE_T_A, beats
from app.cli import main
from core.params import GAIN_NAMES, Gains, ParameterError, field_meta
from core.scenarios import case


def test_objectives_mean_worst_and_cvar() -> None:
    scores = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    assert aggregate(scores, parse_objective("mean")) == 4.0
    assert aggregate(scores, parse_objective("worst")) == 10.0
    assert aggregate(scores, parse_objective("cvar:0.2")) == 10.0  # the worst fifth: one flight
    assert aggregate(scores, parse_objective("cvar:0.4")) == 7.0
    assert aggregate(scores, parse_objective("cvar:1")) == 4.0
    for bad in ("median", "cvar:0", "cvar:1.5", "cvar:x"):
        with pytest.raises(ParameterError):
            parse_objective(bad)


def test_score_counts_unsettled_axes_and_failed_flights_as_the_duration() -> None:
    cols = {f"T_a.{a}": np.array([1.0, math.nan, 1.0]) for a in ("x", "y", "z", "gamma_x", "gamma_y")}
    cols["ok"] = np.array([True, True, False])
    assert t_a_total(cols, [30.0, 30.0, 40.0]).tolist() == [5.0, 150.0, 200.0]


def test_sampled_plants_start_with_the_configured_one_and_stay_in_the_stated_spread() -> None:
    sc = case(2)
    plants = sampled_plants(sc, 200, np.random.default_rng(0))
    assert plants[0] == sc and len(plants) == 200
    p0 = sc.plant
    m = np.array([s.plant.m_p / p0.m_p for s in plants[1:]])
    length = np.array([s.plant.l / p0.l for s in plants[1:]])
    drag = np.array(
        [
            [getattr(s.plant, n) / getattr(p0, n) for n in ("c_x", "c_y", "c_z", "c_gx", "c_gy")]
            for s in plants[1:]
        ]
    )
    assert m.min() >= 0.5 and m.max() <= 2.0 and m.min() < 0.6 and m.max() > 1.8
    assert length.min() >= 0.9 and length.max() <= 1.1
    assert drag.min() >= 0.5 and drag.max() <= 2.0
    assert np.allclose(drag, drag[:, :1])  # one drag factor per plant
    assert all(s.gains == sc.gains and s.q0 == sc.q0 for s in plants)


def test_search_box_lies_in_each_safe_range_and_keeps_eps_beyond_the_initial_error() -> None:
    flights = [case(n) for n in (1, 2, 3, 4)]
    box = search_box(tuple(SEARCH_BOX), flights)
    for name, (lo, hi) in box.items():
        meta = field_meta(Gains, name)
        assert meta["min"] < lo < hi <= meta["max"], name
    e0 = np.abs(np.array(case(1).initial_error()))
    assert box["eps_x"][0] > e0[0] and box["eps_y"][0] > e0[1] and box["eps_z"][0] > e0[2]
    with pytest.raises(ParameterError, match="mu_z"):
        search_box(("mu_z",), flights)


def test_a_zero_target_is_met_only_by_zero() -> None:
    assert PAPER_ADAPTIVE_T_A[4][2] == 0.0
    assert beats(0.0, 0.0) and not beats(0.01, 0.0) and beats(4.0, 4.785) and not beats(math.nan, 9.0)


def test_short_tuning_run_writes_gains_trials_and_report_and_the_gains_fly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "tune"
    args = ["--cases", "1,3", "--duration", "4", "--samples", "2", "--trials", "12", "--popsize", "6"]
    assert main(["tune", *args, "--seed", "1", "--out", str(out)]) == 0  # the CLI's entry point, in process
    assert "targets met:" in capsys.readouterr().out
    trials = pq.read_table(out / "trials.parquet").to_pandas()
    assert len(trials) == 12 and trials["generation"].tolist() == [0] * 6 + [1] * 6
    assert {"trial", "objective", "gains.k_dgx", "gains.alpha"} <= set(trials.columns)
    # every flight of 4 s counts at most 5 x 4 s; the best is what tuned.toml holds
    assert trials["objective"].between(0, 20).all()
    best = trials.loc[trials["objective"].idxmin()]
    tuned = tomllib.loads((out / "tuned.toml").read_text())
    assert set(tuned) == {"gains"} and set(tuned["gains"]) == set(GAIN_NAMES)
    for name in ("k_px", "k_dgx", "alpha", "kappa_y"):
        assert tuned["gains"][name] == pytest.approx(best[f"gains.{name}"], rel=1e-12)
    info = json.loads((out / "tune.json").read_text())
    assert info["limits"] == "vehicle" and info["trials"] == 12 and len(info["targets"]) == 2 * 5 + 5
    html = (out / "tune.html").read_text()
    assert "data:image/png;base64," in html and "gain conditions" in html and "Case 3" in html
    fly = [
        "fly",
        "--config",
        str(out / "tuned.toml"),
        "--duration",
        "2",
        "--out",
        str(tmp_path / "f"),
        "--no-report",
    ]
    assert main(fly) == 0
    logged = json.loads(pq.read_schema(tmp_path / "f" / "flight.parquet").metadata[b"swingfree"])
    assert logged["gains"]["k_dgx"] == pytest.approx(tuned["gains"]["k_dgx"], rel=1e-12)


def test_require_conditions_flies_only_candidates_that_pass(tmp_path: Path) -> None:
    out = tmp_path / "tune"
    args = ["--cases", "1", "--duration", "3", "--samples", "1", "--trials", "6", "--popsize", "6"]
    assert main(["tune", *args, "--require-conditions", "--out", str(out)]) == 0
    trials = pq.read_table(out / "trials.parquet").to_pandas()
    assert trials["passes_conditions"].notna().all()
    failed = trials[~trials["passes_conditions"].astype(bool)]
    assert (failed["mean_score"].isna()).all() and (failed["objective"] > 5 * 3).all()
    passed = trials[trials["passes_conditions"].astype(bool)]
    assert passed["mean_score"].notna().all() and (passed["objective"] <= 5 * 3).all()


def test_tpe_sampler_starts_from_the_configured_gains(tmp_path: Path) -> None:
    out = tmp_path / "tpe"
    args = ["--cases", "1", "--duration", "2", "--samples", "1", "--trials", "4", "--popsize", "2"]
    assert main(["tune", *args, "--sampler", "tpe", "--gains", "k_dgx,k_dgy", "--out", str(out)]) == 0
    trials = pq.read_table(out / "trials.parquet").to_pandas()
    assert len(trials) == 4 and trials.loc[0, "gains.k_dgx"] == pytest.approx(Gains().k_dgx)
    lo, hi = SEARCH_BOX["k_dgx"]
    assert trials["gains.k_dgx"].between(lo, hi).all()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--objective", "median"], "objective"),
        (["--cases", "5"], "cases"),
        (["--sampler", "grid"], "sampler"),
        (["--gains", "mu_z"], "cannot be tuned"),
        (["--samples", "0"], "samples"),
        (["--time-limit", "-1"], "time-limit"),
        (["--gains", "k_dgx"], "at least two gains"),
        (["--popsize", "3"], "popsize of at least 4"),
    ],
)
def test_bad_tune_options_give_one_line_and_exit_2(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["tune", *args, "--out", str(tmp_path / "t")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err and "Traceback" not in err


def test_gains_file_for_the_dashboard_is_read_and_checked(tmp_path: Path) -> None:
    from web.tuning import gains_from_file

    good = tmp_path / "tuned.toml"
    good.write_text("# tuned\n[gains]\nk_px = 2.5\nk_dgx = 3\n")
    assert gains_from_file(str(good)) == {"k_px": 2.5, "k_dgx": 3.0}
    bad = tmp_path / "bad.toml"
    for text, message in (
        ("[gains]\nk_px = -1\n", "safe range"),
        ("[gains]\nk_zz = 1\n", "unknown gain"),
        ("[plant]\nm_p = 0.1\n", r"no \[gains\]"),
        ("[gains\n", "cannot read"),
    ):
        bad.write_text(text)
        with pytest.raises(ParameterError, match=message):
            gains_from_file(str(bad))
    with pytest.raises(ParameterError, match="cannot read"):
        gains_from_file(str(tmp_path / "missing.toml"))


def test_time_limit_stops_the_search_before_the_limit(tmp_path: Path) -> None:
    out = tmp_path / "limited"
    args = ["--cases", "1", "--duration", "2", "--samples", "1", "--popsize", "4", "--gains", "k_dgx,k_dgy"]
    assert main(["tune", *args, "--time-limit", "0.001", "--out", str(out)]) == 0
    trials = pq.read_table(out / "trials.parquet").to_pandas()
    assert len(trials) == 4  # the first generation always runs; none after it fits in 1 ms
    assert json.loads((out / "tune.json").read_text())["trials"] == 4
