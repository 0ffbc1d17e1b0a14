"""Mission files and the phase machine, as pure functions: parsing, the checks that refuse unflyable missions,
and the phases' own rules on synthetic observations (the whole floor-to-floor flight is test_floor_flight)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from cli_process import run_cli

from core.mission import FLOOR_MISSION, Leg, Mission, Takeoff, parse_mission, validate_mission
from core.params import Gains, ParameterError
from core.phases import (
    Observation,
    PhaseCommand,
    PhaseConfig,
    PhaseState,
    initial_phase_state,
    payload_resting,
    phase_force,
    phase_step,
)

L = 1.085
FLOOR = -3.2
CFG = PhaseConfig(ground_z=FLOOR, cable_length=L, m_q=1.0082, m_p=0.0761)
FENCE = ((-5.0, -5.0, -5.0), (5.0, 5.0, 5.0))

GOOD = """
name = "demo"
[takeoff]
hover = [-0.5, 1.5, -1.6]
at_s = 2.0
[[leg]]
target = [0.5, -1.0, -1.7]
hold_s = 12
gains = { k_dgx = 1.2 }
[[leg]]
target = [-0.5, -1.0, -1.7]
hold_s = 8.5
speed_mps = 0.4
[setdown]
point = [1.0, 1.5]
"""


def test_a_mission_file_parses_to_its_legs_takeoff_and_setdown() -> None:
    m = parse_mission(GOOD)
    assert m.name == "demo"
    assert m.takeoff == Takeoff(hover=(-0.5, 1.5, -1.6), at_s=2.0)
    assert m.legs[0] == Leg(target=(0.5, -1.0, -1.7), hold_s=12.0, gains=(("k_dgx", 1.2),))
    assert m.legs[1].speed_mps == 0.4 and m.legs[1].gains == ()
    assert m.setdown is not None and m.setdown.point == (1.0, 1.5)
    validate_mission(m, Gains(), "error", FLOOR, L, FENCE, (-0.5, 1.5, FLOOR))


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("[[leg]]\ntarget = [0, 0, -1]\nhold_s = 5\nspeed = 1\n", "unknown key 'speed'"),
        ("[[leg]]\ntarget = [0, 0]\nhold_s = 5\n", "list of 3 numbers"),
        ("[[leg]]\ntarget = [0, 0, nan]\nhold_s = 5\n", "finite"),
        ("[[leg]]\ntarget = [0, 0, -1]\nhold_s = -1\n", "hold_s must be positive"),
        ("[[leg]]\ntarget = [0, 0, -1]\nhold_s = 5\ngains = { k_zz = 1 }\n", "unknown gain 'k_zz'"),
        ("[[leg]]\ntarget = [0, 0, -1]\nhold_s = 5\nspeed_mps = 9\n", "speed_mps"),
        ("title = 1\n[[leg]]\ntarget = [0, 0, -1]\nhold_s = 5\n", "unknown key 'title'"),
        ("[takeoff]\nhover = [0, 0, -1]\n", "at least one [[leg]]"),
        ("[[leg]\n", "not valid TOML"),
    ],
)
def test_malformed_missions_are_refused_with_one_line(text: str, words: str) -> None:
    with pytest.raises(ParameterError) as err:
        parse_mission(text)
    assert words in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("mission", "words"),
    [
        (Mission("m", (Leg((0.0, 0.0, -2.5), 5.0),), Takeoff((0.0, 0.0, -1.6))), "below the floor"),
        (Mission("m", (Leg((7.0, 0.0, -1.6), 5.0),), Takeoff((0.0, 0.0, -1.6))), "outside the geofence"),
        (Mission("m", (Leg((0.0, 0.0, -1.2), 5.0),), Takeoff((0.0, 0.0, -1.6))), "not inside eps_z"),
    ],
)
def test_unflyable_missions_are_refused(mission: Mission, words: str) -> None:
    with pytest.raises(ParameterError, match=words):
        validate_mission(mission, Gains(), "error", FLOOR, L, FENCE, (0.0, 0.0, FLOOR))


def test_a_takeoff_needs_a_floor_and_a_moving_leg_may_go_beyond_the_barrier() -> None:
    with pytest.raises(ParameterError, match="needs a floor"):
        validate_mission(FLOOR_MISSION, Gains(), "error", None, L, FENCE, (0.0, 0.0, -1.6))
    far = Mission("m", (Leg((0.0, 0.0, -1.2), 5.0, speed_mps=0.1),))
    validate_mission(far, Gains(), "error", None, L, FENCE, (0.0, 0.0, -1.6))


def _obs(
    t: float, quad: tuple[float, float, float], payload: tuple[float, float, float], **kw: object
) -> Observation:
    return Observation(t, quad, (0.0, 0.0, 0.0), (0.0, 0.0), (0.0, 0.0), payload, **kw)  # type: ignore[arg-type]


def test_a_payload_on_the_floor_on_a_slack_cable_is_resting_and_a_hanging_one_is_not() -> None:
    assert payload_resting(_obs(0.0, (0.0, 0.0, FLOOR), (0.7 * L, 0.0, FLOOR)), CFG)
    assert not payload_resting(_obs(0.0, (0.0, 0.0, FLOOR + L), (0.0, 0.0, FLOOR)), CFG)  # taut on the floor
    assert not payload_resting(_obs(0.0, (0.0, 0.0, -1.6), (0.0, 0.0, -1.6 - L)), CFG)
    assert not payload_resting(_obs(0.0, (0.0, 0.0, FLOOR), (math.nan,) * 3), CFG)  # type: ignore[arg-type]


def test_the_ground_phase_waits_for_the_takeoff_time_or_the_operator() -> None:
    st = initial_phase_state(FLOOR_MISSION)
    assert st.phase == "ground"
    quad, payload = (-0.5, 1.5, FLOOR), (-0.5 + 0.7 * L, 1.5, FLOOR)
    st, cmd = phase_step(FLOOR_MISSION, CFG, st, _obs(2.0, quad, payload), 0.001)  # the first tick
    assert (cmd.phase, cmd.law) == ("ground", "zero")
    st, cmd = phase_step(FLOOR_MISSION, CFG, st, _obs(2.5, quad, payload), 0.001)
    assert (cmd.phase, cmd.law) == ("ground", "zero")  # at_s = 1 s counts from the first tick
    _, cmd2 = phase_step(FLOOR_MISSION, CFG, st, _obs(2.6, quad, payload), 0.001, takeoff=True)
    assert cmd2.phase == "takeoff" and cmd2.reason
    _, cmd3 = phase_step(FLOOR_MISSION, CFG, st, _obs(3.0, quad, payload), 0.001)
    assert cmd3.phase == "takeoff"


def test_the_takeoff_setpoint_climbs_at_the_climb_speed_to_half_a_cable_above_the_payload() -> None:
    quad, payload = (-0.5, 1.5, FLOOR), (-0.5 + 0.7 * L, 1.5, FLOOR)
    st = PhaseState(phase="takeoff", setpoint=quad, home=quad)
    dt = 0.001
    top = 0.0
    for k in range(3000):
        st, cmd = phase_step(FLOOR_MISSION, CFG, st, _obs(1.0 + k * dt, quad, payload), dt)
        assert cmd.phase == "takeoff" and not cmd.loaded  # the payload rests: the quadrotor's weight alone
        top = cmd.setpoint[2]
        assert math.isclose(cmd.velocity[2], 0.0, abs_tol=1e-12) or math.isclose(
            cmd.velocity[2], CFG.climb_mps
        )
    assert top == pytest.approx(FLOOR + CFG.clearance_fraction * L)
    # the cable stays slack over the climb: the distance at the top is below l
    assert math.hypot(0.7 * L, CFG.clearance_fraction * L) < CFG.taut_fraction * L


def test_a_leg_ends_after_its_hold_and_the_next_starts_with_its_gains() -> None:
    m = Mission("m", (Leg((0.5, -1.0, -1.7), 2.0, gains=(("k_dgx", 1.5),)), Leg((-0.5, -1.0, -1.7), 1.0)))
    st = initial_phase_state(m)
    quad = (-0.5, 1.5, -1.6)
    st, cmd = phase_step(m, CFG, st, _obs(0.0, quad, (math.nan,) * 3), 0.001)  # type: ignore[arg-type]
    assert (cmd.leg, cmd.leg_started, cmd.setpoint) == (1, True, (0.5, -1.0, -1.7))
    st, cmd = phase_step(m, CFG, st, _obs(1.999, quad, (math.nan,) * 3), 0.001)  # type: ignore[arg-type]
    assert (cmd.leg, cmd.leg_started) == (1, False)
    st, cmd = phase_step(m, CFG, st, _obs(2.0, quad, (math.nan,) * 3), 0.001)  # type: ignore[arg-type]
    assert (cmd.leg, cmd.leg_started, cmd.setpoint) == (2, True, (-0.5, -1.0, -1.7))
    st, cmd = phase_step(m, CFG, st, _obs(3.0, quad, (math.nan,) * 3), 0.001)  # type: ignore[arg-type]
    assert st.done and cmd.leg == 0 and cmd.reason == "mission complete"


def test_a_moving_leg_moves_its_target_at_its_speed() -> None:
    m = Mission("m", (Leg((1.5, 0.0, -1.6), 10.0, speed_mps=0.25),))
    st = initial_phase_state(m)
    st, cmd = phase_step(m, CFG, st, _obs(0.0, (0.0, 0.0, -1.6), (math.nan,) * 3), 0.001)  # type: ignore[arg-type]
    assert cmd.setpoint == (0.0, 0.0, -1.6)
    st, cmd = phase_step(m, CFG, st, _obs(2.0, (0.0, 0.0, -1.6), (math.nan,) * 3), 0.001)  # type: ignore[arg-type]
    assert cmd.setpoint[0] == pytest.approx(0.5)
    st, cmd = phase_step(m, CFG, st, _obs(9.0, (0.0, 0.0, -1.6), (math.nan,) * 3), 0.001)  # type: ignore[arg-type]
    assert cmd.setpoint[0] == pytest.approx(1.5)


def test_the_landing_touches_down_after_a_second_below_the_speed_limit() -> None:
    m = FLOOR_MISSION
    st = PhaseState(phase="landing", setpoint=(0.0, 0.0, FLOOR + 0.02), home=(0.0, 0.0, FLOOR))
    dt = 0.01
    t = 50.0
    for _ in range(100):  # 0 to 0.99 s of standing still: not yet
        st, cmd = phase_step(m, CFG, st, _obs(t, (0.0, 0.0, FLOOR), (0.6 * L, 0.0, FLOOR)), dt)
        t += dt
        assert cmd.phase == "landing"
    st, cmd = phase_step(m, CFG, st, _obs(t, (0.0, 0.0, FLOOR), (0.6 * L, 0.0, FLOOR)), dt)
    assert cmd.phase == "ground" and st.done and cmd.law == "zero"


def test_the_position_law_holds_the_weight_it_carries() -> None:
    hover = phase_force(
        CFG, PhaseCommand("lift", "position", (0.0, 0.0, -1.6)), (0.0, 0.0, -1.6), (0.0, 0.0, 0.0), (0.0, 0.0)
    )
    assert hover == pytest.approx((0.0, 0.0, (CFG.m_q + CFG.m_p) * CFG.g))
    alone = phase_force(
        CFG,
        PhaseCommand("takeoff", "position", (0.0, 0.0, -1.6), loaded=False),
        (0.0, 0.0, -1.6),
        (0.0, 0.0, 0.0),
        (0.0, 0.0),
    )
    assert alone == pytest.approx((0.0, 0.0, CFG.m_q * CFG.g))
    # swing damping: the quadrotor follows the payload's swing rate (energy out of the swing)
    damped = phase_force(
        CFG, PhaseCommand("lift", "position", (0.0, 0.0, -1.6)), (0.0, 0.0, -1.6), (0.0, 0.0, 0.0), (0.3, 0.0)
    )
    assert damped[0] > 0.0


def test_a_bad_mission_file_is_one_line_and_exit_status_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[[leg]]\ntarget = [0.5, -1.0, -3.0]\nhold_s = 5\n")
    proc = run_cli("fly", "--mission", str(bad), "--out", str(tmp_path / "f"), cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "leg 1" in lines[0] and "Traceback" not in proc.stderr
