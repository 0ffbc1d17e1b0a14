"""One control tick as a pure function, shared by the simulated and the live loop.

The drivers in ``app/`` decide where the measurement comes from (the simulated plant, or mocap over zenoh)
and where the force goes; everything in between (mode logic, the control law, the command) is here, so the
same code flies in both. Positions in m (world frame, z up), angles in rad, forces in N, times in s.

Without a ``LoopConfig`` in the state (the simulated flights of ``app/sim/headless.py``) a tick is the control law
alone in the mode carried by the state. With one (live mode), every tick also runs the failsafes of
``core/safety.py`` on the ages and operator actions in ``LoopInput``, computes the force of the mode it
decided, limits it to what the vehicle can produce and derives the attitude quaternion and normalised thrust
from it. The forces of the modes:

* ``track``: the law; ``degraded``: the law with the swing terms off; ``kill`` and ``idle``: zero.
* ``hold`` and ``land`` while the position is known (mocap fresh, estimate finite): a conservative position
  law (``hold_force``) about the position where the vehicle was when hold or land began, with a swing-damping
  term; in ``land`` its height setpoint descends at ``land_speed`` (m/s) at most to ``ground_z``, then the
  thrust is cut (``landed``). With stale mocap (or no finite estimate) both are open loop: level attitude,
  hover thrust (``hold``) or ``land_fraction`` of it (``land``). Both weigh the heavier of the estimated and
  the configured payload.

With a mission (``LoopConfig.mission``, ``core.mission``) the flight goes through the phases of
``core.phases`` while the failsafes allow (``track`` or ``degraded``): the phase is the tick's mode, the
legs are flown by the law with the leg's target and gains, the other phases by ``core.phases.phase_force``.
On the floor (``ground``) the thrust stays zero whatever the failsafes demand (stale mocap on the floor stays
on the floor); in the air a failsafe's hold and land act as without a mission, and the phases go on from
where the vehicle is when the failsafes clear. While the payload rests on the floor on a slack cable, the
swing limit is not judged (``LoopOutput.swing_exempt``).

The command is finite whatever the inputs: a law that returns NaN or infinity gives the hold force.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from core.attitude import DEFAULT_TILT_MAX
from core.command import CommandLimits, Quat, force_to_attitude_thrust, limit_force
from core.controllers.base import Controller, ControlOutput, Measurement, Vec3
from core.mission import Leg, Mission, leg_gains
from core.params import Gains
from core.phases import (
    NAN3,
    Observation,
    PhaseConfig,
    PhaseState,
    current_leg,
    initial_phase_state,
    payload_resting,
    phase_force,
    phase_step,
)
from core.safety import SafetyConfig, SafetyInputs, SafetyState, Transition, safety_step


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """The live-mode supervision of a loop.

    ``m_q`` (kg) and ``g`` (m/s^2) as known to the controller; ``m_p_nominal`` (kg) the configured payload
    mass, used for the hold thrust when the law has no (finite, plausible) estimate of its own;
    ``m_p_max`` (kg) caps that estimate; ``land_fraction``: the open-loop land thrust as a fraction of the
    hover thrust; ``yaw``: the heading setpoint (rad). ``limits`` map forces to normalised thrust.
    Closed-loop hold and land (``hold_force``): ``ground_z`` (m, world z) where the descent ends and the
    thrust is cut, ``land_speed`` (m/s) the fastest descent, ``hold_kp`` (1/s^2) and ``hold_kd`` (1/s) the
    position law per unit of total mass, ``swing_damping`` (1/s) the gain of the swing-damping term,
    ``cable_length`` (m) the configured ``l``. ``mission`` and ``phases``: a flight in legs and phases
    (``core.mission``, ``core.phases``), None for one step to the target.
    """

    m_q: float
    g: float
    m_p_nominal: float
    limits: CommandLimits
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    m_p_max: float = 5.0
    land_fraction: float = 0.9
    yaw: float = 0.0
    ground_z: float = -2.0
    land_speed: float = 0.3
    hold_kp: float = 2.0
    hold_kd: float = 3.0
    swing_damping: float = 0.5
    cable_length: float = 1.0
    mission: Mission | None = None
    phases: PhaseConfig | None = None

    @staticmethod
    def for_plant(
        m_q: float,
        m_p: float,
        g: float,
        safety: SafetyConfig | None = None,
        hover_thrust: float = 0.5,
        max_tilt_rad: float = DEFAULT_TILT_MAX,
        **kw: Any,
    ) -> LoopConfig:
        """A config whose thrust normalisation holds ``m_q + m_p`` kg at ``hover_thrust``."""
        limits = CommandLimits(
            total_mass=m_q + m_p, g=g, hover_thrust=hover_thrust, max_tilt_rad=max_tilt_rad
        )
        return LoopConfig(
            m_q=m_q,
            g=g,
            m_p_nominal=m_p,
            limits=limits,
            safety=safety if safety is not None else SafetyConfig(),
            **kw,
        )


@dataclass(frozen=True, slots=True)
class LoopState:
    """Everything the loop carries from one tick to the next.

    ``controller_state`` is the law's own state (adaptive estimates, or None for the LQR); ``gains`` and
    ``target`` are the values in force; ``mode`` is one of ``core.log_schema.MODES``. ``config`` and
    ``safety`` are set in live mode (see the module docstring). ``hold_point`` (m, world) is the setpoint of
    a closed-loop hold or land (its z descends in land), None otherwise; ``landed``: land touched down;
    ``phases``: where a mission is (``core.phases.PhaseState``), None without one.
    """

    controller_state: Any
    gains: Gains
    target: Vec3
    mode: str = "track"
    config: LoopConfig | None = None
    safety: SafetyState | None = None
    hold_point: Vec3 | None = None
    landed: bool = False
    phases: PhaseState | None = None


@dataclass(frozen=True, slots=True)
class LoopInput:
    """What arrives for one tick: loop time ``t`` (s) and the measurement the controller acts on.

    Live mode also reads: ``mocap_age`` / ``payload_age``, the time since the last accepted sample with the
    quadrotor / payload tracked (s, ``inf`` if never); ``kill`` / ``confirm`` / ``land``, operator actions
    this tick;
    ``autopilot_ok``, the autopilot link is up (True without one; see ``core.safety`` for what a loss does);
    ``payload``, the payload's measured position (m, world; NaN when not tracked: the phases of a mission
    read it); ``takeoff``, the operator's *Take off* this tick; ``legs``, the operator's new legs (*Go to*,
    *Step test*) and ``setdown``, *Set down and land* (``core.phases.phase_step``).
    """

    t: float
    meas: Measurement
    mocap_age: float = 0.0
    payload_age: float = 0.0
    kill: bool = False
    confirm: bool = False
    autopilot_ok: bool = True
    land: bool = False
    payload: Vec3 = NAN3
    takeoff: bool = False
    legs: tuple[Leg, ...] | None = None
    setdown: bool = False


@dataclass(frozen=True, slots=True)
class LoopOutput:
    """The commanded world force (N), the mode it was computed in and the controller's full output.

    In live mode also the attitude setpoint ``attitude`` (``[w, x, y, z]``, FLU body to world), the
    normalised thrust ``thrust`` (0-1), the mode ``transition`` of this tick (or None), the reason for the
    mode, and ``sanitized`` when the law's force was not finite and the hold force replaced it. With a
    mission: the ``leg`` flown (1-based, 0: none), the reason of a phase change this tick (``phase_reason``,
    empty otherwise) and ``swing_exempt`` (the swing limit not judged: the payload rests on the floor).
    """

    force: Vec3
    mode: str
    control: ControlOutput
    attitude: Quat | None = None
    thrust: float | None = None
    transition: Transition | None = None
    reason: str = ""
    sanitized: bool = False
    leg: int = 0
    phase_reason: str = ""
    swing_exempt: bool = False


def initial_loop_state(
    controller: Controller[Any],
    gains: Gains,
    target: Vec3,
    mode: str = "track",
    config: LoopConfig | None = None,
) -> LoopState:
    """The state at the start of a flight; with ``config`` (live mode) it starts ``idle``."""
    if config is None:
        return LoopState(controller_state=controller.initial_state(), gains=gains, target=target, mode=mode)
    return LoopState(
        controller_state=controller.initial_state(),
        gains=gains,
        target=target,
        mode="idle",
        config=config,
        safety=SafetyState(),
        phases=initial_phase_state(config.mission) if config.mission is not None else None,
    )


def _finite(values: tuple[float, ...]) -> bool:
    return all(map(math.isfinite, values))


def hover_weight(config: LoopConfig, m_p_hat: float) -> float:
    """``(m_q + m_p_hat) g`` in N with the estimate clipped to ``[0, m_p_max]`` (nominal if not finite)."""
    m_p = m_p_hat if math.isfinite(m_p_hat) else config.m_p_nominal
    m_p = min(max(m_p, 0.0), config.m_p_max)
    return (config.m_q + m_p) * config.g


def without_swing(meas: Measurement) -> Measurement:
    """``meas`` with the swing angles and rates set to zero (the controller's swing terms off)."""
    q, dq = meas.q, meas.dq
    return Measurement(q=(q[0], q[1], q[2], 0.0, 0.0), dq=(dq[0], dq[1], dq[2], 0.0, 0.0))


def loop_step(
    controller: Controller[Any], state: LoopState, inp: LoopInput, dt: float
) -> tuple[LoopOutput, LoopState]:
    """One tick: the control law on ``inp.meas`` with the gains and target in ``state``."""
    cfg = state.config
    if cfg is None or state.safety is None:
        out, cstate = controller.step(state.controller_state, inp.meas, state.target, state.gains, dt)
        new_state = dataclasses.replace(state, controller_state=cstate)
        return LoopOutput(force=out.force, mode=state.mode, control=out), new_state
    return _supervised_step(controller, state, cfg, state.safety, inp, dt)


def _supervised_step(
    controller: Controller[Any],
    state: LoopState,
    cfg: LoopConfig,
    safety: SafetyState,
    inp: LoopInput,
    dt: float,
) -> tuple[LoopOutput, LoopState]:
    q, dq = inp.meas.q, inp.meas.dq
    estimate_ok = _finite(q) and _finite(dq)
    phases, pcfg, mission = state.phases, cfg.phases, cfg.mission
    obs: Observation | None = None
    exempt = False
    if phases is not None and pcfg is not None and estimate_ok:
        obs = Observation(
            inp.t, (q[0], q[1], q[2]), (dq[0], dq[1], dq[2]), (q[3], q[4]), (dq[3], dq[4]), inp.payload,
            phases.force_z,
        )  # fmt: skip
        exempt = payload_resting(obs, pcfg)
    sin = SafetyInputs(
        t=inp.t,
        mocap_age=inp.mocap_age,
        payload_age=inp.payload_age,
        position=(q[0], q[1], q[2]) if estimate_ok else (0.0, 0.0, 0.0),
        swing=(q[3], q[4]) if estimate_ok else (0.0, 0.0),
        estimate_ok=estimate_ok,
        kill=inp.kill,
        confirm=inp.confirm,
        autopilot_ok=inp.autopilot_ok,
        land=inp.land,
        swing_exempt=exempt,
    )
    safety, transition = safety_step(safety, sin, cfg.safety)
    mode = safety.mode
    cstate = state.controller_state
    estimates = controller.estimates(cstate)
    weight = hover_weight(cfg, estimates.m_p_hat)
    sanitized = False
    raw: Vec3 = (0.0, 0.0, 0.0)
    gains, target = state.gains, state.target
    law_mode = mode in ("track", "degraded")
    phase_reason, leg = "", 0
    if phases is not None and mission is not None and pcfg is not None:
        if law_mode and obs is not None:
            resumed = state.mode in ("hold", "land")
            phases, cmd = phase_step(
                mission, pcfg, phases, obs, dt, takeoff=inp.takeoff, resumed=resumed, legs=inp.legs,
                setdown=inp.setdown,
            )  # fmt: skip
            phase_reason, leg, target = cmd.reason, cmd.leg, cmd.setpoint
            if cmd.leg_started:
                leg_now = current_leg(mission, phases)
                gains = leg_gains(gains, leg_now) if leg_now is not None else gains
            if cmd.law != "law":  # the phase's own force: no law this tick
                law_mode = False
                mode = cmd.phase
                if cmd.law == "position":
                    raw = phase_force(pcfg, cmd, obs.position, obs.velocity, obs.swing_rate)
        elif phases.phase == "ground" and mode not in ("idle", "kill"):
            mode = "ground"  # on the floor whatever the failsafes demand: zero thrust
        else:
            leg = phases.leg if mode in ("track", "degraded") else 0
    if law_mode:
        meas = inp.meas if mode == "track" else without_swing(inp.meas)
        step_dt = dt if math.isfinite(dt) and dt > 0.0 else 0.0
        out, new_cstate = controller.step(cstate, meas, target, gains, step_dt)
        raw = out.force
        if _finite(raw):
            cstate = new_cstate
        else:
            raw, sanitized = (0.0, 0.0, weight), True
    hold_point, landed = state.hold_point, state.landed
    if mode in ("hold", "land"):
        # The heavier of the estimate and the configured payload: an early, low estimate (the adaptive one
        # converges over tens of seconds) must not sink the vehicle, least of all open loop.
        held = max(weight, hover_weight(cfg, cfg.m_p_nominal))
        if estimate_ok and inp.mocap_age <= cfg.safety.stale_hold_s:  # the position is known
            if hold_point is None:  # where the vehicle is when hold or land begins
                hold_point, landed = (q[0], q[1], q[2]), False
            if mode == "land":
                hold_point, landed = land_setpoint(hold_point, (q[0], q[1], q[2]), dq[2], landed, cfg, dt)
            raw = (0.0, 0.0, 0.0) if landed else hold_force(cfg, inp.meas, hold_point, held, mode == "land")
        else:  # open loop: level, the hover thrust or the land's fraction of it
            open_loop = held if mode == "hold" else cfg.land_fraction * held
            raw = (0.0, 0.0, 0.0 if landed else open_loop)
    else:  # track, degraded (the law's force), a phase's, idle, kill, ground (zero): no hold setpoint
        hold_point, landed = None, False
    force = limit_force(raw, cfg.limits)
    lim = cfg.limits
    attitude, thrust = force_to_attitude_thrust(
        force, cfg.yaw, lim.total_mass, lim.g, lim.hover_thrust, lim.max_tilt_rad, lim.max_thrust
    )
    control = ControlOutput(force=force, estimates=estimates)
    if phases is not None:
        phases = dataclasses.replace(phases, force_z=force[2])
    new_state = LoopState(cstate, gains, target, mode, cfg, safety, hold_point, landed, phases)
    output = LoopOutput(
        force=force,
        mode=mode,
        control=control,
        attitude=attitude,
        thrust=thrust,
        transition=transition,
        reason=safety.reason,
        sanitized=sanitized,
        leg=leg,
        phase_reason=phase_reason,
        swing_exempt=exempt,
    )
    return output, new_state


def land_setpoint(
    setpoint: Vec3, position: Vec3, dz: float, landed: bool, cfg: LoopConfig, dt: float
) -> tuple[Vec3, bool]:
    """The land setpoint one tick of ``dt`` s later and whether the vehicle has touched down.

    The height setpoint (m, world z) moves down by ``land_speed * dt`` per tick, never below ``ground_z``
    (the descent itself is a velocity law, ``hold_force``; the setpoint tells a stalled descent). Touch-down:
    the vehicle is within 5 cm of the ground, or the setpoint is 25 cm below a vehicle that no longer
    descends (``|dz| < 5 cm/s``: it stands on a floor above ``ground_z``).
    """
    if landed:
        return setpoint, True
    step = cfg.land_speed * (dt if math.isfinite(dt) and dt > 0.0 else 0.0)
    z_sp = max(cfg.ground_z, setpoint[2] - step)
    z = position[2]
    down = z - cfg.ground_z <= 0.05 or (z - z_sp >= 0.25 and abs(dz) < 0.05)
    return (setpoint[0], setpoint[1], z_sp), down


def hold_force(cfg: LoopConfig, meas: Measurement, setpoint: Vec3, weight: float, descending: bool) -> Vec3:
    """The force (N, world) of a closed-loop hold about ``setpoint`` (m, world), or of a land.

    Hold: ``m a = m (kp (p_sp - p) - kd v) + weight`` with ``m = weight / g``. Land (``descending``): the
    same horizontally; vertically a velocity law ``a_z = kd (v_down - v_z)`` towards ``v_down = -land_speed``
    (a first-order approach from rest, so the descent never overshoots the limit; no position term, which
    would make it catch up faster). Swing damping: the quadrotor follows the payload's swing velocity relative
    to it (``a += c l dgamma`` horizontally; for a pendulum on a moving point, ``dE/dt = -a l dgamma``, so this
    takes energy out of the swing at any gain ``c > 0``).
    """
    q, dq = meas.q, meas.dq
    m = weight / cfg.g
    kp, kd, c = cfg.hold_kp, cfg.hold_kd, cfg.swing_damping
    length = cfg.cable_length
    ax = kp * (setpoint[0] - q[0]) - kd * dq[0] + c * length * dq[3]
    ay = kp * (setpoint[1] - q[1]) - kd * dq[1] + c * length * dq[4]
    az = kd * (-cfg.land_speed - dq[2]) if descending else kp * (setpoint[2] - q[2]) - kd * dq[2]
    force = (m * ax, m * ay, weight + m * az)
    return force if _finite(force) else (0.0, 0.0, weight)
