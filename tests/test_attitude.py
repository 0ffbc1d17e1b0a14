"""Force -> attitude and thrust, thrust models, hover-throttle estimation and the world/NED conversions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core.attitude import (
    IDENTITY,
    AttitudeError,
    AttitudeLimits,
    HoverEstimator,
    ThrustModel,
    attitude_from_force,
    estimate_hover_throttle,
    euler_from_quat,
    force_from_attitude,
    force_to_attitude_thrust,
    level_attitude,
    limit_force,
    matrix_from_quat,
    quat_angle_between,
    quat_conjugate,
    quat_from_euler,
    quat_from_matrix,
    quat_multiply,
    quat_ned_to_world,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_world_to_ned,
    thrust_axis,
    tilt_angle,
    vector_flu_to_frd,
    vector_frd_to_flu,
    vector_ned_to_world,
    vector_world_to_ned,
    yaw_ned_to_world,
    yaw_world_to_ned,
)
from core.params import ParameterError

finite = st.floats(-1.0, 1.0, allow_nan=False)
quats = (
    st.tuples(finite, finite, finite, finite)
    .filter(lambda q: sum(c * c for c in q) > 0.01)
    .map(quat_normalize)
)
vecs = st.tuples(*(st.floats(-10.0, 10.0, allow_nan=False),) * 3)


def close(a, b, tol=1e-9) -> bool:
    return all(abs(x - y) <= tol for x, y in zip(a, b, strict=True))


def same_rotation(a, b, tol=1e-9) -> bool:
    return close(a, b, tol) or close(a, tuple(-c for c in b), tol)


# ------------------------------------------------------------------------------------------- quaternions


@settings(deadline=None)  # the first example loads the compiled kernels
@given(quats, vecs)
def test_rotation_matches_matrix_and_inverse(q, v) -> None:
    r = np.array(matrix_from_quat(q))
    assert close(quat_rotate(q, v), tuple(r @ np.array(v)), 1e-9)
    assert close(quat_rotate(quat_conjugate(q), quat_rotate(q, v)), v, 1e-9)
    assert np.allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


@settings(deadline=None)  # the first example loads the compiled kernels
@given(quats)
def test_matrix_round_trip(q) -> None:
    assert same_rotation(quat_from_matrix(matrix_from_quat(q)), q, 1e-9)


@settings(deadline=None)  # the first example loads the compiled kernels
@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_euler_round_trip(roll, pitch, yaw) -> None:
    assert close(euler_from_quat(quat_from_euler(roll, pitch, yaw)), (roll, pitch, yaw), 1e-9)


@settings(deadline=None)  # the first example loads the compiled kernels
@given(quats, quats)
def test_product_is_composition(a, b) -> None:
    v = (0.3, -1.2, 2.0)
    assert close(quat_rotate(quat_multiply(a, b), v), quat_rotate(a, quat_rotate(b, v)), 1e-9)


def test_slerp_end_points_and_midpoint() -> None:
    a, b = IDENTITY, quat_from_euler(0.0, 0.0, 1.0)
    assert same_rotation(quat_slerp(a, b, 0.0), a)
    assert same_rotation(quat_slerp(a, b, 1.0), b)
    assert euler_from_quat(quat_slerp(a, b, 0.5))[2] == pytest.approx(0.5)


# ------------------------------------------------------------------------------------------------ frames


@settings(deadline=None)  # the first example loads the compiled kernels
@given(vecs)
def test_vector_frame_conversions_both_ways(v) -> None:
    assert close(vector_ned_to_world(vector_world_to_ned(v)), v)
    assert close(vector_world_to_ned(vector_ned_to_world(v)), v)
    assert close(vector_frd_to_flu(vector_flu_to_frd(v)), v)


def test_vector_frames_concrete() -> None:
    assert vector_world_to_ned((0.0, 0.0, 2.0)) == (0.0, -0.0, -2.0)  # up is minus down
    assert vector_world_to_ned((1.0, 0.0, 0.0)) == (1.0, -0.0, -0.0)  # world x is north
    assert vector_world_to_ned((0.0, 1.0, 0.0)) == (0.0, -1.0, -0.0)  # world y is west
    assert vector_flu_to_frd((0.0, 1.0, 0.0)) == (0.0, -1.0, -0.0)  # left is minus right


@settings(deadline=None)  # the first example loads the compiled kernels
@given(quats, vecs)
def test_quaternion_conversion_both_ways(q, v_body) -> None:
    q_ned = quat_world_to_ned(q)
    assert close(quat_ned_to_world(q_ned), q)
    assert close(quat_world_to_ned(quat_ned_to_world(q)), q)
    # The same physical rotation: rotate in FLU/world then convert == convert then rotate in FRD/NED.
    lhs = vector_world_to_ned(quat_rotate(q, v_body))
    rhs = quat_rotate(q_ned, vector_flu_to_frd(v_body))
    assert close(lhs, rhs, 1e-9)


def test_attitude_conventions_concrete() -> None:
    # Right wing down: positive roll in FLU/world and in FRD/NED.
    roll, pitch, yaw = euler_from_quat(quat_world_to_ned(quat_from_euler(0.2, 0.0, 0.0)))
    assert (roll, pitch, yaw) == pytest.approx((0.2, 0.0, 0.0))
    # Positive pitch about FLU y (left) is nose down; in FRD the same attitude has negative pitch.
    q = quat_from_euler(0.0, 0.3, 0.0)
    assert quat_rotate(q, (1.0, 0.0, 0.0))[2] < 0.0
    assert euler_from_quat(quat_world_to_ned(q)) == pytest.approx((0.0, -0.3, 0.0))
    # Yaw toward world +y (west) is a negative heading.
    assert euler_from_quat(quat_world_to_ned(level_attitude(0.5)))[2] == pytest.approx(-0.5)
    assert yaw_world_to_ned(0.5) == -0.5 and yaw_ned_to_world(-0.5) == 0.5


# ------------------------------------------------------------------------------------ force -> attitude


@settings(max_examples=300, deadline=None)  # no deadline: the first example loads the compiled kernels
# |f_h| <= 3.5 sqrt(2) = 4.95 N over f_z >= 8 N tilts at most 31.7 deg, inside the 35 deg limit.
@given(st.floats(-3.5, 3.5), st.floats(-3.5, 3.5), st.floats(8.0, 15.0), st.floats(-math.pi, math.pi))
def test_unsaturated_force_is_realised_exactly(fx, fy, fz, yaw) -> None:
    sp = attitude_from_force((fx, fy, fz), yaw, AttitudeLimits())
    assert sp.valid and not sp.saturated
    n = math.sqrt(fx * fx + fy * fy + fz * fz)
    assert sp.thrust == pytest.approx(n)
    assert close(thrust_axis(sp.q), (fx / n, fy / n, fz / n), 1e-9)
    assert close(force_from_attitude(sp.q, sp.thrust), (fx, fy, fz), 1e-9)
    assert euler_from_quat(sp.q)[2] == pytest.approx(yaw, abs=1e-9)
    assert tilt_angle(sp.q) == pytest.approx(sp.tilt, abs=1e-7)


def test_hover_force_is_level_at_the_weight() -> None:
    w = (1.0082 + 0.0761) * 9.81
    sp = attitude_from_force((0.0, 0.0, w), 0.0)
    assert same_rotation(sp.q, IDENTITY) and sp.thrust == pytest.approx(w) and not sp.saturated


def test_tilt_limit_keeps_the_vertical_component() -> None:
    lim = AttitudeLimits(tilt_max=math.radians(35.0), thrust_max=100.0)
    sp = attitude_from_force((30.0, -40.0, 10.0), 0.0, lim)
    assert sp.saturated
    assert sp.force[2] == pytest.approx(10.0)
    assert math.degrees(tilt_angle(sp.q)) == pytest.approx(35.0)
    assert sp.thrust == pytest.approx(10.0 / math.cos(math.radians(35.0)))
    # the horizontal direction is kept
    assert math.atan2(sp.force[1], sp.force[0]) == pytest.approx(math.atan2(-40.0, 30.0))


def test_thrust_limit_gives_the_vertical_component_priority() -> None:
    lim = AttitudeLimits(thrust_max=21.0)
    f, changed = limit_force((20.0, 0.0, 20.0), lim)
    assert changed and f[2] == pytest.approx(20.0)
    assert math.hypot(f[0], f[2]) == pytest.approx(21.0)
    f, _ = limit_force((5.0, 5.0, 50.0), lim)
    assert f == pytest.approx((0.0, 0.0, 21.0))


def test_downward_force_gives_minimum_thrust_level() -> None:
    # f_z is raised to the minimum thrust first; the horizontal part then gets what the tilt limit allows.
    sp = attitude_from_force((3.0, 1.0, -5.0), 0.4, AttitudeLimits(thrust_min=1.0))
    assert sp.saturated and sp.force[2] == pytest.approx(1.0)
    assert math.degrees(tilt_angle(sp.q)) == pytest.approx(35.0)
    sp = attitude_from_force((0.0, 0.0, -5.0), 0.4, AttitudeLimits(thrust_min=1.0))
    assert sp.thrust == pytest.approx(1.0) and tilt_angle(sp.q) == pytest.approx(0.0, abs=1e-7)
    sp0 = attitude_from_force((3.0, 1.0, -5.0), 0.4, AttitudeLimits())
    assert sp0.thrust == 0.0 and all(math.isfinite(c) for c in sp0.q)


@pytest.mark.parametrize("bad", [(math.nan, 0.0, 10.0), (0.0, math.inf, 10.0), (0.0, 0.0)])
def test_non_finite_force_is_flagged_not_propagated(bad) -> None:
    sp = attitude_from_force(bad, math.nan)
    assert not sp.valid
    assert all(math.isfinite(c) for c in (*sp.q, sp.thrust, *sp.force))


def test_limits_are_validated() -> None:
    with pytest.raises(ParameterError):
        AttitudeLimits(tilt_max=math.radians(95.0))
    with pytest.raises(ParameterError):
        AttitudeLimits(thrust_min=5.0, thrust_max=4.0)


# -------------------------------------------------------------------------------------------- thrust model


@pytest.mark.parametrize("kind", ["linear", "quadratic"])
def test_thrust_model_round_trip_and_hover(kind) -> None:
    m = ThrustModel(kind=kind, hover_throttle=0.4, hover_thrust=10.0)
    assert m.throttle(10.0) == pytest.approx(0.4)
    assert m.thrust(0.4) == pytest.approx(10.0)
    assert m.thrust(1.0) == pytest.approx(m.max_thrust)
    for t in np.linspace(0.1, m.max_thrust, 17):
        assert m.thrust(m.throttle(float(t))) == pytest.approx(float(t))
    assert m.throttle(10 * m.max_thrust) == 1.0
    assert m.throttle(-1.0) == 0.0 and m.throttle(math.nan) == 0.0 and m.thrust(math.nan) == 0.0


def test_thrust_model_values() -> None:
    assert ThrustModel(hover_throttle=0.5, hover_thrust=10.0).max_thrust == pytest.approx(20.0)
    assert ThrustModel("quadratic", 0.5, 10.0).max_thrust == pytest.approx(40.0)
    assert ThrustModel("quadratic", 0.5, 10.0).throttle(2.5) == pytest.approx(0.25)
    with pytest.raises(ParameterError):
        ThrustModel(hover_throttle=1.2)
    with pytest.raises(ParameterError):
        ThrustModel(kind="cubic")  # type: ignore[arg-type]


def test_limits_for_model() -> None:
    m = ThrustModel(hover_throttle=0.25, hover_thrust=10.0)
    assert AttitudeLimits.for_model(m).thrust_max == pytest.approx(40.0)


def test_command_signature_of_the_live_loop() -> None:
    """``force_to_attitude_thrust`` keeps the signature of ``core.command`` (the live loop's entry point)."""
    m, g = 1.0843, 9.81
    q, u = force_to_attitude_thrust((0.0, 0.0, m * g), 0.0, m, g, 0.45)
    assert same_rotation(q, IDENTITY) and u == pytest.approx(0.45)
    q, u = force_to_attitude_thrust((50.0, 0.0, m * g), 0.3, m, g, 0.45)
    assert math.degrees(tilt_angle(q)) == pytest.approx(35.0)
    assert u == pytest.approx(0.45 / math.cos(math.radians(35.0)))
    assert euler_from_quat(q)[2] == pytest.approx(0.3)
    q, u = force_to_attitude_thrust((math.nan, 0.0, 1.0), 0.0, m, g, 0.45)
    assert all(math.isfinite(c) for c in (*q, u)) and u == pytest.approx(0.45)


# --------------------------------------------------------------------------------------- hover estimation


def _flight_data(kind: str, hover: float, n: int = 2000, noise: float = 0.0, seed: int = 1):
    rng = np.random.default_rng(seed)
    mass, g = 1.0843, 9.81
    model = ThrustModel(kind=kind, hover_throttle=hover, hover_thrust=mass * g)  # type: ignore[arg-type]
    u = np.clip(hover + 0.08 * rng.standard_normal(n), 0.05, 1.0)
    tilt = np.abs(0.3 * rng.standard_normal(n))
    thrust = np.array([model.thrust(float(x)) for x in u])
    a = thrust * np.cos(tilt) / mass - g + noise * rng.standard_normal(n)
    return u, np.cos(tilt), a, mass, g


@pytest.mark.parametrize("kind", ["linear", "quadratic"])
def test_hover_throttle_recovered_from_flight_data(kind) -> None:
    u, c, a, m, g = _flight_data(kind, 0.42)
    fit = estimate_hover_throttle(u, c, a, m, g, kind=kind)
    assert fit.hover_throttle == pytest.approx(0.42, rel=1e-9)
    assert fit.rms_residual < 1e-9
    u, c, a, m, g = _flight_data(kind, 0.42, noise=0.5, seed=2)
    fit = estimate_hover_throttle(u, c, a, m, g, kind=kind)
    assert fit.hover_throttle == pytest.approx(0.42, rel=0.01)
    assert fit.model(m * g).throttle(m * g) == pytest.approx(fit.hover_throttle)


def test_hover_throttle_recursive_matches_batch() -> None:
    u, c, a, m, g = _flight_data("linear", 0.37, n=3000, noise=0.3)
    est = HoverEstimator(forgetting=1.0)
    assert est.hover_throttle(m, g) is None
    for ui, ci, ai in zip(u, c, a, strict=True):
        est = est.update(float(ui), float(ci), float(ai), m, g)
    est = est.update(math.nan, 1.0, 0.0, m, g)  # ignored
    batch = estimate_hover_throttle(u, c, a, m, g)
    assert est.samples == 3000
    assert est.hover_throttle(m, g) == pytest.approx(batch.hover_throttle, rel=1e-9)


def test_hover_throttle_needs_data() -> None:
    with pytest.raises(AttitudeError):
        estimate_hover_throttle([0.5] * 5, [1.0] * 5, [0.0] * 5, 1.0)
    with pytest.raises(AttitudeError):
        estimate_hover_throttle([0.5] * 50, [1.0] * 49, [0.0] * 50, 1.0)
    nan = [math.nan] * 50
    with pytest.raises(AttitudeError):
        estimate_hover_throttle(nan, nan, nan, 1.0)


def test_angle_between() -> None:
    assert quat_angle_between(IDENTITY, quat_from_euler(0.1, 0.0, 0.0)) == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_tilt_rad", 0.0),
        ("max_tilt_rad", math.radians(89.5)),
        ("max_tilt_rad", math.nan),
        ("hover_thrust", 0.0),
        ("total_mass", -1.0),
        ("max_thrust", math.inf),
    ],
)
def test_command_limits_are_checked_when_made_not_at_every_tick(field: str, value: float) -> None:
    """A limit no vehicle has fails where the configuration is built, with a one-line ``ParameterError``."""
    from core.command import CommandLimits

    with pytest.raises(ParameterError):
        CommandLimits(**{"total_mass": 1.1, field: value})
