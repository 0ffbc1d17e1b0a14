"""The gain guard: every gain change predicted before it applies (pure).

A change is judged on the plant the station believes in (its scenario: the configured plant, or an
identified one) by two means:

* the compiled engine (``core.engine``) flies it, under vehicle limits and the station's failsafes
  (``FlightSpec(station=True)``), with the proposed gains and with the current ones: from the state the
  station measures now, with the law's current estimates, for the flight's remaining time
  (``remaining``), and a standard step (``step``: ``step_m`` m on x and on y from hover at the target);
* the linearised closed loop at the target (``closed_loop_margin``): the eigenvalues of the plant plus the
  law, the least damping ratio and the slowest decay rate.

A change is refused (``GainPrediction.refused``, a one-line reason) if the closed loop has an eigenvalue
with a non-negative real part, or if a predicted flight with the proposed gains diverges (not finite, or a
swing beyond 89 deg) or trips a failsafe (a mode other than ``track``).

Positions in m (world frame, z up), angles in rad (degrees where a name says ``_deg``), times in s, forces
in N. ``core.gain_watch`` compares what flies after an accepted change with ``GainPrediction.watch``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from core.engine import FlightArrays, FlightSpec, Supervision, run_flight
from core.kernels.laws import adaptive_step
from core.kernels.layout import gain_record
from core.metrics import AXES
from core.mission import leg_gains
from core.model import accelerations
from core.params import Gains, ParameterError, PlantParams
from core.scenarios import Scenario

Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]
Est4 = tuple[float, float, float, float]
Array = NDArray[np.float64]

#: Rates of a payload hanging still below a quadrotor at rest (m/s, rad/s).
AT_REST: Vec5 = (0.0, 0.0, 0.0, 0.0, 0.0)
#: Samples per second of the traces a prediction keeps for a preview plot.
TRACE_RATE_HZ = 20.0


@dataclass(frozen=True, slots=True)
class GuardConfig:
    """How changes are predicted: the standard step ``step_m`` (m, on x and on y; at most 3/4 of each
    axis's barrier ``eps``) flown ``step_s`` s; the remaining flight flown at least ``remaining_min_s`` and
    at most ``remaining_max_s`` s; ``watch_s`` (s) of the remaining flight kept for ``core.gain_watch``;
    ``supervision``: the station's failsafes and command limits (``LiveSettings.supervision``)."""

    step_m: float = 1.0
    step_s: float = 20.0
    remaining_min_s: float = 5.0
    remaining_max_s: float = 30.0
    watch_s: float = 4.0
    supervision: Supervision = Supervision()


@dataclass(frozen=True, slots=True)
class FlightNow:
    """The station's state when a change is asked for: the estimate ``q`` (x, y, z m, gamma_x, gamma_y rad)
    and ``dq`` (m/s, rad/s), the law's ``estimates`` (m_p_hat kg, c_x_hat, c_y_hat, c_z_hat N s/m), the
    ``target`` in force (m), the flight's (or the leg's) ``remaining_s`` (s), and ``airborne``: the vehicle
    flies the law now (``track`` or a leg), so the remaining flight starts from ``q``; otherwise only the
    step is flown."""

    q: Vec5
    dq: Vec5
    estimates: Est4
    target: Vec3
    remaining_s: float
    airborne: bool


@dataclass(frozen=True, slots=True)
class Margin:
    """The linearised closed loop at the target: ``eigenvalues`` (1/s), the largest real part
    ``max_real`` (1/s; non-negative: unstable), the least damping ratio ``min_damping`` of the oscillatory
    modes (1 if none) and the slowest decay rate ``slowest_decay`` (1/s, ``-max_real``)."""

    eigenvalues: tuple[complex, ...]
    max_real: float
    min_damping: float
    slowest_decay: float

    @property
    def stable(self) -> bool:
        return self.max_real < 0.0


@dataclass(frozen=True, slots=True)
class Trace:
    """A predicted flight sampled at ``TRACE_RATE_HZ``: ``t`` (s from the prediction's start), the position
    error ``e`` (N, 3; m, world), the swing ``gamma`` (N, 2; rad)."""

    t: tuple[float, ...]
    e: tuple[Vec3, ...]
    gamma: tuple[tuple[float, float], ...]


@dataclass(frozen=True, slots=True)
class Response:
    """One predicted flight of one gain set: ``t_a`` the adjusting time per axis (s; None: not settled),
    ``max_swing_deg``, ``max_tilt_deg``, ``ok`` (finite, swing below 89 deg), ``failsafe`` the first mode
    other than ``track`` and when it began (``"hold at 3.2 s"``; None if none), and its ``trace``."""

    t_a: dict[str, float | None]
    max_swing_deg: float
    max_tilt_deg: float
    ok: bool
    failsafe: str | None
    trace: Trace = field(repr=False)


@dataclass(frozen=True, slots=True)
class WatchReference:
    """The first ``watch_s`` of the predicted remaining flight with the proposed gains, at every control tick
    (read-only float64 arrays of one length): ``t`` (s from the prediction's start), the swing energy
    ``energy`` (J, about the hanging payload), the position error norm ``error`` (m) and the force's departure
    from the hover weight ``force`` (N)."""

    t: Array = field(repr=False)
    energy: Array = field(repr=False)
    error: Array = field(repr=False)
    force: Array = field(repr=False)


@dataclass(frozen=True, slots=True)
class GainPrediction:
    """What the guard predicts for a change from ``current`` to ``proposed`` gains: the ``step`` and the
    ``remaining`` responses of each (``(current, proposed)``; ``remaining`` None when the vehicle is not
    flying the law), each set's ``Margin``, ``refused`` (why the change must not apply; None: accepted) and
    ``watch`` (what ``core.gain_watch`` expects after it applies; None if refused or not airborne)."""

    current: Gains
    proposed: Gains
    step: tuple[Response, Response]
    remaining: tuple[Response, Response] | None
    margin: tuple[Margin, Margin]
    refused: str | None
    watch: WatchReference | None = field(repr=False)

    @property
    def accepted(self) -> bool:
        return self.refused is None


def closed_loop_margin(
    sc: Scenario, gains: Gains, target: Vec3, estimates: Est4 = (math.nan, 0.0, 0.0, 0.0)
) -> Margin:
    """The adaptive law on the plant of ``sc`` linearised at hover at ``target`` (m).

    The state is the plant's ``q, dq``, the weight estimate (eq 21 integrates the height error into it:
    the law's integral action) and, on the attitude-lag plant (``sc.plant_model = attitude``), the realised
    horizontal force lagging the commanded one by ``sc.attitude_tau`` s (the thrust axis lags; the thrust,
    hence the vertical force at hover, is applied at once: ``core.plant_attitude``). The drag estimates ``c_*_hat`` are held at
    ``estimates`` (their own linearisation is zero at rest: they change only while the vehicle moves); the
    weight estimate's equilibrium is the plant's payload. Central differences of the one implementation of
    the model and the law (``core.kernels``)."""
    p = sc.plant
    k = np.array(gain_record(gains))
    tgt = (float(target[0]), float(target[1]), float(target[2]))
    lag = sc.attitude_tau if sc.plant_model == "attitude" else None
    literal, in_z = sc.barrier == "literal", sc.barrier_in_z
    _, cx, cy, cz = estimates
    n = 11 + (2 if lag else 0)

    def rate(x: Array) -> Array:
        q = (float(x[0]), float(x[1]), float(x[2]), float(x[3]), float(x[4]))
        dq = (float(x[5]), float(x[6]), float(x[7]), float(x[8]), float(x[9]))
        force, new_est = adaptive_step(
            (float(x[10]), cx, cy, cz), q, dq, tgt, k, p.m_q, p.g, literal, in_z, 1.0
        )
        dmp = new_est[0] - float(x[10])  # eq (21) over dt = 1 s: the rate of m_p_hat
        applied = force if lag is None else (float(x[11]), float(x[12]), force[2])
        out = [*dq, *accelerations(q, dq, applied, p), dmp]
        if lag is not None:
            out += [(force[i] - applied[i]) / lag for i in range(2)]
        return np.array(out)

    x0 = np.zeros(n)
    x0[0:3] = tgt
    x0[10] = p.m_p
    jac = np.zeros((n, n))
    for j in range(n):
        h = 1e-6 * max(1.0, abs(x0[j]))
        dx = np.zeros(n)
        dx[j] = h
        jac[:, j] = (rate(x0 + dx) - rate(x0 - dx)) / (2.0 * h)
    if not np.isfinite(jac).all():
        return Margin((), math.inf, 0.0, -math.inf)
    lam = np.linalg.eigvals(jac)
    lam = lam[np.abs(lam) > 1e-9]  # structural zeros (none expected with the weight estimate in the state)
    max_real = float(lam.real.max()) if lam.size else 0.0
    osc = lam[np.abs(lam.imag) > 1e-9]
    zeta = float((-osc.real / np.abs(osc)).min()) if osc.size else 1.0
    ordered = tuple(complex(v) for v in sorted(lam, key=lambda v: -v.real))
    return Margin(ordered, max_real, zeta, -max_real)


def step_start(target: Vec3, gains: Gains, step_m: float) -> Vec5:
    """Where the standard step starts: ``step_m`` m short of ``target`` on x and on y (each at most 3/4 of the
    axis's barrier ``eps``), at the target's height, the payload hanging still."""
    sx = min(step_m, 0.75 * gains.eps_x)
    sy = min(step_m, 0.75 * gains.eps_y)
    return (target[0] - sx, target[1] - sy, target[2], 0.0, 0.0)


def _flight(sc: Scenario, controller: str, gains: Gains, q0: Vec5, dq0: Vec5, target: Vec3,
            duration: float, estimates: Est4, cfg: GuardConfig) -> FlightArrays:  # fmt: skip
    airborne = dataclasses.replace(
        sc,
        gains=gains,
        q0=q0,
        dq0=dq0,
        target=target,
        duration=duration,
        t0=0.0,
        disturbance=None,
        mission=None,
        ground_z=None,
        payload_start=None,
        limits="vehicle",
    )
    return run_flight(FlightSpec(airborne, controller, supervision=cfg.supervision, station=True,
                                 estimates=estimates))  # fmt: skip


def _response(fa: FlightArrays, target: Vec3) -> Response:
    s = fa.summary
    t_a = {a: s.get(f"T_a.{a}") for a in AXES}
    failsafe = None
    if fa.modes is not None and set(fa.modes) != {"track"}:  # the set is built in C; the loop seldom runs
        i = next(i for i, mode in enumerate(fa.modes) if mode != "track")
        failsafe = f"{fa.modes[i]} at {fa.t[i]:.1f} s"
    every = max(1, round(1.0 / (TRACE_RATE_HZ * max(fa.t[1] - fa.t[0], 1e-6)))) if fa.t.size > 1 else 1
    q = fa.true_q if fa.true_q is not None else fa.q
    idx = slice(0, None, every)
    e = q[idx, 0:3] - np.asarray(target)
    finite = bool(np.isfinite(q).all())
    max_swing = s.get("max_swing_deg")
    swing = float(max_swing) if isinstance(max_swing, float) else math.inf
    tilt = s.get("max_tilt_deg")
    return Response(
        t_a=t_a,  # type: ignore[arg-type]  # T_a values are floats or None
        max_swing_deg=swing,
        max_tilt_deg=float(tilt) if isinstance(tilt, float) else math.inf,
        ok=bool(s.get("ok")) and finite and swing < 89.0,
        failsafe=failsafe,
        trace=Trace(
            t=tuple(fa.t[idx].tolist()),
            e=tuple(map(tuple, np.nan_to_num(e, posinf=1e9, neginf=-1e9).tolist())),
            gamma=tuple(map(tuple, np.nan_to_num(q[idx, 3:5], posinf=1e9, neginf=-1e9).tolist())),
        ),
    )


def swing_energy(q: Array, dq: Array, p: PlantParams) -> Array:
    """The payload's swing energy (J) about hanging still below the quadrotor, for rows of ``q``, ``dq``:
    ``m_p l^2 (dgamma_x^2 cos^2 gamma_y + dgamma_y^2) / 2 + m_p g l (1 - cos gamma_x cos gamma_y)``."""
    gx, gy, dgx, dgy = q[..., 3], q[..., 4], dq[..., 3], dq[..., 4]
    kinetic = 0.5 * p.m_p * p.l**2 * (dgx**2 * np.cos(gy) ** 2 + dgy**2)
    return kinetic + p.m_p * p.g * p.l * (1.0 - np.cos(gx) * np.cos(gy))


def _watch(fa: FlightArrays, target: Vec3, p: PlantParams, watch_s: float) -> WatchReference:
    q = fa.true_q if fa.true_q is not None else fa.q
    dq = fa.true_dq if fa.true_dq is not None else fa.dq
    n = int(np.searchsorted(fa.t, watch_s, side="right"))
    weight = np.array([0.0, 0.0, (p.m_q + p.m_p) * p.g])

    def frozen(a: Array) -> Array:
        out = np.nan_to_num(np.asarray(a[:n], dtype=np.float64), nan=1e9, posinf=1e9)
        out.flags.writeable = False
        return out

    return WatchReference(
        t=frozen(fa.t),
        energy=frozen(swing_energy(q[:n], dq[:n], p)),
        error=frozen(np.linalg.norm(q[:n, 0:3] - np.asarray(target), axis=1)),
        force=frozen(np.linalg.norm(fa.force[:n] - weight, axis=1)),
    )


def _verdict(step: Response, remaining: Response | None, margin: Margin) -> str | None:
    if not margin.stable:
        lam = margin.eigenvalues[0] if margin.eigenvalues else complex(math.inf)
        return (
            f"the closed loop is unstable at the target: eigenvalue {lam.real:+.3f}"
            f"{lam.imag:+.3f}j 1/s has a non-negative real part"
        )
    for name, r in (("the remaining flight", remaining), ("the step", step)):
        if r is None:
            continue
        if not r.ok:
            return f"{name} diverges (swing {r.max_swing_deg:.0f} deg)"
        if r.failsafe is not None:
            return f"{name} trips a failsafe: {r.failsafe}"
    return None


def predict_change(
    sc: Scenario, controller: str, now: FlightNow, current: Gains, proposed: Gains, cfg: GuardConfig
) -> GainPrediction:
    """Predict a change from ``current`` to ``proposed`` gains on the belief ``sc`` (its plant, plant model,
    tilt limit, barrier), for the adaptive ``controller`` (the module docstring)."""
    responses: dict[tuple[str, bool], Response] = {}
    watch = None
    for which, gains in (("current", current), ("proposed", proposed)):
        start = step_start(now.target, gains, cfg.step_m)
        fa = _flight(sc, controller, gains, start, AT_REST, now.target, cfg.step_s, now.estimates, cfg)
        responses["step", which == "proposed"] = _response(fa, now.target)
        if now.airborne:
            duration = min(max(now.remaining_s, cfg.remaining_min_s, cfg.watch_s), cfg.remaining_max_s)
            fa = _flight(sc, controller, gains, now.q, now.dq, now.target, duration, now.estimates, cfg)
            responses["remaining", which == "proposed"] = _response(fa, now.target)
            if which == "proposed":
                watch = _watch(fa, now.target, sc.plant, cfg.watch_s)
    margins = (
        closed_loop_margin(sc, current, now.target, now.estimates),
        closed_loop_margin(sc, proposed, now.target, now.estimates),
    )
    step = (responses["step", False], responses["step", True])
    remaining = (responses["remaining", False], responses["remaining", True]) if now.airborne else None
    refused = _verdict(step[1], remaining[1] if remaining else None, margins[1])
    return GainPrediction(
        current=current,
        proposed=proposed,
        step=step,
        remaining=remaining,
        margin=margins,
        refused=refused,
        watch=watch if refused is None else None,
    )


def check_leg_gains(sc: Scenario, cfg: GuardConfig) -> None:
    """Each leg of the mission of ``sc`` that changes gains, predicted as the station would when the leg
    starts: from hover at the previous leg's target (the mission's first: ``sc.q0``) to the leg's target, for
    the leg's hold, with the gains in force before it and with the leg's (``core.mission.leg_gains``, which
    accumulate). ``ParameterError`` (one line) naming the first leg the guard refuses."""
    mission = sc.mission
    if mission is None:
        return
    gains = sc.gains
    hover = mission.takeoff.hover if mission.takeoff is not None else sc.q0
    start: Vec3 = (float(hover[0]), float(hover[1]), float(hover[2]))
    for n, leg in enumerate(mission.legs, start=1):
        new = leg_gains(gains, leg)
        target = (float(leg.target[0]), float(leg.target[1]), float(leg.target[2]))
        if leg.gains and (leg.controller or "adaptive") == "adaptive":
            now = FlightNow(
                (*start, 0.0, 0.0), AT_REST, (sc.plant.m_p, 0.0, 0.0, 0.0), target, leg.hold_s, True
            )
            pred = predict_change(sc, "adaptive", now, gains, new, cfg)
            if pred.refused is not None:
                raise ParameterError(f"leg {n}'s gains are refused by the gain guard: {pred.refused}")
        gains, start = new, target
