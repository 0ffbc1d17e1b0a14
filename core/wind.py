"""Wind for the simulated plant: a mean wind, Dryden turbulence (MIL-F-8785C low-altitude form) and gusts.

``WindSpec`` says what the air does in one flight (parsed from ``scenario.wind``, ``scenario.turbulence`` and
``scenario.gust``); ``wind_record`` packs it into the flat record of ``core.kernels.wind``, with the shaping
filters discretised exactly at ``dt``; ``wind_series`` samples it for a flight. Velocities in m/s, world
frame (z up), lengths in m, times in s.

Turbulence intensity and scale lengths follow MIL-F-8785C's low-altitude form (h < 1000 ft), with ``h`` in
feet: ``sigma_w = 0.1 W20``, ``sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4``; ``L_w = h``,
``L_u = L_v = h / (0.177 + 0.000823 h)^1.2``; ``W20`` (the wind at 20 ft) is 15, 30 and 45 knots for light,
moderate and severe. A number instead of a level is ``sigma_u = sigma_v`` in m/s, with ``sigma_w`` from the
same low-altitude ratio. ``h`` defaults to 10 ft (3.05 m), the lower end of the form's validity and the
height of a motion-capture room. The filters turn the spatial scales into time through Taylor's frozen
field carried past the vehicle at ``V = max(|horizontal mean wind|, 1 m/s)``: a hovering vehicle moves
through the turbulence at the mean wind's speed, and the 1 m/s floor keeps still air from freezing it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.kernels import wind as kw
from core.params import ParameterError

Vec3 = tuple[float, float, float]
Array = NDArray[np.float64]

KNOT = 0.514444  # m/s
FOOT = 0.3048  # m
#: ``W20``, the wind speed at 20 ft in knots, of MIL-F-8785C's named turbulence levels.
W20_KNOTS: dict[str, float] = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
TURBULENCE_LEVELS: tuple[str, ...] = ("none", *W20_KNOTS)
DEFAULT_ALTITUDE = 10.0 * FOOT
MIN_TRANSPORT_SPEED = 1.0
#: The rate the turbulence is drawn at (Hz); the plant interpolates between samples.
WIND_RATE = 100.0


@dataclass(frozen=True, slots=True)
class Gust:
    """A 1-cosine gust: starts at ``t`` s, lasts ``duration`` s, peaks at ``velocity`` (m/s, world) midway."""

    t: float
    duration: float
    velocity: Vec3


@dataclass(frozen=True, slots=True)
class Turbulence:
    """Dryden intensities (m/s) and scale lengths (m) on the u, v, w axes."""

    sigma_u: float
    sigma_v: float
    sigma_w: float
    length_u: float
    length_v: float
    length_w: float


@dataclass(frozen=True, slots=True)
class WindSpec:
    """The air of one flight: ``mean`` (m/s, world), Dryden ``turbulence`` (None: none) and ``gusts``."""

    mean: Vec3 = (0.0, 0.0, 0.0)
    turbulence: Turbulence | None = None
    gusts: tuple[Gust, ...] = ()

    @property
    def still(self) -> bool:
        """True when there is no wind at all (the plant is then the paper's, in still air)."""
        return self.mean == (0.0, 0.0, 0.0) and self.turbulence is None and not self.gusts

    @property
    def transport_speed(self) -> float:
        """``V`` (m/s): the speed the frozen turbulence field passes the vehicle at."""
        return max(math.hypot(self.mean[0], self.mean[1]), MIN_TRANSPORT_SPEED)


def dryden_low_altitude(level: str | float, altitude: float = DEFAULT_ALTITUDE) -> Turbulence | None:
    """The MIL-F-8785C low-altitude intensities and scales for ``level`` at ``altitude`` m (None for none).

    ``level`` is ``none``, ``light``, ``moderate``, ``severe`` or ``sigma_u`` in m/s (a number >= 0).
    """
    h_ft = altitude / FOOT
    if not 0.0 < h_ft < 1000.0:
        raise ParameterError(f"the low-altitude Dryden form needs 0 < h < 1000 ft, got {altitude:g} m")
    ratio = (0.177 + 0.000823 * h_ft) ** 0.4  # sigma_w / sigma_u
    if isinstance(level, str):
        if level == "none":
            return None
        if level not in W20_KNOTS:
            raise ParameterError(
                f"scenario.turbulence must be one of {', '.join(TURBULENCE_LEVELS)} or a sigma in m/s, "
                f"got {level!r}"
            )
        sigma_w = 0.1 * W20_KNOTS[level] * KNOT
        sigma_u = sigma_w / ratio
    else:
        if not (math.isfinite(level) and 0.0 <= level <= 20.0):
            raise ParameterError(f"scenario.turbulence sigma must lie in [0, 20] m/s, got {level:g}")
        if level == 0.0:
            return None
        sigma_u = float(level)
        sigma_w = sigma_u * ratio
    length_uv = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2 * FOOT
    return Turbulence(sigma_u, sigma_u, sigma_w, length_uv, length_uv, altitude)


def _vector(text: str, what: str) -> Vec3:
    parts = [p.strip() for p in text.split(",")]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise ParameterError(f"{what} must be three numbers vx,vy,vz in m/s, got {text!r}") from None
    if len(values) != 3 or not all(map(math.isfinite, values)):
        raise ParameterError(f"{what} must be three finite numbers vx,vy,vz in m/s, got {text!r}")
    if max(abs(v) for v in values) > 30.0:
        raise ParameterError(f"{what} must stay within 30 m/s on each axis, got {text!r}")
    return values  # type: ignore[return-value]


def parse_mean(text: str) -> Vec3:
    """``"vx,vy,vz"`` (m/s, world) as a vector; ``ParameterError`` on anything else."""
    return _vector(text, "scenario.wind")


def parse_gusts(text: str) -> tuple[Gust, ...]:
    """``"T:D:vx,vy,vz"`` gusts separated by ``;`` (start s, duration s, peak m/s); empty text: none."""
    gusts: list[Gust] = []
    for item in filter(None, (s.strip() for s in text.split(";"))):
        fields = item.split(":")
        if len(fields) != 3:
            raise ParameterError(f"scenario.gust expects T:D:vx,vy,vz, got {item!r}")
        try:
            t, d = float(fields[0]), float(fields[1])
        except ValueError:
            raise ParameterError(f"scenario.gust expects T:D:vx,vy,vz with numbers, got {item!r}") from None
        if not (math.isfinite(t) and t >= 0.0 and math.isfinite(d) and d > 0.0):
            raise ParameterError(f"scenario.gust needs T >= 0 and D > 0 s, got {item!r}")
        gusts.append(Gust(t, d, _vector(fields[2], "scenario.gust velocity")))
    if len(gusts) > kw.MAX_GUSTS:
        raise ParameterError(f"scenario.gust takes at most {kw.MAX_GUSTS} gusts, got {len(gusts)}")
    return tuple(gusts)


def parse_turbulence(text: str | float) -> str | float:
    """A turbulence level name or a sigma in m/s, checked; ``ParameterError`` otherwise."""
    if isinstance(text, str) and text.strip() in TURBULENCE_LEVELS:
        return text.strip()
    try:
        value = float(text)
    except ValueError:
        raise ParameterError(
            f"scenario.turbulence must be one of {', '.join(TURBULENCE_LEVELS)} or a sigma in m/s, got {text!r}"
        ) from None
    dryden_low_altitude(value)
    return value


def _first_order(sigma: float, length: float, speed: float, dt: float) -> tuple[float, float, float]:
    a = math.exp(-speed * dt / length)
    return a, sigma * math.sqrt(1.0 - a * a), sigma


def _exp_moment(n: int, k: float, dt: float) -> float:
    """``int_0^dt s^n e^{k s} ds`` by its power series (no cancellation when ``k dt`` is small)."""
    x, total, term = k * dt, 0.0, 1.0
    for m in range(30):  # |k dt| <= 2 for any T >= dt: the tail is below 1e-23
        total += term / (n + m + 1)
        term *= x / (m + 1)
    return dt ** (n + 1) * total


def _second_order(sigma: float, length: float, speed: float, dt: float) -> list[float]:
    """Exact discretisation of ``sigma_scaled (1 + sqrt(3) T s) / (1 + T s)^2``, ``T = L / V``, in closed form.

    Controllable canonical form ``A = [[0, 1], [-1/T^2, -2/T]]``, ``B = [0, 1]``. Its double pole
    ``lambda = -1/T`` gives ``e^{A s} = e^{lambda s} (I + s (A - lambda I))``, so ``e^{A s} B =
    e^{lambda s} (s, 1 - s/T)`` and the step noise ``Qd = int_0^dt e^{A s} B B^T e^{A^T s} ds`` is a sum of
    moments ``int s^n e^{2 lambda s} ds``. The stationary covariance of unit white noise is
    ``P = diag(T^3 / 4, T / 4)``.
    """
    tc = length / speed
    lam = -1.0 / tc
    a = np.array([[0.0, 1.0], [-1.0 / tc**2, -2.0 / tc]])
    ad = math.exp(lam * dt) * (np.eye(2) + dt * (a - lam * np.eye(2)))
    i0, i1, i2 = (_exp_moment(n, 2.0 * lam, dt) for n in range(3))
    q11, q12, q22 = i2, i1 - i2 / tc, i0 - 2.0 * i1 / tc + i2 / tc**2
    l11 = math.sqrt(q11)
    l21 = q12 / l11
    l22 = math.sqrt(q22 - l21 * l21)
    p11, p22 = tc**3 / 4.0, tc / 4.0
    c0 = (1.0 / tc**2, math.sqrt(3.0) / tc)
    scale = sigma / math.sqrt(c0[0] ** 2 * p11 + c0[1] ** 2 * p22)
    values = [*ad.ravel(), l11, l21, l22, math.sqrt(p11), 0.0, math.sqrt(p22), c0[0] * scale, c0[1] * scale]
    return [float(v) for v in values]


def wind_record(spec: WindSpec, dt: float = 1.0 / WIND_RATE) -> Array:
    """The flat record (``core.kernels.wind.W_*``) of ``spec`` with the filters discretised at ``dt`` s."""
    rec = np.zeros(kw.N_WIND)
    rec[kw.W_MEAN_X : kw.W_MEAN_Z + 1] = spec.mean
    horizontal = math.hypot(spec.mean[0], spec.mean[1])
    rec[kw.W_U_COS] = spec.mean[0] / horizontal if horizontal > 0.0 else 1.0
    rec[kw.W_U_SIN] = spec.mean[1] / horizontal if horizontal > 0.0 else 0.0
    turb = spec.turbulence
    if turb is not None:
        v = spec.transport_speed
        rec[kw.W_U_A : kw.W_U_S + 1] = _first_order(turb.sigma_u, turb.length_u, v, dt)
        rec[kw.W_V : kw.W_V + kw.N_SECOND_ORDER] = _second_order(turb.sigma_v, turb.length_v, v, dt)
        rec[kw.W_W : kw.W_W + kw.N_SECOND_ORDER] = _second_order(turb.sigma_w, turb.length_w, v, dt)
    rec[kw.W_N_GUSTS] = len(spec.gusts)
    for i, g in enumerate(spec.gusts):
        o = kw.W_GUSTS + kw.GUST_FIELDS * i
        rec[o : o + kw.GUST_FIELDS] = (g.t, g.duration, *g.velocity)
    return rec


def wind_series(spec: WindSpec, seed: int, duration: float, dt: float = 1.0 / WIND_RATE) -> Array:
    """The wind (m/s, world) at ``t = k dt`` for ``0 <= t <= duration`` (+ one sample), shape ``(n, 3)``."""
    n = math.floor(duration / dt + 1e-9) + 2
    return kw.wind_series(wind_record(spec, dt), int(seed), n, dt)
