"""The autopilot link as a failsafe input: ``SafetyInputs.autopilot_ok`` / ``LoopInput.autopilot_ok``.

Lost (no heartbeat for 2 s, as the MAVLink link reports it): ``hold`` at once, ``land`` once it has been
lost for ``link_land_s``; back: ``track`` again by the resume rules, like stale mocap. Stale mocap that
calls for more (``land``) wins; in ``idle`` a lost link changes nothing; the default (True) changes nothing.
"""

from __future__ import annotations

import math

from core.controllers.adaptive import AdaptiveController
from core.controllers.base import Measurement
from core.loop import LoopConfig, LoopInput, initial_loop_state, loop_step
from core.params import Gains
from core.safety import SafetyConfig, SafetyInputs, SafetyState, safety_step

CFG = SafetyConfig()


def run(
    cfg: SafetyConfig, steps: list[dict[str, object]]
) -> tuple[SafetyState, list[str], list[tuple[float, str, str, str]]]:
    s = SafetyState()
    modes, transitions = [], []
    for kw in steps:
        s, tr = safety_step(s, SafetyInputs(**kw), cfg)  # type: ignore[arg-type]
        modes.append(s.mode)
        if tr is not None:
            transitions.append((tr.t, tr.from_mode, tr.to_mode, tr.reason))
    return s, modes, transitions


def fresh(t: float, **kw: object) -> dict[str, object]:
    return {"t": t, "mocap_age": 0.004, "payload_age": 0.004, **kw}


def test_link_loss_holds_then_lands_then_resumes() -> None:
    steps = [fresh(0.0), fresh(0.5)]
    steps += [fresh(1.0 + 0.01 * i, autopilot_ok=False) for i in range(150)]  # lost 1.0 .. 2.49 s
    steps += [fresh(2.5 + 0.01 * i) for i in range(50)]  # back at 2.5 s
    s, _modes, tr = run(CFG, steps)
    assert [(f, t) for _, f, t, _ in tr] == [
        ("idle", "track"),
        ("track", "hold"),
        ("hold", "land"),
        ("land", "track"),
    ]
    assert tr[1][0] == 1.0 and tr[1][3] == "autopilot link lost"
    assert math.isclose(tr[2][0], 1.0 + CFG.link_land_s) and "autopilot link lost for 1 s" in tr[2][3]
    assert math.isclose(tr[3][0], 2.5 + CFG.resume_after_s) and "automatic resume" in tr[3][3]
    assert s.mode == "track" and s.link_lost_since is None


def test_a_short_loss_holds_without_landing_and_confirm_policy_waits() -> None:
    cfg = SafetyConfig(resume="confirm")
    steps = [fresh(0.0)] + [fresh(0.1 + 0.01 * i, autopilot_ok=False) for i in range(50)]
    steps += [fresh(0.7 + 0.01 * i) for i in range(100)]
    s, modes, _tr = run(cfg, steps)
    assert "land" not in modes and s.mode == "hold"  # waits for the operator
    s, _ = safety_step(s, SafetyInputs(**fresh(2.0, confirm=True)), cfg)  # type: ignore[arg-type]
    assert s.mode == "track"


def test_stale_mocap_wins_and_idle_stays_idle_and_default_is_up() -> None:
    # mocap stale for 1.2 s while the link is lost for only 0.1 s: land (mocap), not hold (link).
    s, modes, tr = run(
        CFG, [fresh(0.0), {"t": 1.3, "mocap_age": 1.2, "payload_age": 1.2, "autopilot_ok": False}]
    )
    assert s.mode == "land" and "mocap stale" in tr[-1][3]
    s, modes, _ = run(
        CFG, [{"t": 0.0, "mocap_age": math.inf, "payload_age": math.inf, "autopilot_ok": False}] * 3
    )
    assert modes == ["idle"] * 3
    assert SafetyInputs(t=0.0, mocap_age=0.0, payload_age=0.0).autopilot_ok


def test_the_supervised_loop_passes_the_link_on() -> None:
    ctrl = AdaptiveController()
    cfg = LoopConfig.for_plant(0.5, 0.0761, 9.81)
    state = initial_loop_state(ctrl, Gains(), (0.0, 0.0, -1.0), config=cfg)
    meas = Measurement(q=(0.0, 0.0, -1.0, 0.0, 0.0), dq=(0.0,) * 5)
    out, state = loop_step(ctrl, state, LoopInput(0.0, meas, 0.004, 0.004), 0.004)
    assert out.mode == "track"
    out, state = loop_step(ctrl, state, LoopInput(0.01, meas, 0.004, 0.004, autopilot_ok=False), 0.004)
    assert out.mode == "hold" and out.transition is not None and out.reason == "autopilot link lost"
    assert out.force[0] == 0.0 and out.force[1] == 0.0 and out.force[2] > 0.0  # level, hover thrust
    out, state = loop_step(ctrl, state, LoopInput(1.2, meas, 0.004, 0.004, autopilot_ok=False), 0.004)
    assert out.mode == "land" and all(math.isfinite(f) for f in out.force)
