"""The operator's legs while flying: *Go to* a point, a *Step test*, *Set down and land*; checked before the loop
takes them, and a flight without a mission given one so that its phases can fly them.

``go_to_legs`` and ``step_test_legs`` build the legs (``core.mission.Leg``); ``check_operator_legs`` says why
the loop must refuse them (None: fly them); ``accept_legs`` also gives a loop without a mission the phases of
an empty one, with no leg yet, so that the request starts one. Positions in m (world, z up), times
in s, speeds in m/s.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable

from app.station.settings import LiveSettings
from core.controllers.base import Measurement
from core.loop import LoopConfig, LoopState
from core.mission import Leg, Mission, floor_start_mission, leg_gains, validate_mission
from core.params import ParameterError
from core.phases import PhaseState, initial_phase_state
from core.scenarios import Scenario

Vec3 = tuple[float, float, float]
AXES = ("x", "y", "z")


def go_to_legs(target: Vec3, speed_mps: float) -> tuple[Leg, ...]:
    """*Go to*: the target moves to ``target`` at ``speed_mps`` (a move, not a step: any distance stays
    inside the law's barrier) and is held there until the next request."""
    return (Leg(target=target, hold_s=math.inf, speed_mps=speed_mps),)


def step_test_legs(origin: Vec3, axis: str, step_m: float, hold_s: float) -> tuple[Leg, ...]:
    """*Step test*: a step of ``step_m`` along ``axis`` from ``origin`` held ``hold_s``, then the step back,
    held as long: two legs, each a step response with its own metrics."""
    k = AXES.index(axis)
    out = list(origin)
    out[k] += step_m
    return (Leg(target=(out[0], out[1], out[2]), hold_s=hold_s), Leg(target=origin, hold_s=hold_s))


def check_operator_legs(legs: tuple[Leg, ...], loop: LoopState, sc: Scenario, start: Vec3) -> str | None:
    """Why the loop refuses the operator's ``legs`` now (None: it flies them): not tracking the legs of a
    mission, a point outside the geofence or hanging the payload below the floor, a step beyond the
    barrier (``start``: where the first leg starts, m)."""
    cfg = loop.config
    if cfg is None:
        return "this flight has no supervision (scenario.limits=paper): nothing to fly legs with"
    if loop.mode not in ("track", "degraded"):
        return f"legs are flown while tracking, not in {loop.mode}"
    lo, hi = cfg.safety.geofence_min, cfg.safety.geofence_max
    floor = cfg.phases.ground_z if cfg.phases is not None else cfg.ground_z
    previous, gains = start, loop.gains
    for leg in legs:
        p = leg.target
        if not all(map(math.isfinite, p)):
            return "the target must be finite"
        if any(not lo[i] <= p[i] <= hi[i] for i in range(3)):
            return f"({p[0]:g}, {p[1]:g}, {p[2]:g}) m lies outside the geofence"
        if sc.ground_z is not None and p[2] - sc.plant.l < floor + 0.1:
            return f"z = {p[2]:g} m hangs the payload below the floor"
        gains = leg_gains(gains, leg)
        eps = (gains.eps_x, gains.eps_y, gains.eps_z)
        if leg.speed_mps is None and sc.barrier == "error":
            for i, axis in enumerate(AXES):
                if abs(p[i] - previous[i]) >= eps[i]:
                    return f"a step of {abs(p[i] - previous[i]):g} m in {axis} is not inside eps_{axis} = {eps[i]:g} m"
        previous = p
    return None


def accept_legs(
    legs: tuple[Leg, ...], loop: LoopState, sc: Scenario, loop_config: Callable[[Scenario], LoopConfig]
) -> tuple[LoopState, str | None]:
    """``(loop, None)`` when the loop takes ``legs`` (a loop without a mission given the phases of an empty
    one with no leg yet, built by ``loop_config``: the station's settings), or ``(loop, why not)``."""
    why = check_operator_legs(legs, loop, sc, loop.target)
    if why is not None or loop.phases is not None:
        return loop, why
    config = loop_config(dataclasses.replace(sc, mission=Mission("operator", ())))
    phases = PhaseState(phase="track", setpoint=loop.target)  # no leg yet: the target held until this one
    return dataclasses.replace(loop, config=config, phases=phases), None


def from_the_floor(
    loop: LoopState,
    sc: Scenario,
    first: Measurement,
    settings: LiveSettings,
) -> tuple[LoopState, list[tuple[int, str]]]:
    """A vehicle found on the floor (within 10 cm of ``ground_z``, a floor the scenario or ``[live] ground_z``
    gives: ``settings.floor_known``) at its first sample, asked for one step to
    the target without a mission: the loop given one that takes off, lifts the payload, settles at the start
    (``sc.q0``, or above it at the target's height when ``q0`` is on the floor), holds the target for
    ``sc.duration``, sets the payload down where the vehicle stood and lands (``floor_start_mission``). A
    mission that cannot be flown leaves the vehicle on the floor (``ground``, zero thrust) with an error.
    Returns the loop and the log lines (empty when unchanged)."""
    cfg = loop.config
    known = settings.floor_known or sc.ground_z is not None  # a floor the user gave, not the land's default
    if cfg is None or loop.phases is not None or sc.mission is not None or not known:
        return loop, []
    if abs(first.q[2] - cfg.ground_z) > 0.1:
        return loop, []
    q0, q, target = sc.q0, first.q, sc.target
    high = q0[2] - sc.plant.l >= cfg.ground_z + 0.2
    hover = (q0[0], q0[1], q0[2] if high else target[2])
    mission = floor_start_mission(sc.name, hover, target, sc.duration, (q[0], q[1]))
    config = settings.loop_config(dataclasses.replace(sc, mission=mission, ground_z=cfg.ground_z))
    try:
        fence = (cfg.safety.geofence_min, cfg.safety.geofence_max)
        validate_mission(mission, loop.gains, sc.barrier, cfg.ground_z, sc.plant.l, fence, (q[0], q[1], q[2]))
    except ParameterError as exc:
        stay = dataclasses.replace(config, mission=Mission("on the floor", ()))
        grounded = dataclasses.replace(loop, config=stay, phases=PhaseState(phase="ground", done=True))
        return grounded, [(logging.ERROR, f"the vehicle is on the floor and stays there: {exc}")]
    flying = dataclasses.replace(loop, config=config, phases=initial_phase_state(mission))
    where = f"({q[0]:.2f}, {q[1]:.2f}, {q[2]:.2f}) m"
    return flying, [
        (logging.WARNING, f"the vehicle is on the floor at {where}: taking off to the start first")
    ]
