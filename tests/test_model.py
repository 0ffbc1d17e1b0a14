"""Physics invariants of the corrected 5-DOF model (docs/paper-notes.md section 1), checked independently."""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.model import (
    accelerations,
    accelerations_by_solve,
    coriolis_matrix,
    drag_vector,
    energy,
    gravity_vector,
    mass_matrix,
    payload_position,
)
from core.params import PlantParams
from core.plant import PayloadPlant

P = PlantParams()
NO_DRAG = PlantParams(c_x=0.0, c_y=0.0, c_z=0.0, c_gx=0.0, c_gy=0.0)


def random_states(n: int, seed: int = 1, max_angle: float = 1.4) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-max_angle, max_angle, 2)])
        dq = rng.uniform(-3, 3, 5)
        out.append((q, dq))
    return out


def printed_coriolis(q: np.ndarray, dq: np.ndarray, p: PlantParams) -> np.ndarray:
    """Eq (3) exactly as printed in the paper (wrong in c_34 and c_35)."""
    sx, cx, sy, cy = math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
    gxd, gyd = dq[3], dq[4]
    ml, ml2 = p.m_p * p.l, p.m_p * p.l**2
    c = np.zeros((5, 5))
    c[0, 3] = -ml * gxd * sx * cy - ml * gyd * cx * sy
    c[0, 4] = -ml * gxd * cx * sy - ml * gyd * sx * cy
    c[1, 4] = -ml * gyd * sy
    c[2, 3] = ml * gxd * cx * cy + ml * gyd * sx * sy
    c[2, 4] = ml * gxd * sx * sy + ml * gyd * cx * cy
    c[3, 3] = -ml2 * gyd * cy * sy
    c[3, 4] = -ml2 * gxd * cy * sy
    c[4, 3] = ml2 * gxd * cy * sy
    return c


def numeric_mdot(q: np.ndarray, dq: np.ndarray, p: PlantParams, h: float = 1e-6) -> np.ndarray:
    return (mass_matrix(q + h * dq, p) - mass_matrix(q - h * dq, p)) / (2 * h)


@pytest.mark.parametrize(("q", "dq"), random_states(20))
def test_mass_matrix_symmetric_positive_definite(q: np.ndarray, dq: np.ndarray) -> None:
    m = mass_matrix(q, P)
    assert np.allclose(m, m.T, atol=0)
    assert np.linalg.eigvalsh(m).min() > 0


def test_mass_matrix_singular_at_ninety_degrees_of_gamma_y() -> None:
    m = mass_matrix((0, 0, 0, 0.3, math.pi / 2), P)
    assert np.linalg.eigvalsh(m).min() < 1e-12


@pytest.mark.parametrize(("q", "dq"), random_states(20, seed=2))
def test_property_2_mdot_equals_c_plus_c_transpose(q: np.ndarray, dq: np.ndarray) -> None:
    c = coriolis_matrix(q, dq, P)
    assert np.allclose(numeric_mdot(q, dq, P), c + c.T, atol=1e-8)


def test_printed_coriolis_of_eq3_violates_property_2() -> None:
    q, dq = np.array([0, 0, 0, 0.5, 0.4]), np.array([0, 0, 0, 1.0, -0.8])
    c = printed_coriolis(q, dq, P)
    assert np.max(np.abs(numeric_mdot(q, dq, P) - c - c.T)) > 1e-2


@pytest.mark.parametrize(("q", "dq"), random_states(10, seed=3))
def test_coriolis_vector_matches_lagrangian(q: np.ndarray, dq: np.ndarray) -> None:
    # C dq = Mdot dq - 1/2 d/dq (dq^T M dq), the velocity terms of Lagrange's equations.
    h = 1e-6
    grad = np.zeros(5)
    for i in range(5):
        e = np.zeros(5)
        e[i] = h
        grad[i] = (dq @ mass_matrix(q + e, P) @ dq - dq @ mass_matrix(q - e, P) @ dq) / (2 * h)
    expected = numeric_mdot(q, dq, P) @ dq - 0.5 * grad
    assert np.allclose(coriolis_matrix(q, dq, P) @ dq, expected, atol=1e-7)


@pytest.mark.parametrize(("q", "dq"), random_states(10, seed=4))
def test_kinetic_energy_from_payload_kinematics(q: np.ndarray, dq: np.ndarray) -> None:
    h = 1e-6
    v_payload = (payload_position(q + h * dq, P) - payload_position(q - h * dq, P)) / (2 * h)
    kinetic = 0.5 * P.m_q * dq[:3] @ dq[:3] + 0.5 * P.m_p * v_payload @ v_payload
    assert kinetic == pytest.approx(0.5 * dq @ mass_matrix(q, P) @ dq, rel=1e-8)


def test_payload_hangs_below_quad_at_rest() -> None:
    assert np.allclose(payload_position((1, 2, 3, 0, 0), P), [1, 2, 3 - P.l])
    # gamma_x moves the payload along x, gamma_y along y.
    assert payload_position((0, 0, 0, 0.2, 0), P)[0] > 0
    assert payload_position((0, 0, 0, 0, 0.2), P)[1] > 0


def test_gravity_vector_is_gradient_of_potential() -> None:
    def potential(q: np.ndarray) -> float:
        return P.m_q * P.g * q[2] + P.m_p * P.g * payload_position(q, P)[2]

    q = np.array([0.1, -0.2, 1.0, 0.3, -0.5])
    h = 1e-6
    grad = [(potential(q + h * e) - potential(q - h * e)) / (2 * h) for e in np.eye(5)]
    assert np.allclose(gravity_vector(q, P), grad, atol=1e-7)


@pytest.mark.parametrize(("q", "dq"), random_states(20, seed=5))
def test_closed_form_accelerations_equal_linear_solve(q: np.ndarray, dq: np.ndarray) -> None:
    f = np.array([0.7, -1.1, 11.0])
    assert np.allclose(accelerations(q, dq, f, P), accelerations_by_solve(q, dq, f, P), atol=1e-10)


def _simulate(p: PlantParams, q0: tuple, dq0: tuple, seconds: float, dt: float = 1e-3):
    plant = PayloadPlant(params=p, physics_dt=dt)
    s = plant.initial_state(q0, dq0)
    hover = (0.0, 0.0, (p.m_q + p.m_p) * p.g)
    states = [s]
    for _ in range(round(seconds / dt)):
        s = plant.advance(s, hover, dt)
        states.append(s)
    return states


def test_energy_of_eq13_conserved_without_drag_under_hover_force() -> None:
    states = _simulate(NO_DRAG, (0, 0, 0, 0.6, -0.4), (0.3, -0.2, 0.1, 0.5, 1.0), 10.0)
    e = np.array([energy(s.q, s.dq, NO_DRAG) for s in states])
    assert np.max(np.abs(e - e[0])) / e[0] < 1e-6


def test_energy_falls_monotonically_with_drag() -> None:
    states = _simulate(P, (0, 0, 0, 0.6, -0.4), (0.3, -0.2, 0.1, 0.5, 1.0), 10.0)
    e = np.array([energy(s.q, s.dq, P) for s in states])
    assert np.all(np.diff(e) <= 1e-12)
    # Power balance: dE/dt = dq . f_d at every sample (the drag is the only non-conservative force here).
    s = states[5000]
    de_dt = (energy(states[5001].q, states[5001].dq, P) - energy(states[4999].q, states[4999].dq, P)) / 2e-3
    assert de_dt == pytest.approx(float(np.dot(s.dq, drag_vector(s.dq, P))), rel=1e-4)


@pytest.mark.parametrize("axis", [3, 4])
def test_small_angle_swing_frequency_is_pendulum_on_free_mass(axis: int) -> None:
    q0 = [0.0] * 5
    q0[axis] = 0.005
    states = _simulate(NO_DRAG, tuple(q0), (0,) * 5, 12.0)
    angle = np.array([s.q[axis] for s in states])
    t = np.arange(angle.size) * 1e-3
    # Rising zero crossings, interpolated linearly.
    idx = np.flatnonzero((angle[:-1] < 0) & (angle[1:] >= 0))
    crossings = t[idx] - angle[idx] * 1e-3 / (angle[idx + 1] - angle[idx])
    period = float(np.mean(np.diff(crossings)))
    omega_expected = math.sqrt((NO_DRAG.m_q + NO_DRAG.m_p) * NO_DRAG.g / (NO_DRAG.m_q * NO_DRAG.l))
    assert 2 * math.pi / period == pytest.approx(omega_expected, rel=2e-4)


def test_angle_shift_of_the_rk4_stages_matches_the_maths_library() -> None:
    """The RK4 stages take the sines and cosines of ``angle + step`` by angle addition from the start's
    (``core.kernels.model.shifted``): within a few ulps of ``math.sin``/``math.cos`` for steps up to the
    series' limit, and exactly the library's beyond it."""
    from core.kernels.model import SHIFT_SERIES_MAX, shifted

    rng = np.random.default_rng(7)
    worst = 0.0
    angles = rng.uniform(-1.5, 1.5, 2000)
    steps = rng.uniform(-SHIFT_SERIES_MAX, SHIFT_SERIES_MAX, 2000)
    for a, d in zip(angles, steps, strict=True):
        s, c = shifted(math.sin(a), math.cos(a), float(a), float(d))
        worst = max(worst, abs(s - math.sin(a + d)), abs(c - math.cos(a + d)))
    assert worst < 1e-15, worst
    a, d = 0.3, 2.0 * SHIFT_SERIES_MAX
    assert shifted(math.sin(a), math.cos(a), a, d) == (math.sin(a + d), math.cos(a + d))
