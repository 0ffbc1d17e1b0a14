"""One control tick as a pure function, shared by the simulated and the live loop.

The drivers in ``app/`` decide where the measurement comes from (the simulated plant, or mocap over zenoh)
and where the force goes; everything in between (mode logic, the control law, the command) is here, so the
same code flies in both. Positions in m (world frame, z up), angles in rad, forces in N, times in s.

Without a ``LoopConfig`` in the state (the simulated flights of ``app/flight.py``) a tick is the control law
alone in the mode carried by the state. With one (live mode), every tick also runs the failsafes of
``core/safety.py`` on the ages and operator actions in ``LoopInput``, computes the force of the mode it
decided (``track``: the law; ``degraded``: the law with the swing terms off; ``hold``: level, hover thrust for
the estimated total mass; ``land``: level, thrust below hover; ``kill`` and ``idle``: zero), limits it to what
the vehicle can produce and derives the attitude quaternion and normalised thrust from it. The command is
finite whatever the inputs: a law that returns NaN or infinity gives the hold force.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from core.attitude import DEFAULT_TILT_MAX
from core.command import CommandLimits, Quat, force_to_attitude_thrust, limit_force
from core.controllers.base import Controller, ControlOutput, Measurement, Vec3
from core.params import Gains
from core.safety import SafetyConfig, SafetyInputs, SafetyState, Transition, safety_step


@dataclass(frozen=True, slots=True)
class LoopConfig:
    """The live-mode supervision of a loop.

    ``m_q`` (kg) and ``g`` (m/s^2) as known to the controller; ``m_p_nominal`` (kg) the configured payload
    mass, used for the hold thrust when the law has no (finite, plausible) estimate of its own;
    ``m_p_max`` (kg) caps that estimate; ``land_fraction``: the land thrust as a fraction of the hover thrust;
    ``yaw``: the heading setpoint (rad). ``limits`` map forces to normalised thrust.
    """

    m_q: float
    g: float
    m_p_nominal: float
    limits: CommandLimits
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    m_p_max: float = 5.0
    land_fraction: float = 0.9
    yaw: float = 0.0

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
    ``safety`` are set in live mode (see the module docstring).
    """

    controller_state: Any
    gains: Gains
    target: Vec3
    mode: str = "track"
    config: LoopConfig | None = None
    safety: SafetyState | None = None


@dataclass(frozen=True, slots=True)
class LoopInput:
    """What arrives for one tick: loop time ``t`` (s) and the measurement the controller acts on.

    Live mode also reads: ``mocap_age`` / ``payload_age``, the time since the last accepted sample with the
    quadrotor / payload tracked (s, ``inf`` if never); ``kill`` / ``confirm``, operator actions this tick;
    ``autopilot_ok``, the autopilot link is up (True without one; see ``core.safety`` for what a loss does).
    """

    t: float
    meas: Measurement
    mocap_age: float = 0.0
    payload_age: float = 0.0
    kill: bool = False
    confirm: bool = False
    autopilot_ok: bool = True


@dataclass(frozen=True, slots=True)
class LoopOutput:
    """The commanded world force (N), the mode it was computed in and the controller's full output.

    In live mode also the attitude setpoint ``attitude`` (``[w, x, y, z]``, FLU body to world), the
    normalised thrust ``thrust`` (0-1), the mode ``transition`` of this tick (or None), the reason for the
    mode, and ``sanitized`` when the law's force was not finite and the hold force replaced it.
    """

    force: Vec3
    mode: str
    control: ControlOutput
    attitude: Quat | None = None
    thrust: float | None = None
    transition: Transition | None = None
    reason: str = ""
    sanitized: bool = False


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
    )
    safety, transition = safety_step(safety, sin, cfg.safety)
    mode = safety.mode
    cstate = state.controller_state
    estimates = controller.estimates(cstate)
    weight = hover_weight(cfg, estimates.m_p_hat)
    sanitized = False
    if mode in ("track", "degraded"):
        meas = inp.meas if mode == "track" else without_swing(inp.meas)
        step_dt = dt if math.isfinite(dt) and dt > 0.0 else 0.0
        out, new_cstate = controller.step(cstate, meas, state.target, state.gains, step_dt)
        raw = out.force
        if _finite(raw):
            cstate = new_cstate
        else:
            raw, sanitized = (0.0, 0.0, weight), True
    elif mode == "hold":
        raw = (0.0, 0.0, weight)
    elif mode == "land":
        raw = (0.0, 0.0, cfg.land_fraction * weight)
    else:  # idle, kill
        raw = (0.0, 0.0, 0.0)
    force = limit_force(raw, cfg.limits)
    lim = cfg.limits
    attitude, thrust = force_to_attitude_thrust(
        force, cfg.yaw, lim.total_mass, lim.g, lim.hover_thrust, lim.max_tilt_rad, lim.max_thrust
    )
    control = ControlOutput(force=force, estimates=estimates)
    new_state = LoopState(cstate, state.gains, state.target, mode, cfg, safety)
    output = LoopOutput(
        force=force,
        mode=mode,
        control=control,
        attitude=attitude,
        thrust=thrust,
        transition=transition,
        reason=safety.reason,
        sanitized=sanitized,
    )
    return output, new_state
