"""The operator's legs while flying (*Step test*, *Go to*, *Set down and land*) through the station's mailbox, on
the simulated plant: legs in the log and in the leg metrics, refusals with a reason, a set-down from the air."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.recording.recorder import FlightRecorder
from app.station.operator_legs import go_to_legs, step_test_legs
from app.station.settings import LiveSettings
from app.station.sim_port import SimStation
from app.station.ticks import flight_end
from core.controllers.adaptive import AdaptiveController
from core.loop import initial_loop_state
from core.metrics import leg_metrics
from core.phases import PhaseState
from core.scenarios import Scenario, apply_overrides, case


def _fly(sc: Scenario, seconds: float, actions: dict[float, object]) -> tuple[FlightRecorder, SimStation]:
    rec = FlightRecorder(with_truth=True)
    sim = SimStation(sc, "adaptive", LiveSettings(), rec)
    dt = 1.0 / sc.control_rate
    pending = sorted(actions.items(), key=lambda kv: kv[0])
    for i in range(int(seconds * sc.control_rate)):
        t = i * dt
        while pending and t >= pending[0][0] - 1e-12:
            pending.pop(0)[1](sim.station)  # type: ignore[operator]
        sim.measure_and_step(t)
        sim.actuate(dt)
    return rec, sim


def test_a_step_test_on_a_flight_without_a_mission_flies_two_legs_with_their_metrics() -> None:
    target = case(1).target
    legs = step_test_legs(target, "x", 0.5, 8.0)
    rec, _ = _fly(dataclasses.replace(case(1), duration=60.0), 30.0, {12.0: lambda s: s.fly_legs(legs)})
    df = rec.frame()
    assert sorted(set(df["leg"].tolist())) == [0, 1, 2, 3]  # out, back, then the return held
    one, two = df[df["leg"] == 1], df[df["leg"] == 2]
    assert one["t"].iloc[0] == pytest.approx(12.0, abs=0.01) and len(one) == pytest.approx(8000, abs=2)
    assert one["x_d"].iloc[0] == pytest.approx(target[0] + 0.5) and two["x_d"].iloc[0] == pytest.approx(
        target[0]
    )
    assert abs(one["x"].iloc[-1] - (target[0] + 0.5)) < 0.08  # the step was flown
    metrics = leg_metrics(df)
    assert [m["leg"] for m in metrics[:2]] == [1, 2]
    assert metrics[0]["axes"]["x"]["T_a"] is not None and 0.0 < metrics[0]["axes"]["x"]["T_a"] < 8.0
    assert [e["details"]["action"] for e in rec.events if e["kind"] == "operator"] == ["legs"]


def test_a_step_beyond_the_barrier_is_refused_and_a_go_to_moves_there_instead() -> None:
    target = case(1).target
    far = (target[0] + 2.0, target[1], target[2])  # 2 m in x: beyond eps_x = 1.5 m as a step
    rec, _ = _fly(
        dataclasses.replace(case(1), duration=60.0),
        25.0,
        {
            10.0: lambda s: s.fly_legs(step_test_legs(target, "x", 2.0, 5.0)),
            11.0: lambda s: s.fly_legs(go_to_legs(far, 0.5)),
        },
    )
    refused = [e for e in rec.events if e["kind"] == "legs_refused"]
    assert len(refused) == 1 and "eps_x" in refused[0]["details"]["reason"]
    df = rec.frame()
    assert df["x_d"].iloc[-1] == pytest.approx(far[0])
    moving = df[(df["t"] > 11.0) & (df["t"] < 14.0)]["x_d"].to_numpy()
    assert np.all(np.diff(moving) <= 0.5 / 1000 + 1e-12)  # the target moves at the go-to speed
    assert abs(df["x"].iloc[-1] - far[0]) < 0.08
    assert not any(e["kind"] == "failsafe" and e["details"]["from"] != "idle" for e in rec.events)


def test_set_down_and_land_from_a_leg_of_the_floor_mission() -> None:
    sc = case("floor")
    rec, sim = _fly(sc, 45.0, {20.0: lambda s: s.setdown()})
    df = rec.frame()
    modes = list(df["mode"])
    runs = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    assert runs == ["ground", "takeoff", "lift", "track", "setdown", "offset", "landing", "ground"]
    assert df[df["t"] > 20.01]["leg"].max() == 0  # the legs ended at the request
    assert sim.station.mission_done
    payload = sim.port.payload_truth()
    assert payload[2] == pytest.approx(-3.2)
    # the mission's set-down point (1.0, 1.5): the request ends the legs, the mission says where
    assert math.hypot(payload[0] - 1.0, payload[1] - 1.5) < 0.1


def test_a_one_step_flight_found_on_the_floor_takes_off_to_its_start_first() -> None:
    """The issue's report: case 1 with the vehicle on the floor went ``idle -> hold (swing 88 deg) -> land``."""
    sc = apply_overrides(case(1), {"scenario.ground_z": -3.2, "scenario.z0": -3.2})
    rec, sim = _fly(sc, 16.0, {})
    modes = list(rec.frame()["mode"])
    runs = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    assert runs == ["ground", "takeoff", "lift", "track"]
    assert not any(e["kind"] == "failsafe" and e["details"]["from"] != "idle" for e in rec.events)
    q = sim.port.truth()[0].q
    assert math.dist(q[:3], sc.target) < 0.3  # on its way to case 1's target, the payload hanging
    assert sim.station.loop_state.phases is not None and sim.station.loop_state.phases.leg == 1


def test_a_flight_ends_with_the_station_s_own_set_down_or_land() -> None:
    settings = LiveSettings()
    sc = case("floor")
    flying = initial_loop_state(AdaptiveController(), sc.gains, sc.target, config=settings.loop_config(sc))
    in_leg = dataclasses.replace(flying, mode="track", phases=PhaseState(phase="track", leg=1))
    assert flight_end(5.0, 6.0, 10.0, in_leg, "land", None) == (False, None, None)
    assert flight_end(10.0, 11.0, 10.0, in_leg, "land", None) == (False, 10.0, "setdown")
    assert flight_end(10.0, 11.0, 10.0, in_leg, "none", None) == (True, None, None)
    assert flight_end(10.0, 11.0, 10.0, in_leg, "hold", None) == (False, None, None)
    plain = dataclasses.replace(in_leg, phases=None)
    assert flight_end(10.0, 11.0, 10.0, plain, "land", None) == (False, 10.0, "land")
    assert flight_end(20.0, 21.0, 10.0, dataclasses.replace(plain, landed=True), "land", 10.0)[0]
    down = dataclasses.replace(
        in_leg, mode="ground", phases=PhaseState(phase="ground", since=30.0, done=True)
    )
    assert not flight_end(29.0, 30.5, 10.0, down, "land", 10.0)[0]
    assert flight_end(29.5, 31.0, 10.0, down, "land", 10.0)[0]  # a second on the ground (loop time)


def test_a_vehicle_on_the_floor_that_cannot_reach_its_target_stays_on_the_floor() -> None:
    sc = apply_overrides(case(1), {"scenario.ground_z": -3.2, "scenario.z0": -3.2, "scenario.z_d": -3.1})
    rec, sim = _fly(dataclasses.replace(sc, gains=dataclasses.replace(sc.gains, eps_z=2.0)), 3.0, {})
    df = rec.frame()
    assert set(df["mode"]) == {"ground"} and (df[["f_x", "f_y", "f_z"]] == 0.0).all().all()
    assert not any(e["kind"] == "failsafe" and e["details"]["from"] != "idle" for e in rec.events)
    assert sim.port.truth()[0].q[2] == pytest.approx(-3.2)
