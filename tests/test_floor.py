"""The floor of the simulated plant (core.kernels.slack): resting, touchdown, friction and lift-off."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.sim.headless import fly_sim
from core.cable import CablePlant, CableState, cable_plant, floor_start, is_richer, on_floor, payload_point
from core.engine import FlightSpec, run_flight
from core.kernels import slack as ks
from core.kernels.floor import FLOOR_FRICTION
from core.params import ParameterError, PlantParams
from core.plant_attitude_cable import AttitudeCablePlant
from core.plants import simulated_plant
from core.scenario_record import scenario_from_record, scenario_record
from core.scenarios import apply_overrides, case, validate

P = PlantParams(c_p=0.0)  # no payload drag: friction and gravity alone on the payload
GROUND = -2.0
H = 1e-3
REST = (0.0, 0.0, 0.0, 0.0, 0.0)


def _free(quad: tuple[float, ...], payload: tuple[float, ...]) -> CableState:
    """The slack layout: quadrotor position and velocity, payload position and velocity."""
    return CableState(x=(*quad, *payload, ks.SLACK))


def _run(plant: CablePlant, s: CableState, force: tuple[float, float, float], seconds: float) -> CableState:
    for _ in range(round(seconds / H)):
        s = plant.advance(s, force, H)
    return s


def test_a_payload_lying_under_a_slack_cable_stays_put_with_the_quadrotor_hovering_or_standing() -> None:
    plant = CablePlant(P, cable="hybrid", ground_z=GROUND)
    s0 = plant.initial_state((0.3, -0.2, GROUND + 0.5, 0.0, 0.0), REST)
    assert s0.slack and on_floor(plant, s0) == (False, True)
    pp, vp, d = payload_point(plant, s0)
    assert pp == pytest.approx((0.3 + 0.7 * P.l, -0.2, GROUND)) and vp == (0.0, 0.0, 0.0)
    assert d == pytest.approx(math.hypot(0.7 * P.l, 0.5)) and d < P.l
    hover = _run(plant, s0, (0.0, 0.0, P.m_q * P.g), 2.0)
    assert hover.x == s0.x  # exactly: the floor holds the payload, nothing moves the quadrotor
    # The quadrotor standing on the floor with thrust below its weight, pushed sideways: nothing moves.
    s1 = plant.initial_state((0.0, 0.0, GROUND, 0.0, 0.0), REST)
    assert on_floor(plant, s1) == (True, True)
    stand = _run(plant, s1, (0.8, -0.5, 0.9 * P.m_q * P.g), 1.0)
    assert stand.x == s1.x
    # Thrust above its weight lifts it at (f_z - m_q g) / m_q (the cable slack, no drag at rest).
    up = _run(plant, s1, (0.0, 0.0, 1.1 * P.m_q * P.g), 0.1)
    assert up.x[2] - GROUND == pytest.approx(0.5 * 0.1 * P.g * 0.1**2, rel=0.05)
    assert up.x[6:9] == s1.x[6:9]


def test_the_payload_leaves_the_floor_when_the_pull_exceeds_its_weight() -> None:
    # The quadrotor on a just-taut vertical cable over the payload, its thrust growing at 0.2 N/s. Held at
    # full length the quadrotor cannot climb, so the cable holds f_z - m_q g; the payload stays on the floor
    # while that is below m_p g and leaves it the first step it is not: the thrust then lies within the ramp's
    # growth over a step or two of (m_q + m_p) g.
    plant = CablePlant(P, cable="hybrid", ground_z=GROUND)
    s = _free((0.0, 0.0, GROUND + P.l, 0.0, 0.0, 0.0), (0.0, 0.0, GROUND, 0.0, 0.0, 0.0))
    rate, weight = 0.2, (P.m_q + P.m_p) * P.g
    lift = None
    impulse = 0.0
    for i in range(6000):
        f = P.m_q * P.g + rate * i * H
        s = plant.advance(s, (0.0, 0.0, f), H)
        pp, _, d = payload_point(plant, s)
        if lift is None and pp[2] > GROUND:
            lift = f
        if lift is None:
            assert pp[2] == GROUND and d == pytest.approx(P.l, abs=1e-12)
            assert s.x[2] == pytest.approx(GROUND + P.l, abs=1e-12)  # held by the cable
            impulse = s.impulse
    assert lift is not None
    assert abs(lift - weight) <= 2 * rate * H
    assert impulse / H == pytest.approx(P.m_p * P.g - rate * H, abs=2 * rate * H)  # the tension f - m_q g
    # Then it hangs and climbs with the quadrotor on the taut cable.
    assert not s.slack and s.x[2] > GROUND + P.l + 0.1
    assert payload_point(plant, s)[2] == pytest.approx(P.l)


def test_a_touchdown_takes_the_vertical_kinetic_energy_and_keeps_the_horizontal_momentum() -> None:
    plant = CablePlant(P, cable="hybrid", ground_z=GROUND)
    vx = 1.2
    s = _free((0.0, 0.0, GROUND + 1.0, 0.0, 0.0, 0.0), (-0.2, 0.0, GROUND + 0.2, vx, 0.0, -0.8))
    hover = (0.0, 0.0, P.m_q * P.g)
    before = s
    while not on_floor(plant, s)[1]:
        before, s = s, plant.advance(s, hover, H)
    assert s.slack and s.jerks == 0
    vz_impact = before.x[11] - P.g * H  # free fall over the step
    _, vp, _ = payload_point(plant, s)
    assert vp[2] == 0.0 and vp[1] == 0.0
    # Horizontal momentum kept through the impact but for one step of friction at the weight's normal force.
    assert vp[0] == pytest.approx(vx - 0.5 * P.g * H, rel=1e-12)
    kinetic_before = 0.5 * P.m_p * (vx * vx + vz_impact * vz_impact)
    kinetic_after = 0.5 * P.m_p * vp[0] ** 2
    lost_vertical = 0.5 * P.m_p * vz_impact**2
    assert kinetic_before - kinetic_after == pytest.approx(
        lost_vertical + P.m_p * vx * 0.5 * P.g * H, rel=1e-3
    )
    # Then Coulomb friction decelerates it at mu g to a stop after v^2 / (2 mu g), and it stays there.
    x_touch = s.x[6]
    a = _run(plant, s, hover, 0.1)
    b = _run(plant, a, hover, 0.1)
    decel = (a.x[9] - b.x[9]) / 0.1
    assert decel == pytest.approx(FLOOR_FRICTION * P.g, rel=1e-9)
    c = _run(plant, b, hover, 0.3)
    assert c.x[9:12] == (0.0, 0.0, 0.0)
    v0 = vp[0]
    assert c.x[6] - x_touch == pytest.approx(v0 * v0 / (2 * FLOOR_FRICTION * P.g), abs=v0 * H)
    assert _run(plant, c, hover, 0.2).x[6:12] == c.x[6:12]
    # The quadrotor, hovering over it on a slack cable, never felt any of it.
    assert c.x[0:6] == s.x[0:6]


def test_a_taut_pendulum_swinging_into_the_floor_switches_to_the_free_masses_on_the_floor() -> None:
    plant = CablePlant(P, cable="hybrid", ground_z=GROUND)
    # Hanging 2 cm above the floor, the quadrotor descending at 0.5 m/s on a taut cable.
    s = plant.initial_state((0.0, 0.0, GROUND + P.l + 0.02, 0.0, 0.0), (0.0, 0.0, -0.5, 0.0, 0.0))
    assert not s.slack
    p_before = None
    while not on_floor(plant, s)[1]:
        p_before = payload_point(plant, s)
        s = plant.advance(s, (0.0, 0.0, (P.m_q + P.m_p) * P.g), H)
    assert p_before is not None and s.slack
    pp, vp, d = payload_point(plant, s)
    assert pp[2] == GROUND and vp == (0.0, 0.0, 0.0) and d < P.l
    # The quadrotor goes on down at its speed: the cable no longer holds the payload's weight.
    assert s.x[5] == pytest.approx(-0.5, abs=0.02)


def test_the_attitude_lag_plant_rests_on_the_floor_and_lifts_the_payload_off_it() -> None:
    plant = AttitudeCablePlant(P, cable="hybrid", ground_z=GROUND, tau=0.05)
    s = plant.initial_state((0.0, 0.0, GROUND, 0.0, 0.0), REST)
    assert on_floor(plant, s) == (True, True)
    rest = s
    for _ in range(500):
        rest = plant.advance(rest, (0.3, 0.0, 0.9 * P.m_q * P.g), H)
    assert rest.x[:12] == s.x[:12]
    # Climb: the payload leaves the floor when the cable comes taut, and hangs from it.
    weight = (P.m_q + P.m_p) * P.g
    lifted = False
    for _ in range(3000):
        rest = plant.advance(rest, (0.0, 0.0, 1.05 * weight), H)
        pp, _, d = payload_point(plant, rest)
        if not lifted and pp[2] > GROUND:
            lifted = True
            assert d == pytest.approx(P.l, abs=1e-9) and rest.jerks == 1
    assert lifted and not rest.slack and payload_point(plant, rest)[0][2] > GROUND + 0.1


def test_without_a_floor_nothing_changes() -> None:
    assert floor_start(P, (0.0, 0.0, -1.6, 0.1, 0.2), REST) == (
        0.0, 0.0, -1.6, 0.1, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, ks.TAUT,
    )  # fmt: skip
    assert not is_richer(case(1)) and type(simulated_plant(case(1))).__name__ == "PayloadPlant"
    # A floor far below, never touched, flies the same slack-cable flight (another code path: to rounding).
    sc = dataclasses.replace(case("slack"), duration=3.0)
    low = dataclasses.replace(sc, ground_z=-1e3)
    a, b = run_flight(FlightSpec(sc, "adaptive")), run_flight(FlightSpec(low, "adaptive"))
    assert a.slack.any()
    np.testing.assert_allclose(b.q, a.q, rtol=0.0, atol=1e-9)
    with pytest.raises(ParameterError, match="hybrid"):
        CablePlant(P, cable="rigid", ground_z=GROUND)


@pytest.mark.parametrize("model", ["point", "attitude"])
def test_the_engine_flies_a_floor_as_the_step_by_step_simulator_does(model: str) -> None:
    # Case 1 over a floor 0.8 m below the quadrotor: the payload starts lying on it where the cable reaches.
    sc = apply_overrides(
        case(1),
        {"scenario.ground_z": "-2.4", "scenario.duration": 3, "scenario.plant_model": model},
    )
    assert is_richer(sc) and sc.cable == "rigid"
    plant = simulated_plant(sc)
    assert isinstance(plant, CablePlant) and plant.cable == "hybrid" and plant.ground_z == -2.4
    s0 = plant.initial_state(sc.q0, sc.dq0)
    assert s0.slack and payload_point(plant, s0)[2] == pytest.approx(sc.plant.l)
    a = run_flight(FlightSpec(sc, "adaptive"))
    frame = fly_sim(sc, "adaptive").recorder.frame()
    q = frame[["x", "y", "z", "gamma_x", "gamma_y"]].to_numpy()
    np.testing.assert_allclose(q, a.q, rtol=0.0, atol=1e-9)
    assert a.slack[0]


def test_the_floor_keys_parse_validate_and_are_recorded() -> None:
    sc = apply_overrides(case(1), {"scenario.ground_z": "-2.2", "scenario.payload_start": "0.1, 1.5"})
    assert sc.ground_z == -2.2 and sc.payload_start == (0.1, 1.5)
    validate(sc)
    assert scenario_from_record(scenario_record(sc)) == sc
    assert cable_plant(sc).payload_start == (0.1, 1.5)
    with pytest.raises(ParameterError, match="ground_z must be a number"):
        apply_overrides(case(1), {"scenario.ground_z": "low"})
    with pytest.raises(ParameterError, match="finite"):
        apply_overrides(case(1), {"scenario.ground_z": "inf"})
    for bad in ("1", "1,2,3", "a,b", "nan,0"):
        with pytest.raises(ParameterError, match="payload_start"):
            apply_overrides(case(1), {"scenario.payload_start": bad})
    with pytest.raises(ParameterError, match="below the floor"):
        validate(dataclasses.replace(sc, ground_z=-1.0))
    with pytest.raises(ParameterError, match="needs a floor"):
        validate(dataclasses.replace(sc, ground_z=None))
    with pytest.raises(ParameterError, match="beyond the cable"):
        validate(dataclasses.replace(sc, payload_start=(2.0, 1.5)))
