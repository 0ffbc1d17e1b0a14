"""The parts of a supervised tick that both of its loops run: the one-flight loop
(``core.kernels.station_flight``) and the loop that flies several flights side by side
(``core.kernels.lockstep``). Inlined, values in and out, so neither loop counts a reference for them.

``law_command`` is the control law's force in the modes that fly it; ``record_checks`` what a recorded tick
adds to the flight's verdict and extremes; ``write_summary`` the summary record (``R_*``) at the end.
Forces in N (world, z up), times in s, angles in rad unless a name says deg.
"""

from __future__ import annotations

import math

import numpy as np

from core.kernels.flight import DEG, SWING_LIMIT_DEG, diverged, tilt_cosine
from core.kernels.jit import inline_kernel
from core.kernels.laws import adaptive_step, lqr_force
from core.kernels.layout import (
    R_LIMIT_FRACTION,
    R_MAX_SWING_DEG,
    R_MAX_TILT_DEG,
    R_MP_HAT_FINAL,
    R_OK,
    R_SANITIZED,
    R_SLACK_FRACTION,
)
from core.kernels.metrics import finish
from core.kernels.supervision import MODE_DEGRADED

Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]
Est4 = tuple[float, float, float, float]
State10 = tuple[float, float, float, float, float, float, float, float, float, float]
#: What ``record_checks`` carries from tick to tick: ``ok``, the ticks with the cable slack and at a limit,
#: the largest swing (deg), when the flight diverged (s, NaN: not yet), the largest tilt of the attitude
#: plant (rad), the smallest cosine of the commanded tilt, the last finite mass estimate (kg).
Checks = tuple[bool, int, int, float, float, float, float, float]


@inline_kernel
def law_command(
    law: bool,
    mode: float,
    raw: Vec3,
    q: Vec5,
    dq: Vec5,
    est: Est4,
    target: Vec3,
    gk: tuple[float, ...],
    lqr_gain: np.ndarray,
    adaptive: bool,
    m_q: float,
    g: float,
    literal: bool,
    in_z: bool,
    weight_lqr: float,
    weight: float,
    tick_dt: float,
) -> tuple[Vec3, Est4, int]:
    """The law's force where ``law`` (track or degraded ``mode``; ``raw`` otherwise), the estimates after its
    step, and 1 if the force was not finite (then the hover ``weight``, N, and the estimates kept)."""
    if not law:
        return raw, est, 0
    law_q, law_dq = q, dq
    if mode == MODE_DEGRADED:  # no payload measurement: the law flies on the position alone
        law_q, law_dq = (q[0], q[1], q[2], 0.0, 0.0), (dq[0], dq[1], dq[2], 0.0, 0.0)
    step_dt = tick_dt if math.isfinite(tick_dt) and tick_dt > 0.0 else 0.0
    if adaptive:
        raw, new_est = adaptive_step(est, law_q, law_dq, target, gk, m_q, g, literal, in_z, step_dt)
    else:
        raw, new_est = lqr_force(law_q, law_dq, target, lqr_gain, weight_lqr), est
    if math.isfinite(raw[0]) and math.isfinite(raw[1]) and math.isfinite(raw[2]):
        return raw, new_est, 0
    return (0.0, 0.0, weight), est, 1


@inline_kernel
def record_checks(
    checks: Checks,
    force: Vec3,
    at_limit: bool,
    slack: bool,
    x: State10,
    exempt: bool,
    t: float,
    tilt: float,
    lag: bool,
    m_p_hat: float,
    force_max: float,
    tilt_cos_limit: float,
) -> tuple[Checks, float]:
    """``checks`` after the recorded tick at ``t`` of the command ``force`` (beyond ``force_max``, N, or a tilt
    whose cosine is below ``tilt_cos_limit``: not ``ok``), the plant state ``x`` (not finite: not ok,
    diverged; a swing at ``SWING_LIMIT_DEG``: diverged, unless ``exempt``: the payload rests on the floor),
    the attitude plant's ``tilt`` (rad, with ``lag``) and the estimate ``m_p_hat``; and the cosine of the
    commanded tilt."""
    ok, slack_ticks, at_limit_ticks, max_swing, diverged_at, max_tilt, min_tilt_cos, mp_final = checks
    fz = force[2]
    f_norm = math.sqrt(force[0] * force[0] + force[1] * force[1] + fz * fz)
    tilt_cos = tilt_cosine(force[0], force[1], fz)
    if f_norm > force_max * (1.0 + 1e-12) or tilt_cos < tilt_cos_limit:
        ok = False
    if slack:
        slack_ticks += 1
    if at_limit:
        at_limit_ticks += 1
    finite = True
    for v in x:
        finite = finite and math.isfinite(v)
    if not finite:
        ok = False
    swing = max(abs(x[3]), abs(x[4])) * DEG
    if not exempt:  # a payload resting on the floor does not swing
        max_swing = max(max_swing, swing)
    if math.isnan(diverged_at) and (not finite or (not exempt and swing >= SWING_LIMIT_DEG)):
        diverged_at = t  # the state left the model
    if lag:
        max_tilt = max(max_tilt, tilt)
    else:
        min_tilt_cos = min(min_tilt_cos, tilt_cos)
    if math.isfinite(m_p_hat):
        mp_final = m_p_hat
    return (
        ok,
        slack_ticks,
        at_limit_ticks,
        max_swing,
        diverged_at,
        max_tilt,
        min_tilt_cos,
        mp_final,
    ), tilt_cos


@inline_kernel
def write_summary(
    summary: np.ndarray,
    started: bool,
    acc: np.ndarray,
    t0: float,
    t_end: float,
    checks: Checks,
    lag: bool,
    rows: int,
    sanitized: int,
) -> None:
    """The summary record (``R_*``) of a flight that ended at ``t_end`` (s): its metrics from ``acc`` over
    ``t >= t0``, its ``checks`` over ``rows`` recorded ticks, the ticks whose force was not finite. A flight
    that never ``started`` (measured nothing) has NaN metrics and is not ok."""
    ok, slack_ticks, at_limit_ticks, max_swing, diverged_at, max_tilt, min_tilt_cos, mp_final = checks
    if not started:
        for k in range(summary.shape[0]):
            summary[k] = math.nan
    else:
        finish(acc, t0, t_end, summary)
        diverged(summary, diverged_at)
        summary[R_MP_HAT_FINAL] = mp_final
        summary[R_MAX_SWING_DEG] = max_swing
        summary[R_MAX_TILT_DEG] = (max_tilt if lag else max(max_tilt, math.acos(min_tilt_cos))) * DEG
        summary[R_LIMIT_FRACTION] = at_limit_ticks / rows
        summary[R_SLACK_FRACTION] = slack_ticks / rows
    summary[R_OK] = 1.0 if ok and started and max_swing < SWING_LIMIT_DEG else 0.0
    summary[R_SANITIZED] = sanitized
