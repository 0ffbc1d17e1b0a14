"""Fixed-step explicit integrators over flat tuples of floats (no numpy overhead on the hot path)."""

from __future__ import annotations

from collections.abc import Callable

State = tuple[float, ...]
Derivative = Callable[[State], State]


def rk4_step(deriv: Derivative, x: State, dt: float) -> State:
    """One classical fourth-order Runge-Kutta step of ``dx/dt = deriv(x)`` over ``dt`` seconds.

    The input is held constant over the step (a zero-order hold is the caller's business).
    """
    h2 = 0.5 * dt
    k1 = deriv(x)
    k2 = deriv(tuple([a + h2 * b for a, b in zip(x, k1, strict=True)]))
    k3 = deriv(tuple([a + h2 * b for a, b in zip(x, k2, strict=True)]))
    k4 = deriv(tuple([a + dt * b for a, b in zip(x, k3, strict=True)]))
    h6 = dt / 6.0
    return tuple(
        [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
    )


def euler_step(deriv: Derivative, x: State, dt: float) -> State:
    """One explicit Euler step (first order); kept as a reference for the convergence-order test."""
    k1 = deriv(x)
    return tuple([a + dt * b for a, b in zip(x, k1, strict=True)])
