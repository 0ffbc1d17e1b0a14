"""What one station tick hands the outside: ``StationTick``, the ``cmd`` and ``state`` messages, the next
watchdog deadline. Pure functions of the tick's values (no loop state)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.recording.recorder import FlightRecorder
from app.station.settings import LiveSettings
from app.station.steady import adaptive_estimates, steady_law, steady_tick
from core.controllers.base import Estimates, Measurement
from core.kernels.steady_tick import N_OUT
from core.loop import LoopInput, LoopOutput, LoopState, loop_step
from core.params import Gains, as_dict
from core.safety import SafetyState
from core.scenarios import Scenario
from transports.codec import Command

Vec3 = tuple[float, float, float]

#: The station's counters (``Station.counters``), each from 0.
COUNTERS = (
    "mocap_received",
    "mocap_accepted",
    "mocap_rejected",
    "cmd_sent",
    "watchdog_ticks",
    "gains_changes",
    "gains_rejected",
    "gains_refused",
    "gains_reverted",
    "operator_rejected",
    "sanitized",
)


def counter_snapshot(
    counters: dict[str, int], rejected: dict[str, int], mailbox_dropped: int
) -> dict[str, Any]:
    """The station's counters as its log and ``state`` messages carry them: ``counters`` (``COUNTERS`` and the
    mocap notes), the mocap drops by reason under ``rejected`` and the mailbox's drops."""
    return {**counters, "rejected": dict(rejected), "mailbox_dropped": mailbox_dropped}


class NoMocapError(ConnectionError):
    """No valid mocap arrived in time (a user's problem: wrong endpoint, vehicle name or bridge down)."""


@dataclass(frozen=True, slots=True)
class StationTick:
    """One tick as the outside sees it (the dashboard draws these; ``fly`` records them).

    ``t``: flight time (s, from the start of the recorded flight; ``-inf`` when none is recorded);
    ``meas``: the estimate the controller used (m, rad; world frame); ``output``: the loop's output (force
    in N, attitude, thrust, mode, transition); ``cmd``: the message sent; ``gains`` and ``target`` (m) in
    force; ``estimates``: the controller's adaptive estimates; ``mocap_age``: s since the last sample with
    the quadrotor tracked; ``recorded``: the tick went into a flight record; ``compute_s``: wall time the
    tick took up to this point (estimate, law, command sent, record), s; ``cable_slack``: the measured
    quad-payload distance is shorter than ``l`` by more than 5 % (the estimator reads the cable as slack).
    """

    t: float
    meas: Measurement
    output: LoopOutput
    cmd: Command
    gains: Gains
    target: Vec3
    estimates: Estimates
    mocap_age: float
    cable_length: float
    cable_length_ok: bool
    recorded: bool
    compute_s: float = 0.0
    cable_slack: bool = False


def station_tick(
    t: float,
    inp: LoopInput,
    out: LoopOutput,
    cmd: Command,
    loop: LoopState,
    cable: tuple[float, bool, bool],
    recorded: bool,
    compute_s: float,
) -> StationTick:
    """The ``StationTick`` of a tick at flight time ``t`` (s) that left ``loop``; ``cable`` is the feed's
    (measured length m, agrees with the configured one, slack)."""
    length, length_ok, slack = cable
    return StationTick(
        t=t,
        meas=inp.meas,
        output=out,
        cmd=cmd,
        gains=loop.gains,
        target=loop.target,
        estimates=out.control.estimates,
        mocap_age=inp.mocap_age,
        cable_length=length,
        cable_length_ok=length_ok,
        cable_slack=slack,
        recorded=recorded,
        compute_s=compute_s,
    )


def command_of(out: LoopOutput, t: float, seq: int, mocap_seq: int | None) -> Command:
    """The ``cmd`` message of a supervised tick's output."""
    attitude = out.attitude if out.attitude is not None else (1.0, 0.0, 0.0, 0.0)
    thrust = out.thrust if out.thrust is not None else 0.0
    return Command(t, seq, mocap_seq, out.mode, out.force, attitude, thrust)


RecorderFactory = Callable[[Measurement], FlightRecorder]


def next_deadline(
    last_tick: float,
    origin: float,
    settings: LiveSettings,
    thresholds: list[float],
    safety: SafetyState | None,
) -> float:
    """Receiver time (s) of the next watchdog tick: ``watchdog_s`` after ``last_tick``, or sooner when a
    staleness threshold of the feed (``thresholds``) or a failsafe timer falls due (``origin``: receiver
    time of loop time 0)."""
    deadline = last_tick + settings.watchdog_s
    s = settings.supervision.safety
    candidates = list(thresholds)
    if safety is not None:
        if safety.violation_since is not None:
            candidates.append(origin + safety.violation_since + s.violation_land_s)
        if safety.clear_since is not None and safety.mode in ("hold", "land"):
            candidates.append(origin + safety.clear_since + s.resume_after_s)
        if safety.link_lost_since is not None:
            candidates.append(origin + safety.link_lost_since + s.link_land_s)
    for c in candidates:
        c += 5e-4
        if last_tick < c < deadline:
            deadline = c
    return deadline


def state_message(tick: StationTick, controller: str, counters: dict[str, Any]) -> dict[str, Any]:
    """The ``state`` message of ``tick`` (docs/interfaces.md section 4; non-finite numbers become null)."""
    est = tick.estimates
    return {
        "t": tick.cmd.t,
        "t_flight": tick.t,
        "mode": tick.output.mode,
        "reason": tick.output.reason,
        "mocap_seq": tick.cmd.mocap_seq,
        "cmd_seq": tick.cmd.seq,
        "q": list(tick.meas.q),
        "dq": list(tick.meas.dq),
        "target": list(tick.target),
        "force": list(tick.cmd.force),
        "attitude": list(tick.cmd.q),
        "thrust": tick.cmd.thrust,
        "estimates": {
            "mp_hat": est.m_p_hat,
            "cx_hat": est.c_x_hat,
            "cy_hat": est.c_y_hat,
            "cz_hat": est.c_z_hat,
        },
        "gains": as_dict(tick.gains),
        "mocap_age": tick.mocap_age,
        "cable_length": tick.cable_length,
        "cable_length_ok": tick.cable_length_ok,
        "cable_slack": tick.cable_slack,
        "controller": controller,
        "counters": counters,
    }


def barrier_warnings(meas: Measurement, target: Vec3, gains: Gains) -> list[str]:
    """One line per axis on which the start lies outside the overshoot barrier (eq 17: ``|e(0)| < eps``)."""
    lines = []
    for i, (axis, eps) in enumerate(zip("xyz", (gains.eps_x, gains.eps_y, gains.eps_z), strict=True)):
        err = abs(meas.q[i] - target[i])
        if err >= eps:
            lines.append(
                f"start outside the barrier: |e_{axis}(0)| = {err:.3f} m >= eps_{axis} = {eps:g} m (eq 17)"
            )
    return lines


def cable_length_line(length: float, ok: bool, configured: float, tolerance: float) -> str:
    """The operator's line when the measured cable ``length`` (m) leaves (``ok`` False) or re-enters the
    ``tolerance`` (fraction) band about the ``configured`` ``l`` (m)."""
    if ok:
        return f"measured cable length {length:.3f} m agrees with l = {configured:.3f} m again"
    return (
        f"measured cable length {length:.3f} m differs from the configured l = {configured:.3f} m by more "
        f"than {100 * tolerance:.0f} %"
    )


def warm_kernels(controller: Any, loop: LoopState) -> None:
    """Run the law and one supervised tick once on a throwaway state, results discarded.

    The compiled kernels load (or compile) on their first call, which takes seconds in a new process: done
    here, before any mocap arrives, so the first samples of a flight are not answered late (stale, ``hold``).
    """
    meas = Measurement(q=(*loop.target, 0.0, 0.0), dq=(0.0, 0.0, 0.0, 0.0, 0.0))
    controller.step(controller.initial_state(), meas, loop.target, loop.gains, 1e-3)
    loop_step(controller, loop, LoopInput(0.0, meas), 1e-3)
    # The steady tick's kernel too (app.station.steady): on a fresh clone it compiles for seconds, and its
    # first call is the flight's first tracking tick.
    law = steady_law(controller, loop, None)
    if law is not None:
        steady_tick(law.record, meas.q, meas.dq, 0.0, 0.0, adaptive_estimates(loop), 1e-3, np.zeros(N_OUT))


def mission_events(
    mode_before: str, out: LoopOutput, exempt_before: bool
) -> list[tuple[str, dict[str, Any]]]:
    """The events of a mission's tick: a ``phase`` change (from the mode before it, with its reason and
    leg), and a ``swing_failsafe`` change (whether the swing limit is judged: not while the payload rests
    on the floor on a slack cable)."""
    events: list[tuple[str, dict[str, Any]]] = []
    if out.phase_reason:
        events.append(
            ("phase", {"from": mode_before, "to": out.mode, "reason": out.phase_reason, "leg": out.leg})
        )
    if out.swing_exempt != exempt_before:
        why = (
            "payload on the floor, cable slack" if out.swing_exempt else "payload off the floor or cable taut"
        )
        events.append(("swing_failsafe", {"judged": not out.swing_exempt, "reason": why}))
    return events


#: The longest a station's landing at the end of a live flight may take (s) before ``run`` returns anyway.
END_LAND_S = 60.0


def flight_end(
    t: float, t_loop: float, duration: float | None, loop: LoopState, on_end: str, ended_at: float | None
) -> tuple[bool, float | None, str | None]:
    """Whether a station's ``run`` ends at flight time ``t`` (s; loop time ``t_loop``, the phases' clock):
    ``(over, ended_at, action)``.

    A mission back on the ground ends a second later. Once ``duration`` s have passed (or a mission's last
    leg was held), ``on_end`` (``[live] on_end``) decides: ``none`` ends at once, ``hold`` never (the last
    target is held until the operator stops the station), ``land`` (the default) starts the station's own
    landing (``action``: ``setdown`` while a mission's legs fly, the set-down and landing of its phases;
    else ``land``, the closed-loop land) and ends once it has touched down (or ``END_LAND_S`` later).
    ``ended_at``: the flight time the end began (None before), carried by the caller between calls."""
    phases = loop.phases
    if phases is not None and phases.done and phases.phase == "ground":
        return t_loop - phases.since >= 1.0, t if ended_at is None else ended_at, None
    if not ((duration is not None and t >= duration) or (phases is not None and phases.done)):
        return False, ended_at, None
    if on_end != "land":
        return on_end == "none", ended_at, None
    if ended_at is None:
        legs = phases is not None and phases.phase == "track" and loop.mode in ("track", "degraded")
        return False, t, "setdown" if legs else "land"
    return loop.landed or loop.mode == "kill" or t - ended_at >= END_LAND_S, ended_at, None


def first_sample_lines(meas: Measurement, target: Vec3, gains: Gains, sc: Scenario) -> list[tuple[int, str]]:
    """The log lines (level, text) of a station's first mocap sample: where the vehicle is and the target,
    and, for one step to the target under the error barrier, a start outside the barrier (a mission's legs
    were checked by ``core.mission.validate_mission``)."""
    q = meas.q
    lines = [
        (
            logging.INFO,
            f"first mocap: quadrotor at ({q[0]:.3f}, {q[1]:.3f}, {q[2]:.3f}) m; "
            f"target ({target[0]:.3f}, {target[1]:.3f}, {target[2]:.3f}) m",
        )
    ]
    if sc.barrier == "error" and sc.mission is None:
        lines += [(logging.WARNING, line) for line in barrier_warnings(meas, target, gains)]
    return lines
