"""Plant identification: fit ``m_p, l, c_x, c_y, c_z, c_gx, c_gy`` to recorded flights (paper eq 1).

The model (``core.model``, eq 1 ``M_c(q) ddq + C(q, dq) dq + G(q) = f + f_d``) written through the payload
position ``p = r + l u(gamma)`` (world frame, m; ``u`` the unit cable direction, ``J_k = du/dgamma_k``):

- translation (N):  ``m_q (ddr + g e_z) + m_p (ddr + g e_z) + m_p l (J ddgamma + w) + c ⊙ dr = f``
- swing (N m):      ``m_p l J_k . (ddr + g e_z) + m_p l^2 J_k . (J ddgamma + w) + c_gk dgamma_k = 0``

with ``w`` the centripetal part of ``d^2u/dt^2``. For a fixed ``l`` this is linear in ``m_p`` and the drag
coefficients; ``l`` enters nonlinearly. The fit: the linear least-squares solution at the logged ``l``, then
``scipy.optimize.least_squares`` on all seven, rows weighted by the inverse residual RMS of their axis (so
newtons and newton-metres count alike). ``m_q`` and ``g`` are known (the controller knows them too).

Velocities and accelerations come from Savitzky-Golay differentiation of the logged positions and angles
(``scipy.signal.savgol_filter``); the logged force goes through the same filter, so both sides of the equation
see the same smoothing. Filtered residuals are correlated over about one window, so the covariance is the
Newey-West (Bartlett, one window of lags) sandwich ``(J^T J)^-1 S (J^T J)^-1`` rather than
``s^2 (J^T J)^-1``, which would claim about a window's worth too much certainty.

A parameter is *not identifiable* when the flight does not excite it: its 95 % interval is wider than
``REL_CI_LIMIT`` of its value, or the normal matrix (columns normalised) is singular in a direction it loads.

The attitude lag ``attitude_tau`` (s), when asked for: the force on the model is ``T b3(t)`` of
``core.identify_lag``; the residual, linearised in ``tau`` about the current estimate, is fitted with the
others, and linearised again at the new estimate until ``tau`` moves less than ``LAG_TOL``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.signal import savgol_filter

from core.identify_lag import LAG_ITERATIONS, LAG_NAME, LAG_RANGE, LAG_TOL, LagModel, lag_force_and_slope

Array = NDArray[np.float64]
Mask = NDArray[np.bool_]

#: Fitted parameters, in the order of the parameter vector.
FIT_NAMES: tuple[str, ...] = ("m_p", "l", "c_x", "c_y", "c_z", "c_gx", "c_gy")
#: Equation axes: three translations (N) and two swing angles (N m).
AXIS_NAMES: tuple[str, ...] = ("x", "y", "z", "gamma_x", "gamma_y")
AXIS_UNITS: tuple[str, ...] = ("N", "N", "N", "N m", "N m")
#: A parameter whose 95 % half-width exceeds this fraction of its value is reported as not identifiable.
REL_CI_LIMIT = 0.5
#: Eigenvalues of the normalised normal matrix below this fraction of the largest count as singular.
SINGULAR_RATIO = 1e-10
#: Savitzky-Golay window in s and polynomial order. The swing period at l = 1 m is 2 s: a quartic over 0.4 s
#: follows it to about 1e-4, and 0.4 s averages enough samples that the noise of a 0.5 mm mocap in the
#: twice-differentiated regressors (which biases least squares towards zero) stays below the intervals.
WINDOW_S = 0.4
POLYORDER = 4
#: The fit is repeated with a window this much longer; the change of each estimate (what the choice of
#: window does to it: smoothing against the noise that errors in the regressors turn into bias) is added to
#: its statistical half-width in quadrature.
WIDE_FACTOR = 1.5
Z95 = 1.959963984540054
#: A parameter whose term explains less than this fraction of the weight (swing: of ``m_p g l``) is not excited.
EXCITATION_MIN = 1e-4
#: Admissible cable length in m (``core.params.PlantParams.l``).
L_RANGE = (0.05, 10.0)


class IdentificationError(ValueError):
    """The flights cannot be fitted at all (too few samples, non-finite data)."""


@dataclass(frozen=True, slots=True)
class FlightSegment:
    """One stretch of a flight on a uniform time grid: the law's force acted and nothing jumped.

    ``t`` (n,) s; ``q`` (n, 5) ``[x, y, z, gamma_x, gamma_y]`` in m and rad (world frame, z up); ``force``
    (n, 3) the commanded world force in N, held from each sample to the next.
    """

    t: Array
    q: Array
    force: Array


@dataclass(frozen=True, slots=True)
class ParameterEstimate:
    """One fitted parameter (SI units of ``core.params.PlantParams``) and its 95 % interval.

    ``value`` and ``ci`` are None when not identifiable; ``reason`` says why.
    """

    name: str
    value: float | None
    ci: tuple[float, float] | None
    identifiable: bool
    reason: str = ""


@dataclass(frozen=True, slots=True)
class Identification:
    """The result of ``identify``: the estimates, the residual RMS per axis (N or N m) and the fit setup;
    ``lag``: the attitude lag ``attitude_tau`` (s), None when it was not asked for."""

    estimates: tuple[ParameterEstimate, ...]
    residual_rms: dict[str, float]
    samples: int
    window: int
    sample_rate: float
    lag: ParameterEstimate | None = None

    def estimate(self, name: str) -> ParameterEstimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)


def savgol_window(rate: float, seconds: float = WINDOW_S) -> int:
    """The odd Savitzky-Golay window (samples) for ``rate`` Hz: ``seconds`` long, at least 2 x order + 3."""
    n = round(seconds * rate)
    n = max(n, 2 * POLYORDER + 3)
    return n if n % 2 == 1 else n + 1


def uniform_segment(t: Array, q: Array, force: Array) -> FlightSegment:
    """Put samples taken at uneven times (live loops) on a uniform grid at their median interval.

    Positions and angles are interpolated linearly; the force is held (zero-order) as the plant held it.
    Samples that are uniform already (within 1 % of the median interval) are returned unchanged.
    """
    t = np.asarray(t, dtype=float)
    steps = np.diff(t)
    if steps.size == 0:
        return FlightSegment(t, q, force)
    h = float(np.median(steps))
    if h <= 0.0 or t[-1] <= t[0]:
        raise IdentificationError("time does not advance in the log")
    if float(np.max(np.abs(steps - h))) <= 0.01 * h:
        return FlightSegment(t, np.asarray(q, dtype=float), np.asarray(force, dtype=float))
    # Live loops tick on every mocap sample and on the watchdog too: the mean interval is the rate at which
    # the measurements really change (the median would pick the bursts).
    h = float((t[-1] - t[0]) / steps.size)
    grid = t[0] + h * np.arange(math.floor((t[-1] - t[0]) / h + 1e-9) + 1)
    qi = np.column_stack([np.interp(grid, t, q[:, k]) for k in range(q.shape[1])])
    held = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 1)
    return FlightSegment(grid, qi, np.asarray(force, dtype=float)[held])


@dataclass(frozen=True, slots=True)
class _Kinematics:
    """Per-sample quantities of the regression (all (n, ...) arrays, SI units)."""

    dr: Array  # (n, 3) quad velocity, m/s
    acc_g: Array  # (n, 3) ddr + g e_z, m/s^2
    dgam: Array  # (n, 2) swing rates, rad/s
    jac: Array  # (n, 2, 3) J_k = du/dgamma_k
    u_acc: Array  # (n, 3) J ddgamma + w = d^2u/dt^2, 1/s^2
    force: Array  # (n, 3) smoothed force, N (with a lag: the one the lag tau0 applies)
    dforce: Array  # (n, 3) d force / d tau at tau0, N/s (zero without a lag)
    tau0: Array  # (n,) the lag (s) the force was computed at


def _smooth(x: Array, window: int, deriv: int, h: float) -> Array:
    """Savitzky-Golay smoothing (``deriv`` 0) or derivative of ``x`` along time (axis 0), spacing ``h`` s.

    A straight line through the data is taken out first and its part added back: the filter's coefficients
    annihilate offsets and slopes only to rounding, which metres of offset differentiated twice at 1 kHz
    would turn into a false acceleration.
    """
    n = x.shape[0]
    tau = (np.arange(n) - 0.5 * (n - 1)) * h
    basis = np.column_stack([np.ones(n), tau])
    line, *_ = np.linalg.lstsq(basis, x, rcond=None)
    rest = x - basis @ line
    out = np.asarray(savgol_filter(rest, window, POLYORDER, deriv=deriv, delta=h, axis=0), dtype=np.float64)
    if deriv == 0:
        return out + basis @ line
    return out + line[1] if deriv == 1 else out


def _held(force: Array) -> Array:
    # Each force is held from its sample to the next: the mean force over the half-samples around t_i is
    # the mean of f_(i-1) and f_i (without this the force leads the motion by half a sample).
    return np.vstack([force[:1], 0.5 * (force[:-1] + force[1:])])


def _lag_forces(seg: FlightSegment, window: int, lag: LagModel, tau0: float) -> tuple[Array, Array]:
    """The smoothed force (N) of the lag ``tau0`` and its derivative in ``tau`` (N/s), trimmed as
    ``_kinematics`` trims."""
    h = float(seg.t[1] - seg.t[0])
    force, diff = lag_force_and_slope(np.ascontiguousarray(seg.force, dtype=np.float64), h, lag, tau0)
    keep = slice(window // 2, len(seg.t) - window // 2)
    return _smooth(_held(force), window, 0, h)[keep], _smooth(_held(diff), window, 0, h)[keep]


def _relinearised(
    k: _Kinematics, segs: Sequence[FlightSegment], window: int, lag: LagModel, tau: float
) -> _Kinematics:
    """``k`` (the stacked kinematics of ``segs``) with the force of the lag ``tau`` and its derivative."""
    parts = [_lag_forces(s, window, lag, tau) for s in segs]
    force, dforce = np.concatenate([f for f, _ in parts]), np.concatenate([d for _, d in parts])
    return dataclasses.replace(k, force=force, dforce=dforce, tau0=np.full(len(force), tau))


def _kinematics(seg: FlightSegment, window: int, g: float) -> _Kinematics:
    h = float(seg.t[1] - seg.t[0])
    q = _smooth(seg.q, window, 0, h)
    dq = _smooth(seg.q, window, 1, h)
    ddq = _smooth(seg.q, window, 2, h)
    force = _smooth(_held(np.asarray(seg.force, dtype=np.float64)), window, 0, h)
    half = window // 2  # the filter's edges are fits to half a window: left out
    keep = slice(half, len(seg.t) - half)
    q, dq, ddq, force = q[keep], dq[keep], ddq[keep], force[keep]
    sx, cx = np.sin(q[:, 3]), np.cos(q[:, 3])
    sy, cy = np.sin(q[:, 4]), np.cos(q[:, 4])
    gxd, gyd = dq[:, 3], dq[:, 4]
    j0 = np.column_stack([cx * cy, np.zeros_like(cx), sx * cy])
    j1 = np.column_stack([-sx * sy, cy, cx * sy])
    sq, cross = gxd * gxd + gyd * gyd, 2.0 * gxd * gyd
    w = np.column_stack([-sx * cy * sq - cx * sy * cross, -sy * gyd * gyd, cx * cy * sq - sx * sy * cross])
    u_acc = j0 * ddq[:, 3:4] + j1 * ddq[:, 4:5] + w
    acc_g = ddq[:, :3] + np.array([0.0, 0.0, g])
    return _Kinematics(
        dr=dq[:, :3],
        acc_g=acc_g,
        dgam=dq[:, 3:5],
        jac=np.stack([j0, j1], axis=1),
        u_acc=u_acc,
        force=force,
        dforce=np.zeros_like(force),
        tau0=np.zeros(len(q)),
    )


def _residuals(theta: Array, k: _Kinematics, m_q: float) -> Array:
    """Equation residuals (n, 5): left side minus right side, N and N m (``theta[7]``: the lag, s, if any)."""
    m_p, l = theta[0], theta[1]
    c, cg = theta[2:5], theta[5:7]
    force = k.force
    if theta.size > len(FIT_NAMES):
        force = force + (theta[7] - k.tau0)[:, None] * k.dforce
    trans = (m_q + m_p) * k.acc_g + m_p * l * k.u_acc + c * k.dr - force
    pa = k.acc_g + l * k.u_acc  # p_ddot + g e_z
    swing = m_p * l * np.einsum("nkj,nj->nk", k.jac, pa) + cg * k.dgam
    return np.column_stack([trans, swing])


def _jacobian(theta: Array, k: _Kinematics) -> Array:
    """d residual / d theta, (n, 5, len(theta))."""
    m_p, l = theta[0], theta[1]
    n = k.dr.shape[0]
    jac = np.zeros((n, 5, theta.size))
    if theta.size > len(FIT_NAMES):
        jac[:, :3, 7] = -k.dforce
    pa = k.acc_g + l * k.u_acc
    j_pa = np.einsum("nkj,nj->nk", k.jac, pa)
    j_ua = np.einsum("nkj,nj->nk", k.jac, k.u_acc)
    jac[:, :3, 0] = k.acc_g + l * k.u_acc
    jac[:, :3, 1] = m_p * k.u_acc
    jac[:, 3:, 0] = l * j_pa
    jac[:, 3:, 1] = m_p * j_pa + m_p * l * j_ua
    for i in range(3):
        jac[:, i, 2 + i] = k.dr[:, i]
    for i in range(2):
        jac[:, 3 + i, 5 + i] = k.dgam[:, i]
    return jac


def _linear_fit(k: _Kinematics, m_q: float, theta: Array, free: Mask) -> Array:
    """Linear least squares in the free parameters other than ``l`` (the residual is affine in them)."""
    lin = free.copy()
    lin[1] = False
    if not lin.any():
        return theta
    fixed = theta.copy()
    fixed[lin] = 0.0
    a = _jacobian(fixed, k)[:, :, lin].reshape(-1, int(lin.sum()))
    b = -_residuals(fixed, k, m_q).reshape(-1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    out = theta.copy()
    out[lin] = sol
    return out


def _hac_covariance(jac: Array, res: Array, lags: int) -> tuple[Array, Array]:
    """Newey-West covariance of the weighted fit; returns it and the normal matrix ``J^T J``."""
    p = jac.shape[2]
    normal = np.einsum("nap,naq->pq", jac, jac)
    score = np.einsum("nap,na->np", jac, res)  # per-sample gradient contributions
    meat = score.T @ score
    for lag in range(1, min(lags, score.shape[0] - 1) + 1):
        gamma = score[:-lag].T @ score[lag:]
        meat += (1.0 - lag / (lags + 1.0)) * (gamma + gamma.T)
    dof = max(jac.shape[0] * jac.shape[1] - p, 1)
    meat *= jac.shape[0] * jac.shape[1] / dof
    inv = np.linalg.pinv(normal, rcond=1e-14)
    return inv @ meat @ inv, normal


def _singular_loadings(normal: Array) -> Array:
    """Per parameter, the largest loading on a singular direction of the column-normalised normal matrix."""
    scale = np.sqrt(np.maximum(np.diag(normal), 0.0))
    out = np.zeros(normal.shape[0])
    dead = scale <= 1e-300
    out[dead] = 1.0
    live = ~dead
    if not live.any():
        return out
    sub = normal[np.ix_(live, live)] / np.outer(scale[live], scale[live])
    vals, vecs = np.linalg.eigh(sub)
    singular = vals < SINGULAR_RATIO * max(float(vals[-1]), 1e-300)
    if singular.any():
        out[live] = np.max(np.abs(vecs[:, singular]), axis=1)
    return out


def _stack(kins: Sequence[_Kinematics]) -> _Kinematics:
    return _Kinematics(*(np.concatenate([getattr(k, f) for k in kins]) for f in _Kinematics.__slots__))


def _excitation(k: _Kinematics, m_q: float, nominal: Array, g: float) -> Array:
    """Per parameter, the RMS force (torque) it explains at its nominal value, as a fraction of the weight.

    Translation rows are scaled by the weight ``(m_q + m_p) g``, swing rows by the pendulum torque
    ``m_p g l``: a parameter that explains less than ``EXCITATION_MIN`` of them is not excited.
    """
    jac = _jacobian(nominal, k)
    scale = np.array([(m_q + nominal[0]) * g] * 3 + [nominal[0] * g * nominal[1]] * 2)
    contrib = jac * np.abs(nominal)[None, None, :] / scale[None, :, None]
    return np.sqrt(np.mean(np.sum(contrib * contrib, axis=1), axis=0))


def _fit(k: _Kinematics, m_q: float, theta: Array, free: Mask) -> tuple[Array, Array]:
    """Fit the ``free`` parameters (others held); returns them and the per-axis weights used."""
    theta = _linear_fit(k, m_q, theta, free)
    weights = np.ones(5)
    idx = np.flatnonzero(free)
    lo, hi = np.full(idx.size, -np.inf), np.full(idx.size, np.inf)
    for i, bounds in ((1, L_RANGE), (7, LAG_RANGE)):
        if i < free.size and free[i]:
            j = int(np.searchsorted(idx, i))
            lo[j], hi[j] = bounds
    for _ in range(2):  # weight the axes by their residual RMS, then fit again
        r0 = _residuals(theta, k, m_q)
        rms = np.sqrt(np.mean(r0 * r0, axis=0))
        weights = 1.0 / np.maximum(rms, 1e-9 * max(float(rms.max()), 1e-300))
        base = theta.copy()

        def full(x: Array, base: Array = base) -> Array:
            th = base.copy()
            th[idx] = x
            return th

        def fun(x: Array, w: Array = weights) -> Array:
            return (_residuals(full(x), k, m_q) * w).reshape(-1)

        def jac_fun(x: Array, w: Array = weights) -> Array:
            return (_jacobian(full(x), k)[:, :, idx] * w[None, :, None]).reshape(-1, idx.size)

        x0 = np.clip(theta[idx], lo + 1e-9, hi - 1e-9)
        fit = least_squares(fun, x0, jac=jac_fun, bounds=(lo, hi))  # pyright: ignore[reportArgumentType]
        theta = full(np.asarray(fit.x, dtype=np.float64))
    return theta, weights


def _fit_lagged(
    k: _Kinematics,
    segs: Sequence[FlightSegment],
    window: int,
    lag: LagModel | None,
    m_q: float,
    theta: Array,
    free: Mask,
) -> tuple[Array, Array, _Kinematics]:
    """``_fit`` on ``k`` (the kinematics of ``segs``); with a lag, at the force of ``theta[7]``, re-linearised
    at each new ``tau`` until it settles. Returns the parameters, the axis weights and the kinematics at the
    final ``tau``."""
    if lag is None:
        return (*_fit(k, m_q, theta, free), k)
    tau = float(theta[7])
    k = _relinearised(k, segs, window, lag, tau)
    theta, weights = _fit(k, m_q, theta, free)
    for _ in range(LAG_ITERATIONS if free[7] else 0):
        moved = abs(float(theta[7]) - tau)
        tau = float(theta[7])
        k = _relinearised(k, segs, window, lag, tau)
        if moved < LAG_TOL:
            break
        theta, weights = _fit(k, m_q, theta, free)
    return theta, weights, k


def identify(
    segments: Sequence[FlightSegment],
    m_q: float,
    g: float,
    nominal: Mapping[str, float],
    rel_ci_limit: float = REL_CI_LIMIT,
    lag: LagModel | None = None,
) -> Identification:
    """Fit ``FIT_NAMES`` (and the attitude lag ``LAG_NAME`` when ``lag`` is given) to ``segments`` (quad mass
    ``m_q`` kg and gravity ``g`` m/s^2 known).

    ``nominal`` holds a prior value of every parameter (the log's plant, SI units): it starts the search for
    ``l``, scales the excitation test, and is where a parameter the flight does not excite is held while the
    others are fitted; the lag's prior is ``lag.tau``. Segments shorter than two filter windows are skipped.
    ``IdentificationError`` when fewer than 20 samples remain or the data are not finite.
    """
    spans = [(len(s.t) - 1, float(s.t[-1] - s.t[0])) for s in segments if len(s.t) > 1 and s.t[-1] > s.t[0]]
    if not spans:
        raise IdentificationError("no samples to fit")
    # Samples per second over all segments: a few short stretches (live holds) must not set the rate.
    rate = sum(n for n, _ in spans) / sum(span for _, span in spans)
    window, wide = savgol_window(rate), savgol_window(rate, WINDOW_S * WIDE_FACTOR)
    usable = [s for s in segments if len(s.t) >= 2 * wide]
    if not usable:
        raise IdentificationError(
            f"the flights are too short to fit: each stretch needs at least {2 * wide} samples "
            f"({2 * wide / rate:.2f} s at {rate:.0f} Hz)"
        )
    names = FIT_NAMES if lag is None else (*FIT_NAMES, LAG_NAME)
    prior = np.array([float(nominal[name]) for name in FIT_NAMES] + ([] if lag is None else [lag.tau]))
    k = _stack([_kinematics(s, window, g) for s in usable])
    k_wide = _stack([_kinematics(s, wide, g) for s in usable])
    if lag is not None:
        k = _relinearised(k, usable, window, lag, lag.tau)
    n = k.dr.shape[0]
    if n < 20:
        raise IdentificationError(f"only {n} samples left to fit (at least 20 needed)")
    if not all(np.isfinite(getattr(k, f)).all() for f in _Kinematics.__slots__):
        raise IdentificationError("the flights hold non-finite positions or forces")
    reasons = [""] * len(names)
    excitation = _excitation(k, m_q, prior, g)
    for i, e in enumerate(excitation):
        if not e >= EXCITATION_MIN:
            reasons[i] = f"not excited: explains {e:.1e} of the weight (below {EXCITATION_MIN:g})"
    theta, weights = prior.copy(), np.ones(5)
    halves = np.zeros(len(names))
    for _ in range(len(names)):  # drop what the intervals reject, refit; at most once per parameter
        free = np.array([not r for r in reasons])
        if not free.any():
            break
        theta, weights, k = _fit_lagged(k, usable, window, lag, m_q, np.where(free, theta, prior), free)
        res = _residuals(theta, k, m_q) * weights
        jac = (_jacobian(theta, k) * weights[None, :, None])[:, :, free]
        cov_free, normal = _hac_covariance(jac, res, lags=window)
        # The differentiation error: how far the estimate moves with a filter window 1.5 times as long.
        theta_wide, _, _ = _fit_lagged(k_wide, usable, wide, lag, m_q, theta, free)
        halves = np.zeros(len(names))
        halves[free] = np.hypot(Z95 * np.sqrt(np.maximum(np.diag(cov_free), 0.0)), (theta - theta_wide)[free])
        loadings = np.zeros(len(names))
        loadings[free] = _singular_loadings(normal)
        changed = False
        for i in np.flatnonzero(free):
            half = float(halves[i])
            if loadings[i] > 0.1:
                reasons[i] = "the flight does not excite it (singular normal matrix)"
            elif not math.isfinite(half) or half > rel_ci_limit * abs(theta[i]):
                reasons[i] = f"95 % interval wider than {100 * rel_ci_limit:.0f} % of the value"
            elif names[i] == "l" and not L_RANGE[0] < theta[i] < L_RANGE[1]:
                reasons[i] = "the fit ran to the edge of the admissible range"
            changed |= bool(reasons[i])
        if not changed:
            break
    estimates = []
    for i, name in enumerate(names):
        if reasons[i]:
            estimates.append(ParameterEstimate(name, None, None, False, reasons[i]))
            continue
        value, half = float(theta[i]), float(halves[i])
        estimates.append(ParameterEstimate(name, value, (value - half, value + half), True))
    final = np.where([not r for r in reasons], theta, prior)
    if lag is not None and reasons[7]:  # the lag held at its prior: the force at that lag
        k = _relinearised(k, usable, window, lag, float(prior[7]))
    res = _residuals(final, k, m_q)
    rms = np.sqrt(np.mean(res * res, axis=0))
    return Identification(
        estimates=tuple(estimates[: len(FIT_NAMES)]),
        residual_rms={a: float(v) for a, v in zip(AXIS_NAMES, rms, strict=True)},
        samples=n,
        window=window,
        sample_rate=rate,
        lag=estimates[7] if lag is not None else None,
    )
