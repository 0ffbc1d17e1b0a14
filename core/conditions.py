"""The paper's sufficient gain conditions (32), (34), (49), (50) and ``eta_1..eta_8`` (appendix eqs 64-78).

Evaluated honestly (docs/paper-notes.md section 3): every inequality is reported with both sides and pass/fail, and
where the paper is ill-posed the reading taken is stated in the inequality's note:

- ``lambda_m``, ``lambda_M`` (Property 1, eq 7) are the smallest / largest eigenvalue of ``M_c(q)`` over the
  admissible swing range ``|gamma_x|, |gamma_y| <= swing_range`` (a square grid) *and* over the payload-mass
  prior. ``M_c`` is the quadrotor's constant inertia plus ``m_p`` times a positive semi-definite matrix (the
  payload's kinetic energy), so its eigenvalues grow with ``m_p``: ``lambda_m`` is attained at ``m_p_min`` and
  ``lambda_M`` at ``m_p_max``, and the grid is searched at those two masses only.
- ``m_p`` itself is unknown, so each condition takes the end of the prior that makes it hardest (stated per
  row) unless the paper prints a bound (under-bar or over-bar), which is then used as printed.
- ``zeta_x, zeta_y, zeta_z`` of (41) are never defined; they are read as the minimum of the barrier weight
  ``s_i`` of the error barrier, ``s_i = 2 eps_i^2 / (eps_i^2 - e_i^2)^2 >= 2 / eps_i^2``.
- (49) needs ``k_dx = k_dy = k_dz = alpha / r``; when they differ the condition fails and ``r`` is reported per
  axis; the r-dependent rows then use the smallest ``r`` (the one the bound on ``r`` is hardest on).
- (50) divides by ``c_gamma^2`` where real roots ``beta_1..beta_4`` need ``r c_gamma`` above the square root; it
  is evaluated as printed and the bound real roots need is given in the note.
- The appendix drops the off-diagonal terms of ``P`` (67) when it goes from (70) to (71); the true positive
  definiteness of ``P`` is evaluated as an extra row.

Units: masses kg, lengths m, ``g`` m/s^2, gains as in ``core.params.Gains``, ``lambda`` in kg (the mixed units
of ``M_c``'s entries, as the paper uses them), swing drag in N m s/rad.

These conditions are sufficient, not necessary: failing them does not mean the closed loop is unstable.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from core.model import mass_matrices
from core.params import Gains, ParameterError, PlantParams

Relation = Literal[">", "<", "="]

#: Default admissible swing range for ``lambda_m``, ``lambda_M``: 40 deg on each angle.
DEFAULT_SWING_RANGE = math.radians(40.0)
#: Default grid step of the swing-angle search: 1 deg.
DEFAULT_GRID_STEP = math.radians(1.0)
#: Default payload-mass prior (eq 9) as factors of the plant's ``m_p``.
DEFAULT_PRIOR_FACTORS = (0.5, 2.0)
#: Largest admissible swing range: ``M_c`` is singular at ``gamma_y = 90 deg``.
MAX_SWING_RANGE = math.radians(89.0)

SUFFICIENT_NOT_NECESSARY = (
    "These conditions are sufficient, not necessary: gains that fail them may still give a stable closed "
    "loop (the paper's own gains fail several, and the closed loop with them is still locally stable in "
    "simulation, e.g. `swingfree fly --case 1`)."
)


@dataclass(frozen=True, slots=True)
class Inequality:
    """One inequality of the paper: ``lhs relation rhs``, evaluated.

    ``equation`` is the paper's equation number as text (``"49"``, ``"65"``); ``text`` the inequality in the
    paper's symbols; ``note`` the reading taken and what it would take to pass. A side that the paper leaves
    undefined for these values (a complex root, a division by zero) is NaN and the inequality fails.
    """

    name: str
    equation: str
    text: str
    lhs: float
    relation: Relation
    rhs: float
    passed: bool
    note: str = ""


@dataclass(frozen=True, slots=True)
class MassPrior:
    """The payload-mass prior of eq (9): ``m_p_min <= m_p <= m_p_max`` in kg, and where it came from."""

    m_p_min: float
    m_p_max: float
    source: str = ""


@dataclass(frozen=True, slots=True)
class InertiaBounds:
    """``lambda_m``, ``lambda_M`` of eq (7) over the swing grid and the prior, and where each is attained.

    ``*_at`` are ``(gamma_x, gamma_y, m_p)`` in rad, rad, kg. ``swing_range`` and ``grid_step`` in rad.
    """

    lambda_m: float
    lambda_M: float  # noqa: N815 (the paper's symbol, distinct from lambda_m)
    lambda_m_at: tuple[float, float, float]
    lambda_M_at: tuple[float, float, float]  # noqa: N815
    swing_range: float
    grid_step: float
    grid_points: int


@dataclass(frozen=True, slots=True)
class GainConditions:
    """Every inequality, with the quantities they were computed from.

    ``r`` is ``alpha / k_d`` per axis ``(x, y, z)``; ``zeta`` the barrier lower bounds ``(x, y, z)`` in 1/m^2.
    """

    inequalities: tuple[Inequality, ...]
    inertia: InertiaBounds
    prior: MassPrior
    r: tuple[float, float, float]
    zeta: tuple[float, float, float]

    @property
    def all_passed(self) -> bool:
        return all(c.passed for c in self.inequalities)

    @property
    def failed(self) -> tuple[Inequality, ...]:
        return tuple(c for c in self.inequalities if not c.passed)

    def by_name(self, name: str) -> Inequality:
        """The inequality called ``name``; ``KeyError`` if there is none."""
        for c in self.inequalities:
            if c.name == name:
                return c
        raise KeyError(name)


def default_prior(plant: PlantParams) -> MassPrior:
    """0.5x and 2x the plant's payload mass."""
    lo, hi = DEFAULT_PRIOR_FACTORS
    return MassPrior(
        lo * plant.m_p, hi * plant.m_p, f"{lo:g}x and {hi:g}x the plant's m_p = {plant.m_p:g} kg"
    )


def check_prior(prior: MassPrior) -> None:
    """``ParameterError`` unless ``0 < m_p_min <= m_p_max`` are finite."""
    lo, hi = prior.m_p_min, prior.m_p_max
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ParameterError(f"payload-mass prior must be finite, got [{lo:g}, {hi:g}] kg")
    if lo <= 0.0:
        raise ParameterError(f"payload-mass lower bound must be positive, got {lo:g} kg")
    if hi < lo:
        raise ParameterError(f"payload-mass upper bound {hi:g} kg is below the lower bound {lo:g} kg")


def inertia_bounds(
    plant: PlantParams,
    prior: MassPrior,
    swing_range: float = DEFAULT_SWING_RANGE,
    grid_step: float = DEFAULT_GRID_STEP,
) -> InertiaBounds:
    """``lambda_m``, ``lambda_M`` of ``M_c`` over ``|gamma_x|, |gamma_y| <= swing_range`` (rad) and the prior.

    The grid spans ``[-swing_range, swing_range]`` on each angle with at most ``grid_step`` (rad) between
    points, both ends included; it is searched at ``m_p_min`` for ``lambda_m`` and at ``m_p_max`` for
    ``lambda_M`` (eigenvalues of ``M_c`` are non-decreasing in ``m_p``).
    """
    check_prior(prior)
    if not (math.isfinite(swing_range) and 0.0 < swing_range <= MAX_SWING_RANGE):
        raise ParameterError(
            f"swing range must be in (0, {math.degrees(MAX_SWING_RANGE):g}] deg, got {math.degrees(swing_range):g}"
        )
    if not (math.isfinite(grid_step) and 0.0 < grid_step <= swing_range):
        raise ParameterError(
            f"grid step must be in (0, swing range] deg, got {math.degrees(grid_step):g} deg"
        )
    n = 2 * math.ceil(swing_range / grid_step - 1e-9) + 1
    angles = np.linspace(-swing_range, swing_range, n)

    def eigenvalues(m_p: float) -> np.ndarray:
        p = dataclasses.replace(plant, m_p=m_p)
        gx, gy = np.meshgrid(angles, angles, indexing="ij")  # row-major: index i = i_x * n + i_y
        stack = mass_matrices(gx.ravel(), gy.ravel(), p)
        return np.linalg.eigvalsh(stack)  # ascending per matrix

    low = eigenvalues(prior.m_p_min)[:, 0]
    high = eigenvalues(prior.m_p_max)[:, -1]
    i_min, i_max = int(np.argmin(low)), int(np.argmax(high))
    return InertiaBounds(
        lambda_m=float(low[i_min]),
        lambda_M=float(high[i_max]),
        lambda_m_at=(float(angles[i_min // n]), float(angles[i_min % n]), prior.m_p_min),
        lambda_M_at=(float(angles[i_max // n]), float(angles[i_max % n]), prior.m_p_max),
        swing_range=swing_range,
        grid_step=float(angles[1] - angles[0]),
        grid_points=n,
    )


def _holds(lhs: float, relation: Relation, rhs: float) -> bool:
    if not (math.isfinite(lhs) and math.isfinite(rhs)):
        return False
    if relation == ">":
        return lhs > rhs
    if relation == "<":
        return lhs < rhs
    return abs(lhs - rhs) <= 1e-9 * max(1.0, abs(rhs))


def _ineq(name: str, eq: str, text: str, lhs: float, rel: Relation, rhs: float, note: str = "") -> Inequality:
    return Inequality(name, eq, text, float(lhs), rel, float(rhs), _holds(lhs, rel, rhs), note)


def _sqrt(v: float) -> float:
    """Real square root, NaN for a negative argument (the paper's expression is then undefined)."""
    return math.sqrt(v) if v >= 0.0 else math.nan


def _div(a: float, b: float) -> float:
    return a / b if b != 0.0 else (math.inf if a > 0 else math.nan)


def _beta(r: float, c: float, k: float) -> tuple[float, float]:
    """Roots ``r^2 c -+ r sqrt(r^2 c^2 - k)`` of (75); NaN when they are complex."""
    root = _sqrt(r * r * c * c - k)
    return r * r * c - r * root, r * r * c + r * root


def evaluate(
    gains: Gains,
    plant: PlantParams,
    prior: MassPrior | None = None,
    swing_range: float = DEFAULT_SWING_RANGE,
    grid_step: float = DEFAULT_GRID_STEP,
    initial_error: tuple[float, float, float] | None = None,
) -> GainConditions:
    """All of the paper's gain conditions for ``gains`` on ``plant`` with payload-mass prior ``prior``.

    ``plant`` supplies ``m_q``, ``l``, ``g`` and the swing drag ``c_gx``, ``c_gy`` (N m s/rad); its ``m_p``
    only sets the default prior (``default_prior``). ``initial_error`` (m), when given, adds eq (17).
    """
    prior = default_prior(plant) if prior is None else prior
    ib = inertia_bounds(plant, prior, swing_range, grid_step)
    k = gains
    l, g = plant.l, plant.g
    lam_m, lam_M = ib.lambda_m, ib.lambda_M
    m_lo, m_hi = prior.m_p_min, prior.m_p_max
    mgl_lo, mgl_hi = m_lo * g * l, m_hi * g * l
    c_gx, c_gy = plant.c_gx, plant.c_gy
    kd = (k.k_dx, k.k_dy, k.k_dz)
    r_axes = (k.alpha / k.k_dx, k.alpha / k.k_dy, k.alpha / k.k_dz)
    r = min(r_axes)
    zeta = (2.0 / k.eps_x**2, 2.0 / k.eps_y**2, 2.0 / k.eps_z**2)
    rows: list[Inequality] = []

    if initial_error is not None:
        for axis, eps, e0 in zip("xyz", (k.eps_x, k.eps_y, k.eps_z), initial_error, strict=True):
            rows.append(
                _ineq(
                    f"eps_{axis} (17)",
                    "17",
                    f"eps_{axis} > |{axis}_d - {axis}(0)|",
                    eps,
                    ">",
                    abs(e0),
                    "start inside the overshoot barrier",
                )
            )

    for axis, kp in zip("xyz", (k.k_px, k.k_py, k.k_pz), strict=True):
        rows.append(
            _ineq(
                f"k_p{axis} (32)",
                "32",
                f"k_p{axis} > m_p g l",
                kp,
                ">",
                mgl_hi,
                f"m_p unknown: taken at the prior's upper bound {m_hi:.4g} kg",
            )
        )

    alpha_34 = lam_M / (2.0 * math.sqrt(lam_m * mgl_lo))
    ib_plant = inertia_bounds(plant, MassPrior(plant.m_p, plant.m_p), swing_range, grid_step)
    alpha_34_plant = ib_plant.lambda_M / (2.0 * math.sqrt(ib_plant.lambda_m * plant.m_p * g * l))
    rows.append(
        _ineq(
            "alpha (34)",
            "34",
            "alpha > lambda_M / (2 sqrt(lambda_m m_p g l))",
            k.alpha,
            ">",
            alpha_34,
            f"V >= 0; m_p at the prior's lower bound {m_lo:.4g} kg, lambda over the swing grid and the prior "
            f"(with the plant's m_p = {plant.m_p:.4g} kg known exactly the bound would be {alpha_34_plant:.3g})",
        )
    )

    spread = max(kd) - min(kd)
    rows.append(
        _ineq(
            "k_d equal (49)",
            "49",
            "k_dx = k_dy = k_dz (= alpha / r)",
            spread,
            "=",
            0.0,
            "left side is max(k_d) - min(k_d); r = alpha/k_d per axis: "
            + ", ".join(f"r_{a} = {v:.4g}" for a, v in zip("xyz", r_axes, strict=True))
            + ("" if spread == 0.0 else "; the rows below use the smallest r"),
        )
    )

    k_x = 4.0 * l * l + 2.0 * m_hi * l * l + lam_M
    k_y = 6.0 * l * l + lam_M
    b1, b2 = _beta(r, c_gx, k_x)
    b3, b4 = _beta(r, c_gy, k_y)
    r_term = r * _sqrt((lam_M + 4.0 * m_hi**2) / (2.0 * r - 1.0)) if r > 0.5 else math.nan
    lower_terms = (alpha_34, r_term, b1, b3)
    alpha_lo = max(lower_terms) if all(math.isfinite(v) for v in lower_terms) else math.nan
    complex_note = (
        ""
        if math.isfinite(b1) and math.isfinite(b3)
        else f"; beta_1..beta_4 complex (r^2 c_gx^2 = {r * r * c_gx * c_gx:.3g} vs {k_x:.3g}, "
        f"r^2 c_gy^2 = {r * r * c_gy * c_gy:.3g} vs {k_y:.3g}): no real alpha window"
    )
    rows.append(
        _ineq(
            "alpha lower (49)",
            "49",
            "alpha > max{lambda_M/(2 sqrt(lambda_m m_p g l)), r sqrt((lambda_M + 4 m_p^2)/(2r - 1)), beta_1, beta_3}",
            k.alpha,
            ">",
            alpha_lo,
            f"terms {alpha_34:.4g}, {r_term:.4g}, {b1:.4g}, {b3:.4g} with r = {r:.4g}; the first term is "
            "printed lambda_M/(2 sqrt(lambda_M) m_p g l), read as (34)'s; 4 m_p^2 at the upper bound"
            + ("; r <= 1/2 leaves the r term undefined" if r <= 0.5 else "")
            + complex_note,
        )
    )
    upper_terms = (b2, b4)
    rows.append(
        _ineq(
            "alpha upper (49)",
            "49",
            "alpha < min{beta_2, beta_4}",
            k.alpha,
            "<",
            min(upper_terms) if all(math.isfinite(v) for v in upper_terms) else math.nan,
            "(72) writes eta_4, eta_5 with -alpha^2/(2 r^2) = -k_d^2/2 in place of -k_dg^2/2, i.e. it also "
            "assumes k_dgx = k_dgy = k_d, and (73) needs '< 0' in its last two lines for this window"
            + complex_note,
        )
    )
    for axis, kp, floor in zip("xyz", (k.k_px, k.k_py, k.k_pz), (0.5, 0.5, 0.25), strict=True):
        rows.append(
            _ineq(
                f"k_p{axis} (49)",
                "49",
                f"k_p{axis} > max{{{floor:g}, m_p g l}}",
                kp,
                ">",
                max(floor, mgl_lo),
                f"m_p at the prior's lower bound {m_lo:.4g} kg as printed (an under-bar); (32) needs the true m_p",
            )
        )
    rows.append(
        _ineq(
            "kappa (49)",
            "49",
            "kappa_x, kappa_y, kappa_z > 0",
            min(k.kappa_x, k.kappa_y, k.kappa_z),
            ">",
            0.0,
            "left side is the smallest kappa",
        )
    )

    r_need_x = _div(math.sqrt(k_x), c_gx * c_gx)
    r_need_y = _div(math.sqrt(k_y), c_gy * c_gy)
    rows.append(
        _ineq(
            "r (50)",
            "50",
            "r > max{1/2, sqrt(4 l^2 + 2 m_p l^2 + lambda_M)/c_gx^2, sqrt(6 l^2 + lambda_M)/c_gy^2}",
            r,
            ">",
            max(0.5, r_need_x, r_need_y),
            "evaluated as printed (divides by c_gamma^2); real beta roots need r > "
            f"max(sqrt(...)/c_gx, sqrt(...)/c_gy) = {max(_div(math.sqrt(k_x), c_gx), _div(math.sqrt(k_y), c_gy)):.4g}; "
            f"m_p at the upper bound; r = {r:.4g}",
        )
    )

    eta1 = k.alpha * k.k_dx - 0.5 * k.k_dx**2 - 0.5 * lam_M - 2.0 * m_hi**2
    eta2 = k.alpha * k.k_dy - 0.5 * k.k_dy**2 - 0.5 * lam_M - 0.25 * m_hi**2
    eta3 = k.alpha * k.k_dz - 0.5 * k.k_dz**2 - 0.5 * lam_M - 2.0 * m_hi**2
    swing_x = 0.5 * lam_M + 2.0 * l * l + m_hi * l * l + 0.5 * k.k_dgx**2
    swing_y = 0.5 * lam_M + 3.0 * l * l + 0.5 * k.k_dgy**2
    eta4 = k.alpha * c_gx - swing_x
    eta5 = k.alpha * c_gy - swing_y
    eta6 = 2.0 * k.k_px + 2.0 * k.kappa_x * zeta[0] - 1.0
    eta7 = 2.0 * k.k_py + 2.0 * k.kappa_y * zeta[1] - 1.0
    eta8 = 2.0 * k.k_pz + 2.0 * k.kappa_z * zeta[2] - 0.5
    for i, (value, text, kdv) in enumerate(
        (
            (eta1, "alpha k_dx - k_dx^2/2 - lambda_M/2 - 2 m_p^2 > 0", k.k_dx),
            (eta2, "alpha k_dy - k_dy^2/2 - lambda_M/2 - m_p^2/4 > 0", k.k_dy),
            (eta3, "alpha k_dz - k_dz^2/2 - lambda_M/2 - 2 m_p^2 > 0", k.k_dz),
        ),
        start=1,
    ):
        rows.append(
            _ineq(
                f"eta_{i} (65)",
                "65",
                text,
                value,
                ">",
                0.0,
                f"alpha k_d - k_d^2/2 < 0 whenever k_d > 2 alpha (here k_d = {kdv:g}, 2 alpha = {2 * k.alpha:g}); "
                "m_p at the upper bound",
            )
        )
    rows.append(
        _ineq(
            "eta_4 (65)",
            "65",
            "alpha c_gx - lambda_M/2 - 2 l^2 - m_p l^2 - k_dgx^2/2 > 0",
            eta4,
            ">",
            0.0,
            f"needs a swing drag c_gx > {swing_x / k.alpha:.3g} N m s/rad (plant: {c_gx:g}); m_p at the upper bound",
        )
    )
    rows.append(
        _ineq(
            "eta_5 (65)",
            "65",
            "alpha c_gy - lambda_M/2 - 3 l^2 - k_dgy^2/2 > 0",
            eta5,
            ">",
            0.0,
            f"needs a swing drag c_gy > {swing_y / k.alpha:.3g} N m s/rad (plant: {c_gy:g})",
        )
    )
    zeta_note = "zeta undefined in the paper: taken as min s = 2/eps^2 of the error barrier"
    for i, (value, text, z) in enumerate(
        (
            (eta6, "2 k_px + 2 kappa_x zeta_x - 1 > 0", zeta[0]),
            (eta7, "2 k_py + 2 kappa_y zeta_y - 1 > 0", zeta[1]),
            (eta8, "2 k_pz + 2 kappa_z zeta_z - 1/2 > 0", zeta[2]),
        ),
        start=6,
    ):
        rows.append(_ineq(f"eta_{i} (65)", "65", text, value, ">", 0.0, f"{zeta_note} = {z:.4g} 1/m^2"))

    p14, p25 = -0.5 * k.alpha * k.k_dgx, -0.5 * k.alpha * k.k_dgy
    p_matrix = np.diag([eta1, eta2, eta3, eta4, eta5])
    p_matrix[0, 3] = p_matrix[3, 0] = p14
    p_matrix[1, 4] = p_matrix[4, 1] = p25
    rows.append(
        _ineq(
            "P > 0 (67)",
            "67",
            "lambda_min(P) > 0, P with p_14 = -alpha k_dgx/2, p_25 = -alpha k_dgy/2",
            float(np.linalg.eigvalsh(p_matrix)[0]),
            ">",
            0.0,
            "extra check: (70)-(71) drop p_14, p_25; with them P > 0 also needs "
            f"eta_1 eta_4 > p_14^2 = {p14 * p14:.4g} and eta_2 eta_5 > p_25^2 = {p25 * p25:.4g}",
        )
    )
    return GainConditions(inequalities=tuple(rows), inertia=ib, prior=prior, r=r_axes, zeta=zeta)
