"""The failsafe state machine of live mode: inputs and time in, mode out (pure, no clock of its own).

Modes (``core.log_schema.MODES``), from least to most severe:

* ``idle``: no mocap has been seen yet; zero thrust.
* ``track``: the controller flies.
* ``degraded``: the payload is not tracked; position control goes on with the swing terms off.
* ``hold``: mocap older than ``stale_hold_s``, an estimate that is not finite, the swing beyond
  ``swing_limit_rad`` or the quadrotor outside the geofence box: level attitude, hover thrust.
* ``land``: mocap older than ``stale_land_s``, or a swing/geofence violation that lasted ``violation_land_s``:
  level attitude, thrust below hover.
* ``kill``: operator kill: zero thrust. Latched until the operator confirms.

Operator land (``SafetyInputs.land``): ``land`` at once, latched until the operator confirms (or kills);
while the position is known ``core.loop`` flies it as a closed-loop descent.

Autopilot link (``SafetyInputs.autopilot_ok``, fed by the MAVLink link when there is one; always True
without): the link counts as lost after ``core.autopilot.LINK_TIMEOUT`` (2 s) without an autopilot
heartbeat. Lost: ``hold`` at once; still lost ``link_land_s`` (1 s) later: ``land``; back: ``track`` again
by the resume rules below, like stale mocap. The more severe of the mocap and the link demand wins (stale
mocap for ``stale_land_s`` lands whatever the link); in ``idle`` (no mocap seen yet) a lost link changes
nothing (zero thrust already).

Escalation is immediate. Leaving ``hold`` or ``land`` happens once the conditions have been clear for
``resume_after_s`` (``resume="auto"``) or when the operator confirms while they are clear
(``resume="confirm"``). ``track`` and ``degraded`` follow the payload both ways at once.
Times in s (the caller's loop clock), positions in m (world frame, z up), angles in rad.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

Vec3 = tuple[float, float, float]

SEVERITY: dict[str, int] = {"idle": 0, "track": 1, "degraded": 1, "hold": 2, "land": 3, "kill": 4}


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Failsafe thresholds (s, rad, m) and the resume policy."""

    stale_hold_s: float = 0.1
    stale_land_s: float = 1.0
    payload_stale_s: float = 0.1
    swing_limit_rad: float = math.radians(60.0)
    swing_clear_rad: float = math.radians(55.0)
    geofence_min: Vec3 = (-5.0, -5.0, -5.0)
    geofence_max: Vec3 = (5.0, 5.0, 5.0)
    violation_land_s: float = 1.0
    resume: Literal["auto", "confirm"] = "auto"
    resume_after_s: float = 0.2
    link_land_s: float = 1.0


@dataclass(frozen=True, slots=True)
class SafetyInputs:
    """What the failsafes look at in one tick.

    ``t``: loop time (s); ``mocap_age`` / ``payload_age``: time since the last accepted sample with the
    quadrotor / payload tracked (s, ``inf`` if never); ``position`` (m) and ``swing`` (rad) the current
    estimate; ``estimate_ok``: the estimate is finite; ``kill`` / ``confirm``: operator actions this tick;
    ``autopilot_ok``: the autopilot link is up (True where there is no autopilot link); ``swing_exempt``:
    the payload rests on the floor on a slack cable (``core.phases.payload_resting``), so the swing angles
    are not a swing and the swing limit is not judged (every other failsafe still is).
    """

    t: float
    mocap_age: float
    payload_age: float
    position: Vec3 = (0.0, 0.0, 0.0)
    swing: tuple[float, float] = (0.0, 0.0)
    estimate_ok: bool = True
    kill: bool = False
    confirm: bool = False
    autopilot_ok: bool = True
    land: bool = False
    swing_exempt: bool = False


@dataclass(frozen=True, slots=True)
class SafetyState:
    """The mode, when (loop time, s) and why it was entered, and the timers of the resume logic;
    ``link_lost_since``: loop time (s) the autopilot link was first seen lost (None while it is up)."""

    mode: str = "idle"
    since: float = 0.0
    reason: str = "waiting for mocap"
    violation_since: float | None = None
    violating: bool = False
    clear_since: float | None = None
    link_lost_since: float | None = None
    operator_land: bool = False


@dataclass(frozen=True, slots=True)
class Transition:
    """A mode change at loop time ``t`` (s) with a human-readable reason."""

    t: float
    from_mode: str
    to_mode: str
    reason: str


def failsafe_details(tr: Transition, mocap_age: float) -> dict[str, str | float | None]:
    """The details of the log's ``failsafe`` event for ``tr``: the modes, the reason, and ``mocap_age``, the
    age (s) of the last accepted mocap sample that the tick judged (None when none was ever accepted)."""
    age = mocap_age if math.isfinite(mocap_age) else None
    return {"from": tr.from_mode, "to": tr.to_mode, "reason": tr.reason, "mocap_age": age}


def _outside(p: Vec3, lo: Vec3, hi: Vec3) -> bool:
    return any(not (lo[i] <= p[i] <= hi[i]) for i in range(3))


#: The reason for ``track``: the quadrotor and the payload are measured, no limit is violated.
TRACKING = "mocap and payload tracked"


def demanded_mode(
    state: SafetyState, inp: SafetyInputs, cfg: SafetyConfig
) -> tuple[str, str, float | None, bool]:
    """The mode the inputs call for, ignoring the resume rules: ``(mode, reason, violation_since, violating)``."""
    age = inp.mocap_age
    if age == math.inf and state.mode == "idle":
        return "idle", "waiting for mocap", None, False
    if not age <= cfg.stale_land_s:  # also NaN
        return (
            "land",
            f"mocap stale for more than {cfg.stale_land_s:g} s",
            state.violation_since,
            state.violating,
        )
    if age > cfg.stale_hold_s:
        return (
            "hold",
            f"mocap stale for more than {cfg.stale_hold_s * 1000:g} ms",
            state.violation_since,
            state.violating,
        )
    if not inp.estimate_ok:
        return "hold", "estimate not finite", state.violation_since, state.violating
    limit = cfg.swing_clear_rad if state.violating else cfg.swing_limit_rad
    swing = 0.0 if inp.swing_exempt else max(abs(inp.swing[0]), abs(inp.swing[1]))
    why = ""
    if not swing <= limit:
        why = f"swing {math.degrees(swing):.1f} deg beyond {math.degrees(cfg.swing_limit_rad):g} deg"
    elif _outside(inp.position, cfg.geofence_min, cfg.geofence_max):
        why = "outside the geofence"
    if why:
        since = state.violation_since if state.violation_since is not None else inp.t
        if inp.t - since >= cfg.violation_land_s:
            return "land", f"{why} for {cfg.violation_land_s:g} s", since, True
        return "hold", why, since, True
    if inp.payload_age > cfg.payload_stale_s:
        return "degraded", "payload not tracked", None, False
    return "track", TRACKING, None, False


def link_demand(state: SafetyState, inp: SafetyInputs, cfg: SafetyConfig) -> tuple[str, str, float | None]:
    """The mode the autopilot link calls for: ``(mode, reason, link_lost_since)``; ``track`` while it is up."""
    if inp.autopilot_ok:
        return "track", "", None
    since = state.link_lost_since if state.link_lost_since is not None else inp.t
    if inp.t - since >= cfg.link_land_s:
        return "land", f"autopilot link lost for {cfg.link_land_s:g} s", since
    return "hold", "autopilot link lost", since


def safety_step(
    state: SafetyState, inp: SafetyInputs, cfg: SafetyConfig = SafetyConfig()
) -> tuple[SafetyState, Transition | None]:
    """The mode for this tick and the transition that led to it (None when the mode is unchanged)."""
    mode = state.mode
    if inp.kill:
        link_since = (
            None
            if inp.autopilot_ok
            else (state.link_lost_since if state.link_lost_since is not None else inp.t)
        )
        new = SafetyState("kill", inp.t, "operator kill", link_lost_since=link_since)
        return new, None if mode == "kill" else Transition(inp.t, mode, "kill", "operator kill")
    want, reason, vsince, violating = demanded_mode(state, inp, cfg)
    link_mode, link_reason, link_since = link_demand(state, inp, cfg)
    if want != "idle" and SEVERITY[link_mode] > SEVERITY[want]:
        want, reason = link_mode, link_reason
    operator_land = (state.operator_land or inp.land) and not (inp.confirm and state.operator_land)
    if operator_land and mode not in ("idle", "kill") and SEVERITY[want] <= SEVERITY["land"]:
        keep = SafetyState(state.mode, state.since, state.reason, vsince, violating, None, link_since, True)
        if mode == "land" and state.reason == "operator land":
            return keep, None
        return _enter(keep, inp.t, "land", "operator land")
    clear = SEVERITY[want] <= 1
    clear_since = (state.clear_since if state.clear_since is not None else inp.t) if clear else None
    unchanged = (
        not state.operator_land
        and violating == state.violating
        and vsince == state.violation_since
        and clear_since == state.clear_since
        and link_since == state.link_lost_since
    )  # the common tick: no timer moved, so the state itself is kept (no new value built)
    keep = (
        state
        if unchanged
        else SafetyState(state.mode, state.since, state.reason, vsince, violating, clear_since, link_since)
    )
    if state.operator_land and inp.confirm and clear:  # the operator confirmed: resume now
        return _enter(keep, inp.t, want, f"{reason} again (operator confirmed after land)")
    if mode == "kill":
        if inp.confirm and clear:
            return _enter(keep, inp.t, want, "operator confirmed after kill")
        return keep, None
    if want == mode:
        return keep, None
    if mode == "idle":
        # Waiting for the first sample: start tracking at once, but never leave idle for hold or land
        # while mocap has never been seen.
        return _enter(keep, inp.t, want, reason) if want != "idle" else (keep, None)
    if SEVERITY[want] > SEVERITY[mode]:
        return _enter(keep, inp.t, want, reason)
    if mode in ("track", "degraded"):
        return _enter(keep, inp.t, want, reason)
    # In hold or land with something less severe demanded.
    if not clear:
        return keep, None  # land stays land while hold is demanded (the descent goes on)
    if cfg.resume == "auto":
        if clear_since is not None and inp.t - clear_since >= cfg.resume_after_s:
            return _enter(keep, inp.t, want, f"{reason} again (automatic resume)")
        return keep, None
    if inp.confirm:
        return _enter(keep, inp.t, want, f"{reason} again (operator confirmed)")
    return keep, None


def _enter(state: SafetyState, t: float, mode: str, reason: str) -> tuple[SafetyState, Transition]:
    new = dataclasses.replace(state, mode=mode, since=t, reason=reason)
    return new, Transition(t, state.mode, mode, reason)
