"""The cable that can go slack: taut it is the rigid model, the jerk obeys momentum and restitution, free fall
goes slack at once, and the air pushes a hovering plant downwind."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from core.cable import (
    CablePlant,
    CableState,
    measured_slack,
    mechanical_energy,
    momentum,
    sphere_drag_coefficient,
)
from core.controllers.adaptive import AdaptiveController
from core.controllers.base import Measurement
from core.kernels import slack as ks
from core.kernels.layout import plant_record
from core.kernels.model import accelerations
from core.params import PlantParams
from core.plant import PayloadPlant
from core.scenarios import case
from core.wind import WindSpec, wind_series

P = PlantParams()
NO_DRAG = dataclasses.replace(P, c_x=0.0, c_y=0.0, c_z=0.0, c_gx=0.0, c_gy=0.0, c_p=0.0)
DT = 1e-3


def fly(plant, seconds: float, kick_at: float | None = None):
    """Case 1 under the adaptive law at 1 kHz on ``plant``: the (q, dq) of every tick and the last state."""
    sc = case(1)
    ctrl = AdaptiveController(m_q=sc.plant.m_q, g=sc.plant.g)
    cs = ctrl.initial_state()
    state = plant.initial_state(sc.q0, sc.dq0)
    rows = []
    for i in range(round(seconds / DT)):
        if kick_at is not None and i == round(kick_at / DT):
            state = plant.kick(state, 1.723, 1.730)
        c = plant.coordinates(state)
        rows.append(c.q + c.dq)
        out, cs = ctrl.step(cs, Measurement(c.q, c.dq), sc.target, sc.gains, DT)
        state = plant.advance(state, out.force, DT)
    return np.array(rows), state


def test_loaded_accelerations_without_payload_force_are_the_models() -> None:
    rec = np.array(plant_record(P))
    args = (0.3, -0.2, 0.4, -0.1, 0.2, 0.7, -0.5, 1.0, -2.0, 11.0)
    assert ks.accelerations_loaded(*args, 0.0, 0.0, 0.0, rec) == accelerations(*args, rec)


def test_hanging_at_rest_the_tension_is_the_payloads_weight() -> None:
    plant = CablePlant(P, cable="hybrid")
    s = plant.initial_state((0.0, 0.0, 0.0, 0.0, 0.0), (0.0,) * 5)
    hover = (0.0, 0.0, (P.m_q + P.m_p) * P.g)
    assert plant.tension(s, hover) == pytest.approx(P.m_p * P.g, rel=1e-12)
    # Swinging through the bottom at rate w: weight plus centripetal m_p l w^2 plus the quad's reaction.
    s = plant.initial_state((0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 1.5))
    expected = P.m_p * P.g + P.m_p * P.l * 1.5**2 * P.m_q / (P.m_q + P.m_p)
    tension = plant.tension(s, (0.0, 0.0, (P.m_q + P.m_p) * P.g))
    assert tension == pytest.approx(expected, rel=1e-3)


@pytest.mark.parametrize("cable", ["hybrid", "rigid"])
def test_a_flight_that_stays_taut_equals_the_rigid_model(cable: str) -> None:
    """Case 1 with the case-4 kick: the cable never goes slack, and the trajectory is the paper plant's."""
    reference, _ = fly(PayloadPlant(P), 12.0, kick_at=6.0)
    rows, last = fly(CablePlant(P, cable=cable), 12.0, kick_at=6.0)
    assert not last.slack
    np.testing.assert_allclose(rows, reference, rtol=0.0, atol=1e-9)


def slack_state(rel_pos: tuple[float, float, float], rel_vel: tuple[float, float, float]) -> CableState:
    """Two free masses: quadrotor at (0, 0, 2) m moving at (0.1, 0, 0) m/s, payload at ``rel_pos`` from it."""
    q, vq = (0.0, 0.0, 2.0), (0.1, 0.0, 0.0)
    pp = tuple(a + b for a, b in zip(q, rel_pos, strict=True))
    vp = tuple(a + b for a, b in zip(vq, rel_vel, strict=True))
    return CableState(x=(*q, *vq, *pp, *vp, ks.SLACK))


@pytest.mark.parametrize("e", [0.0, 0.3, 0.7])
def test_the_jerk_conserves_momentum_and_loses_what_restitution_predicts(e: float) -> None:
    l = P.l
    rec = np.array(plant_record(P))
    u = np.array([0.6, 0.0, -0.8])
    v_rel = np.array([0.2, 0.5, -0.9])  # parting: v_rel . u = 0.84 m/s
    v_r = float(v_rel @ u)
    x = np.array(slack_state(tuple(1.002 * l * u), tuple(v_rel)).x)
    plant = CablePlant(dataclasses.replace(P, cable_e=e))
    before = CableState(tuple(x))
    impulse, loss = ks.jerk(x, rec, e, DT)
    after = CableState(tuple(x.tolist()))
    mu = P.m_q * P.m_p / (P.m_q + P.m_p)
    assert impulse == pytest.approx(mu * (1.0 + e) * v_r, rel=1e-12)
    assert loss == pytest.approx(0.5 * mu * (1.0 - e * e) * v_r * v_r, rel=1e-12)
    np.testing.assert_allclose(momentum(plant, after), momentum(plant, before), rtol=0.0, atol=1e-15)
    kinetic_drop = mechanical_energy(plant, before) - mechanical_energy(plant, after)
    assert kinetic_drop == pytest.approx(0.5 * mu * (1.0 - e * e) * v_r * v_r, rel=1e-9)
    pq, vq, pp, vp = plant.bodies(after)
    assert math.dist(pq, pp) == pytest.approx(l, rel=1e-12)
    assert float((np.array(vp) - np.array(vq)) @ u) == pytest.approx(-e * v_r, abs=1e-12)
    assert after.slack == (e > 0.0)


@pytest.mark.parametrize("e", [0.0, 0.3])
def test_a_flight_through_a_jerk_conserves_momentum_and_energy_but_for_the_jerk(e: float) -> None:
    """In free fall without drag the only losses are the jerk's; momentum changes by gravity's impulse only."""
    plant = CablePlant(dataclasses.replace(NO_DRAG, cable_e=e))
    # In the x-z plane: the taut rotor then never meets the model's singularity at gamma_y = 90 deg.
    state = slack_state((0.3, 0.0, -0.7), (0.4, 0.0, -0.6))
    zero = (0.0, 0.0, 0.0)
    p0 = np.array(momentum(plant, state))
    mt = P.m_q + P.m_p
    jerks, t = 0, 0.0
    for _ in range(3000):
        prev = state
        state = plant.advance(state, zero, DT)
        t += DT
        expected_p = p0 - np.array([0.0, 0.0, mt * P.g * t])
        np.testing.assert_allclose(momentum(plant, state), expected_p, rtol=0.0, atol=1e-11)
        drop = mechanical_energy(plant, prev) - mechanical_energy(plant, state)
        rounding = 1e-14 * mt * (P.g * t) ** 2  # kinetic and potential energy grow (opposite) as they fall
        if state.jerks:
            jerks += state.jerks
            _, vq, _, vp = plant.bodies(prev)
            pq, _, pp, _ = plant.bodies(state)
            u = (np.array(pp) - np.array(pq)) / P.l
            v_r = float((np.array(vp) - np.array(vq)) @ u)  # the relative velocity is constant in free fall
            mu = P.m_q * P.m_p / mt
            assert drop == pytest.approx(0.5 * mu * (1 - e * e) * v_r * v_r, rel=1e-6)
            assert state.energy_lost == pytest.approx(drop, rel=1e-6)
        elif not state.slack and not prev.slack:
            assert abs(drop) < 1e-9 + rounding  # taut free fall: a rigid rotor, energy kept by RK4 to ~h^4
        else:
            assert abs(drop) < 1e-12 + rounding
    assert jerks == 1
    assert state.slack == (e > 0.0)  # e = 0.3 rebounds across the cable's sphere; e = 0 stays taut


def test_free_fall_goes_slack_at_once_and_stays_slack() -> None:
    plant = CablePlant(NO_DRAG)
    z0 = 1.0
    state = plant.initial_state((0.0, 0.0, z0, 0.0, 0.0), (0.0,) * 5)
    state = plant.advance(state, (0.0, 0.0, 0.0), DT)
    assert state.slack
    for _ in range(499):
        state = plant.advance(state, (0.0, 0.0, 0.0), DT)
        assert state.slack
    pq, _, pp, _ = plant.bodies(state)
    t = 0.5
    assert pq[2] == pytest.approx(z0 - 0.5 * P.g * t * t, abs=1e-12)
    assert pp[2] == pytest.approx(z0 - P.l - 0.5 * P.g * t * t, abs=1e-12)
    assert plant.tension(state, (0.0, 0.0, 0.0)) == 0.0


def test_cutting_the_thrust_in_a_climb_slackens_the_cable_and_it_snaps_back() -> None:
    """Climbing at 1 m/s, thrust off: the quad's drag slows it more than the payload's slows the payload."""
    plant = CablePlant(P, cable="hybrid")
    state = plant.initial_state((0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0, 0.0))
    rigid = CablePlant(P, cable="rigid")
    assert rigid.tension(state, (0.0, 0.0, 0.0)) < 0.0  # a rigid rod would push
    state = plant.advance(state, (0.0, 0.0, 0.0), DT)
    assert state.slack
    for _ in range(299):
        state = plant.advance(state, (0.0, 0.0, 0.0), DT)
    assert state.slack
    climb = (0.0, 0.0, 2.5 * (P.m_q + P.m_p) * P.g)
    jerked = False
    for _ in range(1000):
        state = plant.advance(state, climb, DT)
        jerked |= state.jerks > 0
        if not state.slack:
            break
    assert jerked and not state.slack
    assert plant.tension(state, climb) > P.m_p * P.g


def test_mean_wind_pushes_a_hovering_plant_downwind() -> None:
    """Hover force, no controller, 2 m/s along x: the pair drifts as ``(m_q + m_p) dv/dt = c_x (w - v)``."""
    series = wind_series(WindSpec(mean=(2.0, 0.0, 0.0)), seed=0, duration=5.0)
    plant = CablePlant(P, cable="hybrid", wind=series)
    state = plant.initial_state((0.0, 0.0, 0.0, 0.0, 0.0), (0.0,) * 5)
    hover = (0.0, 0.0, (P.m_q + P.m_p) * P.g)
    for _ in range(4000):
        state = plant.advance(state, hover, DT)
    c = plant.coordinates(state)
    mt, t = P.m_q + P.m_p, 4.0
    tau = mt / P.c_x
    x_cm = 2.0 * (t - tau * (1.0 - math.exp(-t / tau)))  # the centre of mass's drift (m)
    _, _, pp, _ = plant.bodies(state)
    assert (P.m_q * c.q[0] + P.m_p * pp[0]) / mt == pytest.approx(x_cm, rel=0.02)
    assert c.q[0] > 0.5 and abs(c.q[1]) < 1e-9 and not state.slack
    assert c.q[3] > 0.0  # the payload trails downwind


def test_still_air_wind_series_changes_nothing() -> None:
    still = wind_series(WindSpec(), seed=0, duration=2.0)
    a, _ = fly(CablePlant(P, wind=still), 1.0)
    b, _ = fly(CablePlant(P), 1.0)
    np.testing.assert_array_equal(a, b)


def test_sphere_default_and_live_slack_reading() -> None:
    # 0.0761 kg of water is a 5.26 cm sphere: 1/2 1.225 0.47 pi/4 d^2.
    assert sphere_drag_coefficient(0.0761) == pytest.approx(
        0.5 * 1.225 * 0.47 * math.pi / 4 * 0.05258**2, rel=1e-3
    )
    assert PlantParams().c_p == pytest.approx(sphere_drag_coefficient(0.0761), rel=1e-4)
    assert measured_slack(0.94 * P.l, P.l) and not measured_slack(0.96 * P.l, P.l)


def test_the_live_estimator_reads_a_short_quad_payload_distance_as_slack() -> None:
    from core.estimation import EstimatorState, MocapSample, estimator_update

    def sample(k: int, distance: float, payload: bool = True) -> MocapSample:
        quad = (0.1 * k / 100, 0.0, 1.5)
        if not payload:
            return MocapSample(t=k / 100, seq=k, quad_p=quad, quad_valid=True)
        pay = (quad[0] + 0.3 * distance, 0.0, quad[2] - math.sqrt(1 - 0.09) * distance)
        return MocapSample(t=k / 100, seq=k, quad_p=quad, quad_valid=True, payload_p=pay, payload_valid=True)

    est = EstimatorState()
    for k, (distance, slack) in enumerate(
        ((1.0, False), (0.96, False), (0.94, True), (0.5, True), (1.0, False))
    ):
        est = estimator_update(est, sample(k, distance * P.l), P.l)
        assert est.slack is slack, distance
    est = estimator_update(est, sample(9, 0.9 * P.l), P.l)
    assert est.slack
    assert not estimator_update(est, sample(10, 0.0, payload=False), P.l).slack  # no payload, no reading
