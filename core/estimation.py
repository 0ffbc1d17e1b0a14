"""Mocap positions -> the controller's ``q`` and ``dq`` (live mode), as pure functions on frozen values.

Two stages, both driven by the mocap sender's clock ``t`` (s) and free of I/O:

* ``gate_sample``: drops samples no real vehicle produces (``seq`` not increasing, sender time not
  increasing, a quadrotor jump of more than ``max_jump_m`` per sample period) and re-anchors after a restart
  of the mocap stream or a run of mutually consistent "jumps" (the reference itself was the glitch; the
  filters then start again, ``estimator_restart``).
* ``estimator_update``: swing angles from the quadrotor and payload positions (docs/paper-notes.md section 1:
  ``r = p - quad``, ``gamma_y = asin(r_y / |r|)``, ``gamma_x = atan2(r_x, -r_z)``), then one
  constant-velocity Kalman filter per coordinate. The filter is exact for uneven sample times (its gain is
  recomputed from ``dt`` every sample), so jitter and dropped frames only widen its covariance. It also
  keeps a smoothed cable length and flags a mismatch with the configured ``l`` beyond 5 %, and reads the
  cable as slack while the measured quad-payload distance is shorter than ``l`` by more than 5 %.

Positions in m and angles in rad, world frame (z up, docs/interfaces.md section 1); rates in m/s and rad/s.

Every station (live, and the simulated plant with mocap faults) runs the compiled twins of the gate and the
estimator (``core.kernels.supervision``, on float64 records; ``estimation_record`` writes their settings),
as the compiled station does. The functions here are their readable reference on frozen values; the tests
hold the two equal.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from core.controllers.base import Measurement
from core.kernels import supervision as sv
from core.kernels.supervision import wrap_pi

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_NAN3: Vec3 = (math.nan, math.nan, math.nan)
#: The longest extrapolation of the estimate (s) a station's ``measurement`` makes.
MAX_AHEAD_S = 0.2


@dataclass(frozen=True, slots=True)
class MocapSample:
    """One mocap frame converted to the world frame (z up).

    ``t`` is the sender's monotonic clock in s, ``seq`` its sample counter; ``quad_p`` and ``payload_p`` are
    positions in m; ``quad_q`` the body-to-world attitude ``[w, x, y, z]`` (FLU body) or None. A body whose
    ``*_valid`` is False was not tracked in this frame and its position is meaningless (NaN).
    """

    t: float
    seq: int
    quad_p: Vec3
    quad_valid: bool
    payload_p: Vec3 = _NAN3
    payload_valid: bool = False
    quad_q: Quat | None = None


# --------------------------------------------------------------------------------------------- the gate


@dataclass(frozen=True, slots=True)
class GateConfig:
    """Plausibility limits on the mocap stream.

    ``max_jump_m``: largest position change per sample period (m), scaled by the ``seq`` gap;
    ``restart_after_s``: after this long (receiver clock, s) without an accepted sample the stream may
    restart with any ``seq`` and position; ``reanchor_count``: this many consecutive, mutually consistent
    samples rejected as jumps are taken as the truth (the earlier reference was the outlier).
    """

    max_jump_m: float = 0.5
    restart_after_s: float = 1.0
    reanchor_count: int = 5


@dataclass(frozen=True, slots=True)
class GateState:
    """The last accepted sample's ``seq``, sender ``t`` (s) and arrival time (receiver clock, s), and the
    last accepted position of each body (m) with the ``seq`` it came in; runs of rejected jumps."""

    last_seq: int | None = None
    last_t: float = math.nan
    accepted_at: float = -math.inf
    quad_ref: Vec3 | None = None
    quad_ref_seq: int = 0
    payload_ref: Vec3 | None = None
    payload_ref_seq: int = 0
    quad_run: int = 0
    quad_run_ref: Vec3 | None = None
    quad_run_seq: int = 0
    payload_run: int = 0


@dataclass(frozen=True, slots=True)
class GateResult:
    """``reason`` is None when the sample is accepted (``sample`` is what to use; its payload may have been
    marked untracked); otherwise a short word: ``seq`` (not increasing), ``time`` (sender time not
    increasing), ``jump`` (quadrotor moved further than any vehicle can). ``notes`` lists what else happened:
    ``payload_jump`` (payload marked untracked for this sample), ``reanchored``, ``payload_reanchored`` (a
    run of consistent payload jumps taken as the truth), ``restart``."""

    reason: str | None
    sample: MocapSample
    notes: tuple[str, ...] = ()


def _dist(a: Vec3, b: Vec3) -> float:
    return math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2)


def gate_sample(
    state: GateState, sample: MocapSample, now: float, cfg: GateConfig = GateConfig()
) -> tuple[GateResult, GateState]:
    """Accept or reject ``sample`` (world frame) that arrived at receiver time ``now`` (s)."""
    notes: list[str] = []
    if state.last_seq is not None and now - state.accepted_at > cfg.restart_after_s:
        state = GateState()
        notes.append("restart")
    if state.last_seq is not None:
        if sample.seq <= state.last_seq:
            return GateResult("seq", sample, tuple(notes)), state
        if not sample.t > state.last_t:
            return GateResult("time", sample, tuple(notes)), state
    seq = sample.seq
    quad_ref, quad_ref_seq = state.quad_ref, state.quad_ref_seq
    if sample.quad_valid:
        if quad_ref is not None and _dist(sample.quad_p, quad_ref) > cfg.max_jump_m * (seq - quad_ref_seq):
            # A run of samples that agree with each other but not with the reference: re-anchor on them.
            run_ref = state.quad_run_ref
            consistent = run_ref is not None and _dist(sample.quad_p, run_ref) <= cfg.max_jump_m * (
                seq - state.quad_run_seq
            )
            run = state.quad_run + 1 if consistent else 1
            if run < cfg.reanchor_count:
                new = dataclasses.replace(state, quad_run=run, quad_run_ref=sample.quad_p, quad_run_seq=seq)
                return GateResult("jump", sample, tuple(notes)), new
            notes.append("reanchored")
        quad_ref, quad_ref_seq = sample.quad_p, seq
    payload_ref, payload_ref_seq, payload_run = state.payload_ref, state.payload_ref_seq, 0
    if sample.payload_valid:
        jumped = payload_ref is not None and _dist(sample.payload_p, payload_ref) > cfg.max_jump_m * (
            seq - payload_ref_seq
        )
        if jumped and state.payload_run + 1 < cfg.reanchor_count:
            payload_run = state.payload_run + 1
            notes.append("payload_jump")
            sample = dataclasses.replace(sample, payload_valid=False, payload_p=_NAN3)
        else:
            if jumped:
                notes.append("payload_reanchored")
            payload_ref, payload_ref_seq = sample.payload_p, seq
    new_state = GateState(
        last_seq=seq,
        last_t=sample.t,
        accepted_at=now,
        quad_ref=quad_ref,
        quad_ref_seq=quad_ref_seq,
        payload_ref=payload_ref,
        payload_ref_seq=payload_ref_seq,
        payload_run=payload_run,
    )
    return GateResult(None, sample, tuple(notes)), new_state


# ---------------------------------------------------------------------------------------- swing angles


def swing_angles(quad_p: Vec3, payload_p: Vec3) -> tuple[float, float, float] | None:
    """``(gamma_x, gamma_y, |r|)`` in rad, rad, m from the quadrotor and payload positions (world, m).

    None when the two points coincide or are not finite. ``gamma_x`` moves the payload along world X,
    ``gamma_y`` along world Y (docs/paper-notes.md section 1).
    """
    rx = payload_p[0] - quad_p[0]
    ry = payload_p[1] - quad_p[1]
    rz = payload_p[2] - quad_p[2]
    n = math.sqrt(rx * rx + ry * ry + rz * rz)
    if not (math.isfinite(n) and n > 1e-6):
        return None
    return math.atan2(rx, -rz), math.asin(max(-1.0, min(1.0, ry / n))), n


# ------------------------------------------------------------------------------------------ the filter


@dataclass(frozen=True, slots=True)
class Axis:
    """Constant-velocity Kalman filter of one coordinate: value ``x``, rate ``v`` and their covariance."""

    x: float
    v: float
    pxx: float
    pxv: float
    pvv: float


def axis_init(z: float, r: float, v_var: float) -> Axis:
    """A filter started at measurement ``z`` (variance ``r``) with zero rate of variance ``v_var``."""
    return Axis(z, 0.0, r, 0.0, v_var)


def axis_predict(a: Axis, dt: float, q: float) -> Axis:
    """Propagate over ``dt`` s under white acceleration of spectral density ``q`` (unit^2/s^3)."""
    dt2 = dt * dt
    return Axis(
        a.x + dt * a.v,
        a.v,
        a.pxx + 2.0 * dt * a.pxv + dt2 * a.pvv + q * dt2 * dt / 3.0,
        a.pxv + dt * a.pvv + 0.5 * q * dt2,
        a.pvv + q * dt,
    )


def axis_update(a: Axis, z: float, dt: float, q: float, r: float, wrap: bool = False) -> Axis:
    """Predict over ``dt`` s, then correct with measurement ``z`` of variance ``r``.

    ``wrap``: the coordinate is an angle and the innovation is taken modulo ``2 pi``.
    """
    # The prediction of ``axis_predict``, written out (this runs five times per mocap sample).
    dt2 = dt * dt
    x = a.x + dt * a.v
    pxx = a.pxx + 2.0 * dt * a.pxv + dt2 * a.pvv + q * dt2 * dt / 3.0
    pxv = a.pxv + dt * a.pvv + 0.5 * q * dt2
    pvv = a.pvv + q * dt
    y = z - x
    if wrap:  # the compiled station's wrap, so that both take the same innovation
        y = wrap_pi(y)
    s = pxx + r
    kx, kv = pxx / s, pxv / s
    return Axis(x + kx * y, a.v + kv * y, (1.0 - kx) * pxx, (1.0 - kx) * pxv, pvv - kv * pxv)


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Noise model and checks of the estimator.

    ``pos_noise_m``: standard deviation of a mocap position (m); the swing-angle noise follows from it and
    the cable length. ``pos_accel_psd`` (m^2/s^3) and ``swing_accel_psd`` (rad^2/s^3): spectral densities
    of the unmodelled accelerations, which set how fast the rate estimates follow. ``reinit_gap_s``: a gap
    in the sender's time beyond which a filter restarts from the next measurement. ``length_tolerance``:
    relative cable-length mismatch that raises the warning; it clears below 80 % of that.
    ``length_tau_s``: time constant of the cable-length smoothing. ``min_length_fraction``: a payload closer
    to the quadrotor than this fraction of ``l`` is taken as a marker error. ``slack_fraction``: a measured
    distance shorter than ``l`` by more than this fraction counts as a slack cable (sample by sample).
    """

    pos_noise_m: float = 0.001
    pos_accel_psd: float = 1.0
    swing_accel_psd: float = 3.0
    reinit_gap_s: float = 0.5
    length_tolerance: float = 0.05
    length_tau_s: float = 0.5
    min_length_fraction: float = 0.2
    initial_rate_var: float = 1.0
    slack_fraction: float = 0.05


@dataclass(frozen=True, slots=True)
class EstimatorState:
    """Filters of ``x, y, z`` and of ``gamma_x, gamma_y`` with the sender times (s) they were last updated.

    ``length`` is the smoothed measured cable length (m, NaN before the payload was seen) and
    ``length_ok`` whether it agrees with the configured one; ``slack`` whether the last sample with the
    payload tracked measured the cable slack (``EstimatorConfig.slack_fraction``).
    """

    quad: tuple[Axis, Axis, Axis] | None = None
    t_quad: float = math.nan
    swing: tuple[Axis, Axis] | None = None
    t_swing: float = math.nan
    length: float = math.nan
    length_ok: bool = True
    slack: bool = False


def _quad_update(state: EstimatorState, p: Vec3, t: float, cfg: EstimatorConfig) -> tuple[Axis, Axis, Axis]:
    r = cfg.pos_noise_m * cfg.pos_noise_m
    dt = t - state.t_quad
    if state.quad is None or not (0.0 < dt <= cfg.reinit_gap_s):
        return (
            axis_init(p[0], r, cfg.initial_rate_var),
            axis_init(p[1], r, cfg.initial_rate_var),
            axis_init(p[2], r, cfg.initial_rate_var),
        )
    q = cfg.pos_accel_psd
    a = state.quad
    return (
        axis_update(a[0], p[0], dt, q, r),
        axis_update(a[1], p[1], dt, q, r),
        axis_update(a[2], p[2], dt, q, r),
    )


def estimator_update(
    state: EstimatorState, sample: MocapSample, cable_length: float, cfg: EstimatorConfig = EstimatorConfig()
) -> EstimatorState:
    """Fold one accepted, world-frame sample into the estimate. ``cable_length`` is the configured ``l`` (m).

    A sample with the quadrotor untracked changes nothing; one with the payload untracked updates the
    position filters only (the swing filters coast and are restarted when the payload returns).
    """
    if not sample.quad_valid:
        return state
    quad = _quad_update(state, sample.quad_p, sample.t, cfg)
    if not sample.payload_valid:
        return EstimatorState(
            quad, sample.t, state.swing, state.t_swing, state.length, state.length_ok, False
        )
    angles = swing_angles(sample.quad_p, sample.payload_p)
    if angles is None or angles[2] < cfg.min_length_fraction * cable_length:
        return EstimatorState(
            quad, sample.t, state.swing, state.t_swing, state.length, state.length_ok, state.slack
        )
    gx, gy, length = angles
    # Angle noise from two independent position errors across the cable: sqrt(2) sigma / |r|.
    r = 2.0 * (cfg.pos_noise_m / length) ** 2
    dt = sample.t - state.t_swing
    if state.swing is None or not (0.0 < dt <= cfg.reinit_gap_s):
        swing = (axis_init(gx, r, cfg.initial_rate_var), axis_init(gy, r, cfg.initial_rate_var))
        smoothed = length if not math.isfinite(state.length) or state.swing is None else state.length
    else:
        q = cfg.swing_accel_psd
        swing = (
            axis_update(state.swing[0], gx, dt, q, r, wrap=True),
            axis_update(state.swing[1], gy, dt, q, r, wrap=True),
        )
        w = 1.0 - math.exp(-dt / cfg.length_tau_s)
        smoothed = state.length + w * (length - state.length)
    mismatch = abs(smoothed - cable_length) / cable_length
    limit = cfg.length_tolerance if state.length_ok else 0.8 * cfg.length_tolerance
    slack = length < (1.0 - cfg.slack_fraction) * cable_length
    return EstimatorState(quad, sample.t, swing, sample.t, smoothed, mismatch <= limit, slack)


def estimator_restart(state: EstimatorState, quad: bool = True) -> EstimatorState:
    """The estimate after the gate re-anchored (``reanchored``, or ``payload_reanchored`` with ``quad``
    False): the filters followed a reference that was itself the glitch, so their values and rates are
    wrong. The swing filters (and the position filters if ``quad``) start again from the next frame (rates
    zero, as at the first frame); the smoothed cable length restarts from the next measured one."""
    if quad:
        return dataclasses.replace(state, quad=None, swing=None)
    return dataclasses.replace(state, swing=None)


def measurement(
    state: EstimatorState, ahead: float = 0.0, max_ahead: float = MAX_AHEAD_S
) -> Measurement | None:
    """The estimate as the controller's ``Measurement``, extrapolated ``ahead`` s (clamped to
    ``[0, max_ahead]``) along the estimated rates. None before the first quadrotor sample.

    The swing angles and rates are zero when the payload has never been seen.
    """
    if state.quad is None:
        return None
    h = min(max(ahead, 0.0), max_ahead)
    ax, ay, az = state.quad
    if state.swing is None:
        gx = gy = dgx = dgy = 0.0
    else:
        sx, sy = state.swing
        gx, gy, dgx, dgy = sx.x + h * sx.v, sy.x + h * sy.v, sx.v, sy.v
    return Measurement(
        q=(ax.x + h * ax.v, ay.x + h * ay.v, az.x + h * az.v, gx, gy),
        dq=(ax.v, ay.v, az.v, dgx, dgy),
    )


def estimation_record(
    gate: GateConfig, estimator: EstimatorConfig, out: np.ndarray | None = None
) -> np.ndarray:
    """The gate's and the estimator's settings as the supervision record the compiled twins read
    (``core.kernels.supervision``: ``gate_sample``, ``estimator_update``, ``measurement``), written into
    ``out`` (a fresh all-zero record if None) and returned. Units as in ``GateConfig`` and ``EstimatorConfig``."""
    v = np.zeros(sv.N_SUPERVISION) if out is None else out
    v[sv.V_MAX_JUMP], v[sv.V_RESTART_AFTER], v[sv.V_REANCHOR] = (
        gate.max_jump_m,
        gate.restart_after_s,
        gate.reanchor_count,
    )
    e = estimator
    v[sv.V_POS_NOISE], v[sv.V_POS_PSD], v[sv.V_SWING_PSD] = e.pos_noise_m, e.pos_accel_psd, e.swing_accel_psd
    v[sv.V_REINIT_GAP], v[sv.V_LENGTH_TOL], v[sv.V_LENGTH_TAU] = (
        e.reinit_gap_s,
        e.length_tolerance,
        e.length_tau_s,
    )
    v[sv.V_MIN_LENGTH_FRACTION], v[sv.V_INITIAL_RATE_VAR] = e.min_length_fraction, e.initial_rate_var
    v[sv.V_SLACK_FRACTION], v[sv.V_MAX_AHEAD] = e.slack_fraction, MAX_AHEAD_S
    return v


def estimator_state_of(e: np.ndarray) -> EstimatorState:
    """The compiled estimator record ``e`` (``core.kernels.supervision.ES_*``) as an ``EstimatorState``."""

    def axis(o: int) -> Axis:
        return Axis(float(e[o]), float(e[o + 1]), float(e[o + 2]), float(e[o + 3]), float(e[o + 4]))

    quad = (axis(sv.ES_QUAD), axis(sv.ES_QUAD + 5), axis(sv.ES_QUAD + 10)) if e[sv.ES_QUAD_ON] else None
    swing = (axis(sv.ES_SWING), axis(sv.ES_SWING + 5)) if e[sv.ES_SWING_ON] else None
    return EstimatorState(
        quad=quad,
        t_quad=float(e[sv.ES_T_QUAD]),
        swing=swing,
        t_swing=float(e[sv.ES_T_SWING]),
        length=float(e[sv.ES_LENGTH]),
        length_ok=bool(e[sv.ES_LENGTH_OK]),
        slack=bool(e[sv.ES_SLACK]),
    )
