"""The richer plant in the compiled engine: the slack case, wind in batches, and agreement with the
step-by-step simulator."""

from __future__ import annotations

import numpy as np
import pytest

from app.sim.headless import fly_sim
from core.engine import FlightSpec, run_batch, run_flight
from core.params import ParameterError
from core.scenarios import apply_overrides, case


def test_the_slack_case_goes_slack_when_the_thrust_is_cut_and_snaps_back() -> None:
    sc = case("slack")
    a = run_flight(FlightSpec(sc, "adaptive"))
    slack_t = a.t[a.slack]
    cut_start, cut_len = sc.thrust_cut or (0.0, 0.0)
    assert slack_t[0] == pytest.approx(cut_start)
    # Slack through the cut, taut again within 0.5 s of the thrust's return, and never again.
    assert cut_start + cut_len <= slack_t[-1] < cut_start + cut_len + 0.5
    assert np.all(np.diff(np.flatnonzero(a.slack)) == 1)
    assert np.all(a.tension[a.slack] == 0.0)
    weight = sc.plant.m_p * sc.plant.g
    after = a.t > slack_t[-1]
    assert a.tension[after].max() > 1.5 * weight  # the snap
    # At t = 0 the climb starts from rest with a vertical force: both accelerate at f_z / (m_q + m_p) - g,
    # so the cable holds m_p f_z / (m_q + m_p).
    assert a.force[0, 0] == a.force[0, 1] == 0.0
    assert a.tension[0] == pytest.approx(
        sc.plant.m_p * a.force[0, 2] / (sc.plant.m_q + sc.plant.m_p), rel=1e-9
    )
    assert a.summary["slack_fraction"] == pytest.approx(a.slack.mean())
    assert a.summary["ok"]


def test_the_engine_flies_the_step_by_step_simulators_richer_plant() -> None:
    sc = apply_overrides(
        case("slack"),
        {
            "scenario.wind": "0.8,-0.4,0",
            "scenario.turbulence": "0.3",
            "scenario.seed": "5",
            "scenario.duration": 3,
        },
    )
    a = run_flight(FlightSpec(sc, "adaptive"))
    frame = fly_sim(sc, "adaptive").recorder.frame()
    q = frame[["x", "y", "z", "gamma_x", "gamma_y"]].to_numpy()
    np.testing.assert_allclose(q, a.q, rtol=0.0, atol=1e-9)
    assert a.slack.any()


def test_a_taut_hybrid_flight_in_the_engine_is_the_rigid_one() -> None:
    rigid = run_flight(FlightSpec(case(4), "adaptive"))
    hybrid = run_flight(FlightSpec(apply_overrides(case(4), {"scenario.cable": "hybrid"}), "adaptive"))
    assert not hybrid.slack.any()
    np.testing.assert_allclose(hybrid.q, rigid.q, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(hybrid.dq, rigid.dq, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(hybrid.tension, rigid.tension, rtol=0.0, atol=1e-9)


def test_wind_in_a_batch_is_seeded_per_flight_and_pushes_downwind() -> None:
    base = apply_overrides(case(1), {"scenario.duration": 8, "scenario.turbulence": "light"})
    specs = [
        FlightSpec(apply_overrides(base, {"scenario.wind_x": w}), "adaptive", seed=s)
        for w, s in ((-2.0, 1), (0.0, 1), (2.0, 1), (2.0, 2))
    ]
    batch = run_batch(specs)
    again = run_batch(specs[::-1])
    mean_x = batch.columns["mean.x"]
    np.testing.assert_array_equal(mean_x, again.columns["mean.x"][::-1])  # not the batch's order
    # The adaptive law's drag estimate takes up the wind slowly: the mean x error sits downwind.
    assert mean_x[0] < mean_x[1] < mean_x[2]
    assert mean_x[2] != mean_x[3]  # another seed, other turbulence
    assert run_flight(specs[2]).summary["mean.x"] == pytest.approx(mean_x[2], rel=0, abs=1e-12)


ATTITUDE = {"scenario.plant_model": "attitude"}


def test_a_taut_hybrid_attitude_flight_in_still_air_is_the_plain_attitude_flight() -> None:
    plain = run_flight(FlightSpec(apply_overrides(case(4), ATTITUDE), "adaptive"))
    hybrid = run_flight(
        FlightSpec(apply_overrides(case(4), ATTITUDE | {"scenario.cable": "hybrid"}), "adaptive")
    )
    assert not hybrid.slack.any()
    np.testing.assert_allclose(hybrid.q, plain.q, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(hybrid.dq, plain.dq, rtol=0.0, atol=1e-9)
    # The step-by-step simulator's plant for it (core.plant_attitude_cable) is the plain attitude flight too.
    short = {"scenario.duration": 3}
    sc = apply_overrides(case(3), ATTITUDE | short | {"scenario.cable": "hybrid"})
    ref = run_flight(FlightSpec(apply_overrides(case(3), ATTITUDE | short), "adaptive"))
    frame = fly_sim(sc, "adaptive").recorder.frame()
    assert not frame["slack"].any()
    q = frame[["x", "y", "z", "gamma_x", "gamma_y"]].to_numpy()
    np.testing.assert_allclose(q, ref.q, rtol=0.0, atol=1e-9)


def test_the_engine_flies_the_step_by_step_attitude_lag_plant_in_wind_with_a_slack_cable() -> None:
    sc = apply_overrides(
        case("slack"),
        ATTITUDE
        | {
            "scenario.wind": "0.8,-0.4,0",
            "scenario.turbulence": "0.3",
            "scenario.gust": "1:0.5:1,0.5,0",
            "scenario.seed": "5",
            "scenario.duration": 3,
        },
    )
    a = run_flight(FlightSpec(sc, "adaptive"))
    frame = fly_sim(sc, "adaptive").recorder.frame()
    q = frame[["x", "y", "z", "gamma_x", "gamma_y"]].to_numpy()
    np.testing.assert_allclose(q, a.q, rtol=0.0, atol=1e-9)
    np.testing.assert_allclose(frame["tension"].to_numpy(), a.tension, rtol=0.0, atol=1e-9)
    np.testing.assert_array_equal(frame["slack"].to_numpy(), a.slack)
    assert a.slack.any()  # the thrust cut slackens the cable behind the lag too
    # The lag is there: the same flight on the point plant goes elsewhere.
    point = run_flight(FlightSpec(apply_overrides(sc, {"scenario.plant_model": "point"}), "adaptive"))
    assert np.abs(point.q - a.q).max() > 1e-3


def test_the_attitude_lag_plant_drifts_downwind_as_the_point_plant_does() -> None:
    offsets = {}
    for model in ("point", "attitude"):
        specs = [
            FlightSpec(
                apply_overrides(
                    case(1), {"scenario.duration": 10, "scenario.wind_x": w, "scenario.plant_model": model}
                ),
                "adaptive",
            )
            for w in (-2.0, 0.0, 2.0)
        ]
        batch = run_batch(specs)
        assert batch.columns["ok"].all()
        tail_x = batch.columns["tail.mean.x"]
        offsets[model] = tail_x - tail_x[1]  # the steady offset the wind makes, m
    for model, off in offsets.items():
        assert off[0] < -0.01 and off[2] > 0.01, (model, off)  # downwind, both ways
    ratio = offsets["attitude"][[0, 2]] / offsets["point"][[0, 2]]
    assert np.all((ratio > 0.8) & (ratio < 1.25)), ratio  # the lag barely changes the steady offset


def test_the_log_columns_tension_and_slack_agree_between_the_engine_and_the_simulator() -> None:
    from app.sim.headless import fly_engine
    from core.log_schema import CABLE_COLUMNS

    for sc in (case("slack"), apply_overrides(case(1), {"scenario.duration": 2})):
        ref = fly_sim(sc, "adaptive").recorder.frame()
        got = fly_engine(sc, "adaptive").columns()
        for name in CABLE_COLUMNS:
            np.testing.assert_allclose(got[name], ref[name].to_numpy(), rtol=0.0, atol=1e-9, err_msg=name)
        assert ref["slack"].dtype == bool
    assert ref["tension"].iloc[-1] > 0.0


def test_the_flight_score_penalises_slack() -> None:
    from app.batch.score import flight_score, t_a_total

    specs = [
        FlightSpec(case("slack"), "adaptive"),
        FlightSpec(apply_overrides(case("slack"), {"scenario.cable": "rigid"}), "adaptive"),
    ]
    batch = run_batch(specs)
    durations = [10.0, 10.0]
    fraction = batch.columns["slack_fraction"]
    assert fraction[0] > 0.03  # 0.31 s of 10 s slack
    assert fraction[1] > 0.0  # the rigid cable pushes in the cut: it would have gone slack
    penalty = flight_score(batch.columns, durations) - t_a_total(batch.columns, durations)
    np.testing.assert_allclose(penalty, 5 * fraction * 10.0, rtol=1e-12)


def test_the_engine_refuses_mocap_faults_on_the_papers_unlimited_model_rather_than_ignoring_them() -> None:
    # Faults are flown through the station's supervision (tests/test_engine_faults.py), which needs the
    # vehicle's limits, as in swingfree fly.
    sc = apply_overrides(case(1), {"scenario.mocap_noise": "0.001", "scenario.limits": "paper"})
    with pytest.raises(ParameterError, match="mocap_\\* and payload_loss faults need"):
        run_batch([FlightSpec(sc, "adaptive")])
