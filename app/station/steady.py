"""The station's steady tick: the command of a tracking tick from one compiled call, the values after it.

``core.kernels.steady_tick`` computes what ``core.loop.loop_step`` computes for a tick in which the loop
tracks and goes on tracking with every failsafe timer still; the station sends the command first and only
then builds the frozen values the rest of the station reads (``LoopInput``, ``LoopOutput``, the new
``LoopState``, the ``Command``). A tick is steady when the state after the last tick (``steady_state``) is one
and the inputs of this one keep it so (the kernel says); any other tick is ``loop_step``'s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.station.feed import Feed
from core.controllers.adaptive import AdaptiveController, AdaptiveState
from core.controllers.base import ControlOutput, Measurement
from core.controllers.lqr import LQRController
from core.kernels import steady_tick as k
from core.kernels.jit import FastCall
from core.kernels.layout import gain_record
from core.loop import LoopInput, LoopOutput, LoopState
from transports.codec import Command, encode_cmd_values

Vec5 = tuple[float, float, float, float, float]

_ZERO5 = (0.0, 0.0, 0.0, 0.0, 0.0)
_NO_EST = (0.0, 0.0, 0.0, 0.0)
steady_tick = FastCall(
    k.steady_tick, np.zeros(k.N_STEADY), _ZERO5, _ZERO5, 0.0, 0.0, _NO_EST, 0.0, np.zeros(k.N_OUT)
)


@dataclass(frozen=True, slots=True)
class SteadyLaw:
    """The record of ``core.kernels.steady_tick`` for one controller and loop state (gains, target,
    configuration), and the values it was built from (compared by identity: any change builds a new one)."""

    record: np.ndarray
    controller: object
    gains: object
    target: object
    config: object


def steady_law(controller: object, loop: LoopState, last: SteadyLaw | None) -> SteadyLaw | None:
    """The record for ``controller`` and ``loop`` (``last`` if it still is), or None where the kernel does
    not apply (an unsupervised loop, another law, limits or a yaw under which the command is the level hover)."""
    cfg = loop.config
    if (
        last is not None
        and last.controller is controller
        and last.gains is loop.gains
        and last.target is loop.target
        and last.config is cfg
    ):
        return last
    if cfg is None:
        return None
    lim, s = cfg.limits, cfg.safety
    u_max = min(1.0, max(0.0, lim.max_thrust)) if math.isfinite(lim.max_thrust) else 0.0
    weight = lim.total_mass * lim.g
    usable = math.isfinite(weight) and weight > 0.0 and 0.0 < lim.hover_thrust < 1.0 and u_max > 0.0
    if not usable or not math.isfinite(cfg.yaw) or not math.isfinite(lim.max_tilt_rad):
        return None
    r = np.zeros(k.N_STEADY)
    if isinstance(controller, AdaptiveController):
        r[k.K_LAW], r[k.K_M_Q], r[k.K_G] = k.LAW_ADAPTIVE, controller.m_q, controller.g
        r[k.K_LITERAL] = 1.0 if controller.barrier != "error" else 0.0
        r[k.K_BARRIER_IN_Z] = 1.0 if controller.barrier_in_z else 0.0
    elif isinstance(controller, LQRController):
        r[k.K_LAW], r[k.K_LQR_WEIGHT] = k.LAW_LQR, controller.weight
        r[k.K_LQR_K : k.K_LQR_K + len(controller.k_flat)] = controller.k_flat
    else:
        return None
    r[k.K_STALE_HOLD], r[k.K_STALE_LAND] = s.stale_hold_s, s.stale_land_s
    r[k.K_SWING_LIMIT], r[k.K_PAYLOAD_STALE] = s.swing_limit_rad, s.payload_stale_s
    r[k.K_GEO_MIN : k.K_GEO_MIN + 3], r[k.K_GEO_MAX : k.K_GEO_MAX + 3] = s.geofence_min, s.geofence_max
    r[k.K_TARGET : k.K_TARGET + 3] = loop.target
    r[k.K_GAINS : k.K_GAINS + 19] = gain_record(loop.gains)
    # core.command.limit_force and core.attitude.force_to_attitude_thrust, their constants computed once.
    r[k.K_TILT_MAX], r[k.K_FORCE_MAX], r[k.K_YAW] = lim.max_tilt_rad, lim.max_force, cfg.yaw
    r[k.K_ATTITUDE_TILT] = min(max(lim.max_tilt_rad, math.radians(1.0)), math.radians(80.0))
    r[k.K_THRUST_MAX] = weight * u_max / lim.hover_thrust
    r[k.K_HOVER_THRUST], r[k.K_U_MAX], r[k.K_WEIGHT] = lim.hover_thrust, u_max, weight
    return SteadyLaw(r, controller, loop.gains, loop.target, cfg)


def steady_state(loop: LoopState) -> bool:
    """The loop tracks with no failsafe timer running: ``core.safety`` keeps such a state as it is for as
    long as the inputs call for ``track``."""
    s = loop.safety
    return (
        s is not None
        and loop.mode == "track"
        and s.mode == "track"
        and not s.violating
        and s.violation_since is None
        and s.clear_since is not None
        and s.link_lost_since is None
        and not s.operator_land
        and loop.hold_point is None
        and not loop.landed
        and loop.phases is None  # a mission's phases and legs change with time: every tick is loop_step's
    )


def adaptive_estimates(loop: LoopState) -> tuple[float, float, float, float]:
    """The law's estimates as the kernel takes them (zeros for a law without any)."""
    cs = loop.controller_state
    if isinstance(cs, AdaptiveState):
        return cs.m_p_hat, cs.c_x_hat, cs.c_y_hat, cs.c_z_hat
    return _NO_EST


def steady_values(
    controller: Any,
    loop: LoopState,
    out: list[float],
    tick: tuple[float, int, int | None, Vec5, Vec5, float, float],
) -> tuple[LoopInput, LoopOutput, LoopState, Command]:
    """The values of a steady tick whose kernel output is ``out`` (``O_*``, as a list), built after its
    command went out; ``tick`` is (loop t s, cmd seq, mocap seq, q, dq, mocap age s, payload age s)."""
    t, seq, mocap_seq, q, dq, mocap_age, payload_age = tick
    force = (out[k.O_FORCE], out[k.O_FORCE + 1], out[k.O_FORCE + 2])
    attitude = (out[k.O_ATTITUDE], out[k.O_ATTITUDE + 1], out[k.O_ATTITUDE + 2], out[k.O_ATTITUDE + 3])
    thrust = out[k.O_THRUST]
    cs = loop.controller_state
    estimates = controller.estimates(cs)  # before the step, as loop_step
    if isinstance(cs, AdaptiveState):
        e = k.O_EST
        cs = AdaptiveState(out[e], out[e + 1], out[e + 2], out[e + 3])
    inp = LoopInput(t=t, meas=Measurement(q=q, dq=dq), mocap_age=mocap_age, payload_age=payload_age)
    safety = loop.safety
    reason = safety.reason if safety is not None else ""
    output = LoopOutput(
        force=force,
        mode="track",
        control=ControlOutput(force=force, estimates=estimates),
        attitude=attitude,
        thrust=thrust,
        reason=reason,
    )
    new_loop = LoopState(cs, loop.gains, loop.target, "track", loop.config, safety, None, False)
    return inp, output, new_loop, Command(t, seq, mocap_seq, "track", force, attitude, thrust)


class SteadyTicks:
    """The station's steady ticks: the kernel's record for the current law (``law``), the loop state after
    which the next tick may be steady (``loop``, None if it may not), the kernel's output buffer and the
    number of ticks it flew (``ticks``). Used by the thread that owns the loop state, like the rest of the
    station's tick."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.ticks = 0
        self.law: SteadyLaw | None = None
        self.loop: LoopState | None = None
        self._out = np.zeros(k.N_OUT)

    def note(self, controller: object, loop: LoopState) -> None:
        """After a tick that left ``loop``: whether the next tick may be steady, with the record it needs."""
        law = steady_law(controller, loop, self.law) if self.enabled else None
        self.law = law
        self.loop = loop if law is not None and steady_state(loop) else None

    def tick(
        self,
        feed: Feed,
        controller: object,
        loop: LoopState,
        times: tuple[float, float, float],
        seqs: tuple[int | None, int],
        publish_cmd: Callable[[bytes], None] | None,
    ) -> tuple[LoopInput, LoopOutput, LoopState, Command] | None:
        """The tick of ``loop`` at ``times`` = (receiver now s, loop t s, dt s) if it is a steady one, its
        command (``seqs`` = its mocap seq and its own) sent through ``publish_cmd`` before any value is built; None (nothing sent) if it is not."""
        law = self.law
        now, t_loop, dt = times
        mocap_seq, seq = seqs
        seen, q, dq = feed.measured(now)
        if not seen or law is None:
            return None
        mocap_age, payload_age = now - feed.last_quad, now - feed.last_payload
        buf = self._out
        if not steady_tick(law.record, q, dq, mocap_age, payload_age, adaptive_estimates(loop), dt, buf):
            return None
        v = buf.tolist()
        self.ticks += 1
        if publish_cmd is not None:
            force, att = (v[0], v[1], v[2]), (v[3], v[4], v[5], v[6])
            publish_cmd(encode_cmd_values(t_loop, seq, mocap_seq, "track", force, att, v[7]))
        return steady_values(controller, loop, v, (t_loop, seq, mocap_seq, q, dq, mocap_age, payload_age))
