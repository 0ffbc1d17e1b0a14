"""core.safety (the failsafe state machine), core.command (force -> attitude, thrust) and the supervised loop."""

from __future__ import annotations

import dataclasses
import math

import pytest

from core.command import CommandLimits, force_to_attitude_thrust, limit_force, quat_rotate
from core.controllers.adaptive import AdaptiveController, AdaptiveState
from core.controllers.base import Measurement
from core.loop import LoopConfig, LoopInput, initial_loop_state, loop_step, without_swing
from core.params import Gains
from core.safety import SafetyConfig, SafetyInputs, SafetyState, safety_step

CFG = SafetyConfig()
INF = math.inf


def run(
    cfg: SafetyConfig, steps: list[dict[str, object]], state: SafetyState | None = None
) -> tuple[SafetyState, list[str], list[tuple[str, str]]]:
    """Feed ``steps`` (SafetyInputs fields) in order; modes after each and the transitions seen."""
    s = state if state is not None else SafetyState()
    modes, transitions = [], []
    for kw in steps:
        s, tr = safety_step(s, SafetyInputs(**kw), cfg)  # type: ignore[arg-type]
        modes.append(s.mode)
        if tr is not None:
            transitions.append((tr.from_mode, tr.to_mode))
            assert tr.reason and tr.to_mode == s.mode
    return s, modes, transitions


def fresh(t: float, **kw: object) -> dict[str, object]:
    return {"t": t, "mocap_age": 0.004, "payload_age": 0.004, **kw}


def test_idle_until_the_first_mocap_then_track() -> None:
    _, modes, trs = run(CFG, [{"t": 0.0, "mocap_age": INF, "payload_age": INF}, fresh(0.1)])
    assert modes == ["idle", "track"] and trs == [("idle", "track")]
    _, modes, _ = run(
        CFG,
        [{"t": 0.0, "mocap_age": INF, "payload_age": INF}, {"t": 0.1, "mocap_age": 0.0, "payload_age": INF}],
    )
    assert modes == ["idle", "degraded"]


def test_stale_mocap_holds_after_100_ms_and_lands_after_1_s() -> None:
    steps = [fresh(0.0)] + [
        {"t": 0.0 + a, "mocap_age": a, "payload_age": a} for a in (0.05, 0.099, 0.101, 0.5, 0.999, 1.001, 3.0)
    ]
    _, modes, trs = run(CFG, steps)
    assert modes == ["track", "track", "track", "hold", "hold", "hold", "land", "land"]
    assert trs == [("idle", "track"), ("track", "hold"), ("hold", "land")]


def test_thresholds_are_configurable() -> None:
    cfg = SafetyConfig(stale_hold_s=0.3, stale_land_s=2.0, payload_stale_s=0.3)
    _, modes, _ = run(
        cfg,
        [
            fresh(0.0),
            {"t": 0.2, "mocap_age": 0.2, "payload_age": 0.2},
            {"t": 1.5, "mocap_age": 1.5, "payload_age": 1.5},
            {"t": 2.5, "mocap_age": 2.5, "payload_age": 0.0},
        ],
    )
    assert modes == ["track", "track", "hold", "land"]


def test_automatic_resume_after_the_mocap_is_back_for_a_while() -> None:
    steps = [
        fresh(0.0),
        {"t": 1.2, "mocap_age": 1.2, "payload_age": 1.2},
        fresh(1.3),
        fresh(1.45),
        fresh(1.51),
        fresh(1.6),
    ]
    _, modes, trs = run(CFG, steps)
    assert modes == ["track", "land", "land", "land", "track", "track"]
    assert trs[-1] == ("land", "track")


def test_operator_confirmed_resume_waits_for_the_operator() -> None:
    cfg = SafetyConfig(resume="confirm")
    steps = [
        fresh(0.0),
        {"t": 0.2, "mocap_age": 0.2, "payload_age": 0.2},
        fresh(0.3),
        fresh(5.0),
        fresh(5.1, confirm=True),
        fresh(5.2),
    ]
    _, modes, _ = run(cfg, steps)
    assert modes == ["track", "hold", "hold", "hold", "track", "track"]
    # A confirmation while the mocap is still stale does nothing.
    _, modes, _ = run(cfg, [fresh(0.0), {"t": 0.2, "mocap_age": 0.2, "payload_age": 0.2, "confirm": True}])
    assert modes == ["track", "hold"]


def test_payload_lost_degrades_and_comes_back_at_once() -> None:
    steps = [
        fresh(0.0),
        fresh(0.1, payload_age=0.05),
        fresh(0.2, payload_age=0.15),
        fresh(0.3, payload_age=5.0),
        fresh(0.31),
    ]
    _, modes, trs = run(CFG, steps)
    assert modes == ["track", "track", "degraded", "degraded", "track"]
    assert trs == [("idle", "track"), ("track", "degraded"), ("degraded", "track")]


def test_swing_beyond_the_limit_holds_then_lands_with_hysteresis() -> None:
    big, mid, small = math.radians(61.0), math.radians(57.0), math.radians(50.0)
    steps = [
        fresh(0.0),
        fresh(0.1, swing=(0.0, -big)),
        fresh(0.5, swing=(mid, 0.0)),  # below the limit but not below the clearing angle: still violating
        fresh(1.15, swing=(mid, 0.0)),
        fresh(1.2, swing=(small, 0.0)),
        fresh(1.5, swing=(small, 0.0)),
    ]
    _, modes, trs = run(CFG, steps)
    assert modes == ["track", "hold", "hold", "land", "land", "track"]
    assert ("hold", "land") in trs


def test_a_short_violation_holds_and_resumes() -> None:
    steps = [fresh(0.0), fresh(0.1, swing=(1.2, 0.0)), fresh(0.2), fresh(0.35), fresh(0.45)]
    _, modes, _ = run(CFG, steps)
    assert modes == ["track", "hold", "hold", "hold", "track"]


def test_geofence_holds_then_lands() -> None:
    cfg = SafetyConfig(geofence_min=(-1.0, -1.0, -3.0), geofence_max=(1.0, 1.0, 0.0))
    out = (1.5, 0.0, -1.0)
    _, modes, _ = run(
        cfg, [fresh(0.0, position=(0.0, 0.0, -1.0)), fresh(0.1, position=out), fresh(1.2, position=out)]
    )
    assert modes == ["track", "hold", "land"]


def test_kill_is_latched_until_confirmed() -> None:
    steps = [fresh(0.0), fresh(0.1, kill=True), fresh(0.2), fresh(1.0), fresh(1.1, confirm=True)]
    _, modes, trs = run(CFG, steps)
    assert modes == ["track", "kill", "kill", "kill", "track"]
    assert ("track", "kill") in trs and ("kill", "track") in trs
    # Kill wins over everything, even stale mocap, and a confirmation in the same tick.
    _, modes, _ = run(
        CFG, [fresh(0.0), {"t": 2.0, "mocap_age": 2.0, "payload_age": 2.0, "kill": True, "confirm": True}]
    )
    assert modes == ["track", "kill"]


def test_a_non_finite_estimate_holds() -> None:
    _, modes, _ = run(CFG, [fresh(0.0), fresh(0.1, estimate_ok=False), fresh(0.5), fresh(0.75)])
    assert modes == ["track", "hold", "hold", "track"]


def test_nan_ages_are_treated_as_stale() -> None:
    _, modes, _ = run(CFG, [fresh(0.0), {"t": 0.1, "mocap_age": math.nan, "payload_age": math.nan}])
    assert modes == ["track", "land"]


# -------------------------------------------------------------------------------------------- command

LIM = CommandLimits(total_mass=1.0843, g=9.81, hover_thrust=0.5, max_tilt_rad=math.radians(45.0))
WEIGHT = 1.0843 * 9.81


def _axis(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    return quat_rotate(q, (0.0, 0.0, 1.0))


def test_hover_force_is_level_at_the_hover_thrust() -> None:
    q, thrust = force_to_attitude_thrust((0.0, 0.0, WEIGHT), 0.0, 1.0843, 9.81, 0.5)
    assert q == pytest.approx((1.0, 0.0, 0.0, 0.0))
    assert thrust == pytest.approx(0.5)


@pytest.mark.parametrize("yaw", [0.0, 0.8, -2.5])
def test_the_body_z_axis_points_along_the_force_and_the_heading_is_kept(yaw: float) -> None:
    f = (2.0, -1.0, 9.0)
    q, thrust = force_to_attitude_thrust(f, yaw, 1.0843, 9.81, 0.5)
    n = math.sqrt(sum(v * v for v in f))
    assert _axis(q) == pytest.approx((f[0] / n, f[1] / n, f[2] / n))
    assert thrust == pytest.approx(0.5 * n / WEIGHT)
    assert math.sqrt(sum(v * v for v in q)) == pytest.approx(1.0)
    fwd = quat_rotate(q, (1.0, 0.0, 0.0))
    assert math.atan2(fwd[1], fwd[0]) == pytest.approx(yaw, abs=0.25)  # heading, up to the tilt
    side = quat_rotate(q, (0.0, 1.0, 0.0))
    assert side[0] * -math.sin(yaw) + side[1] * math.cos(yaw) > 0.8


def test_tilt_and_thrust_limits() -> None:
    f = limit_force((30.0, 0.0, 5.0), LIM)
    assert math.atan2(math.hypot(f[0], f[1]), f[2]) == pytest.approx(math.radians(45.0))
    f = limit_force((0.0, 0.0, 1000.0), LIM)
    assert f[2] == pytest.approx(LIM.max_force) and LIM.max_force == pytest.approx(2 * WEIGHT)
    assert limit_force((1.0, 1.0, -5.0), LIM) == (0.0, 0.0, 0.0)
    assert limit_force((math.nan, 0.0, 5.0), LIM) == (0.0, 0.0, WEIGHT)
    q, thrust = force_to_attitude_thrust(
        (30.0, 0.0, 5.0), 0.0, 1.0843, 9.81, 0.5, max_tilt_rad=math.radians(30)
    )
    assert math.degrees(math.acos(_axis(q)[2])) == pytest.approx(30.0)
    _, thrust = force_to_attitude_thrust((0.0, 0.0, 1e6), 0.0, 1.0843, 9.81, 0.5)
    assert thrust == 1.0
    q, thrust = force_to_attitude_thrust((math.inf, 0.0, 0.0), 0.0, 1.0843, 9.81, 0.5)
    assert q == (1.0, 0.0, 0.0, 0.0) and thrust == 0.5


# ------------------------------------------------------------------------------------ supervised loop

CTRL = AdaptiveController()
LCFG = LoopConfig.for_plant(1.0082, 0.0761, 9.81)
MEAS = Measurement(q=(0.1, -0.2, -1.6, 0.1, -0.05), dq=(0.2, 0.1, -0.1, 0.3, -0.2))
TARGET = (0.0, 0.0, -1.6)


def _tick(state, **kw):  # type: ignore[no-untyped-def]
    inp = LoopInput(**{"t": 1.0, "meas": MEAS, "mocap_age": 0.004, "payload_age": 0.004, **kw})
    return loop_step(CTRL, state, inp, 0.004)


def test_without_a_config_the_loop_is_the_control_law_alone() -> None:
    state = initial_loop_state(CTRL, Gains(), TARGET)
    out, new = loop_step(CTRL, state, LoopInput(1.0, MEAS), 0.004)
    expected, cstate = CTRL.step(CTRL.initial_state(), MEAS, TARGET, Gains(), 0.004)
    assert out.force == expected.force and new.controller_state == cstate
    assert out.mode == "track" and out.attitude is None and out.thrust is None


def test_supervised_track_is_the_law_and_degraded_drops_the_swing_terms() -> None:
    state = initial_loop_state(CTRL, Gains(), TARGET, config=LCFG)
    assert state.mode == "idle"
    out, new = _tick(state)
    expected, _ = CTRL.step(CTRL.initial_state(), MEAS, TARGET, Gains(), 0.004)
    assert out.mode == "track" and out.force == pytest.approx(limit_force(expected.force, LCFG.limits))
    assert out.transition is not None and out.transition.to_mode == "track"
    out, _ = _tick(new, payload_age=1.0)
    expected, _ = CTRL.step(new.controller_state, without_swing(MEAS), TARGET, Gains(), 0.004)
    assert out.mode == "degraded" and out.force == pytest.approx(expected.force)


@pytest.mark.parametrize("m_p_start", [0.05, 0.12])
def test_hold_land_and_kill_forces(m_p_start: float) -> None:
    # Open loop (stale mocap): level, the hover force of the heavier of the estimated payload and the
    # configured one (0.0761 kg), so that an early, low estimate does not sink the vehicle.
    state = initial_loop_state(CTRL, Gains(), TARGET, config=LCFG)
    state = dataclasses.replace(state, controller_state=AdaptiveState(m_p_hat=m_p_start))
    _, state = _tick(state)
    frozen = state.controller_state
    m_p_hat = frozen.m_p_hat
    assert m_p_hat == pytest.approx(m_p_start, abs=1e-3)
    m_p = max(m_p_hat, 0.0761)
    out, state = _tick(state, mocap_age=0.2)
    assert out.mode == "hold" and out.force == pytest.approx((0.0, 0.0, (1.0082 + m_p) * 9.81))
    assert out.attitude == (1.0, 0.0, 0.0, 0.0) and state.controller_state == frozen
    assert out.thrust == pytest.approx(0.5 * (1.0082 + m_p) / (1.0082 + 0.0761))
    out, state = _tick(state, mocap_age=1.5)
    assert out.mode == "land" and out.force[2] == pytest.approx(0.9 * (1.0082 + m_p) * 9.81)
    assert out.thrust is not None and out.thrust < 0.5
    out, state = _tick(state, kill=True)
    assert out.mode == "kill" and out.force == (0.0, 0.0, 0.0) and out.thrust == 0.0


def test_a_law_that_returns_nan_gives_the_hold_force() -> None:
    state = initial_loop_state(CTRL, Gains(), TARGET, config=LCFG)
    state = dataclasses.replace(state, controller_state=AdaptiveState(c_x_hat=math.inf))
    out, _ = _tick(state)
    assert out.sanitized and out.force == pytest.approx((0.0, 0.0, 1.0082 * 9.81))
