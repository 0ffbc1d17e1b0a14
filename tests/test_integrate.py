"""The plant's fixed-step RK4 (the compiled kernel behind ``PayloadPlant``): its convergence order, its
agreement with scipy's adaptive solver and with a textbook RK4 written out here as the reference."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from core.model import accelerations
from core.params import PlantParams
from core.plant import PayloadPlant

P = PlantParams()
FORCE = (0.8, -0.5, 11.5)
Q0 = (0.0, 0.0, 0.0, 0.5, -0.3)
DQ0 = (0.2, 0.0, -0.1, 0.0, 0.8)


State = tuple[float, ...]
Derivative = Callable[[State], State]


def deriv(x: State) -> State:
    return x[5:] + accelerations(x[:5], x[5:], FORCE, P)


def rk4_step(f: Derivative, x: State, dt: float) -> State:
    """The textbook classical RK4 step (the reference the plant's unrolled kernel must reproduce)."""
    k1 = f(x)
    k2 = f(tuple(a + 0.5 * dt * b for a, b in zip(x, k1, strict=True)))
    k3 = f(tuple(a + 0.5 * dt * b for a, b in zip(x, k2, strict=True)))
    k4 = f(tuple(a + dt * b for a, b in zip(x, k3, strict=True)))
    return tuple(
        a + dt / 6.0 * (b1 + 2.0 * (b2 + b3) + b4)
        for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
    )


def euler_step(f: Derivative, x: State, dt: float) -> State:
    """Explicit Euler (first order), so that the order test is seen to discriminate."""
    return tuple(a + dt * b for a, b in zip(x, f(x), strict=True))


def integrate(step: Callable[[Derivative, State, float], State], dt: float, seconds: float) -> np.ndarray:
    x = Q0 + DQ0
    for _ in range(round(seconds / dt)):
        x = step(deriv, x, dt)
    return np.array(x)


def plant_after(physics_dt: float, seconds: float) -> np.ndarray:
    plant = PayloadPlant(params=P, physics_dt=physics_dt)
    s = plant.advance(plant.initial_state(Q0, DQ0), FORCE, seconds)
    return np.array(s.q + s.dq)


def reference(seconds: float) -> np.ndarray:
    sol = solve_ivp(
        lambda _t, x: np.array(deriv(tuple(x))),
        (0, seconds),
        Q0 + DQ0,
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
    )
    return sol.y[:, -1]


def test_plant_rk4_error_falls_sixteenfold_when_dt_halves() -> None:
    ref = reference(2.0)
    e1 = np.max(np.abs(plant_after(0.02, 2.0) - ref))
    e2 = np.max(np.abs(plant_after(0.01, 2.0) - ref))
    assert 13.0 < e1 / e2 < 19.0


def test_textbook_rk4_has_the_same_order() -> None:
    ref = reference(2.0)
    e1 = np.max(np.abs(integrate(rk4_step, 0.02, 2.0) - ref))
    e2 = np.max(np.abs(integrate(rk4_step, 0.01, 2.0) - ref))
    assert 13.0 < e1 / e2 < 19.0
    assert np.allclose(integrate(rk4_step, 0.02, 2.0), plant_after(0.02, 2.0), rtol=0.0, atol=1e-12)


def test_euler_is_first_order_so_the_order_test_discriminates() -> None:
    ref = reference(2.0)
    e1 = np.max(np.abs(integrate(euler_step, 0.002, 2.0) - ref))
    e2 = np.max(np.abs(integrate(euler_step, 0.001, 2.0) - ref))
    assert 1.7 < e1 / e2 < 2.3


def test_plant_at_1khz_agrees_with_solve_ivp() -> None:
    plant = PayloadPlant(params=P, physics_dt=1e-3)
    s = plant.advance(plant.initial_state(Q0, DQ0), FORCE, 5.0)
    assert np.max(np.abs(np.array(s.q + s.dq) - reference(5.0))) < 1e-9


@pytest.mark.parametrize("duration", [1e-3, 2.5e-3, 0.01])
def test_plant_splits_an_interval_into_equal_substeps(duration: float) -> None:
    plant = PayloadPlant(params=P, physics_dt=1e-3)
    once = plant.advance(plant.initial_state(Q0, DQ0), FORCE, duration)
    x = Q0 + DQ0
    n = int(np.ceil(duration / 1e-3 - 1e-9))
    for _ in range(n):
        x = rk4_step(deriv, x, duration / n)
    assert np.allclose(once.q + once.dq, x, atol=1e-15)
