"""Regenerate ``docs/reproduction.md``: the paper's four cases flown in simulation beside its Tables 1-4.

Run from the repository root: ``.venv/bin/python scripts/reproduce.py [--out FILE]``. It flies cases 1-4 with
the adaptive controller and the LQR baseline (the paper flew the LQR in case 1 only; cases 2-4 are flown for
reference), plus the swapped-``Gamma_z`` reading for the mass estimate, computes the metrics of docs/interfaces.md
3.2 and writes the report. The paper's numbers are typed below as the paper's data (its Tables 1-4, cited in
docs/paper-notes.md); every simulated number and every verdict on a claim is computed by this script.

The report is a list of sections, each a function ``(runs: Runs) -> str`` in ``SECTIONS``. A later section
(e.g. an attitude-lag plant) is one more function appended there; it can fly its own flights through
``Runs.get`` (which accepts ``--set``-style overrides) or its own flight function, and lay out its tables with
``metrics_table``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.sim.headless import fly_sim
from core.controllers.lqr import DEFAULT_Q, DEFAULT_R, NOMINAL_M_P
from core.metrics import AXES, TAIL_SECONDS, THRESHOLDS, compute_metrics
from core.params import SWAPPED_GAMMA_Z, as_dict
from core.scenarios import CASES, Scenario, apply_overrides, case

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_OUT = ROOT / "docs" / "reproduction.md"
#: Every flight of the report flies the paper's unlimited model (``scenario.limits``).
PAPER_LIMITS = "paper"

Vec5 = tuple[float, float, float, float, float]


# --------------------------------------------------------------------------------------------------------------
# The paper's data (Xian, Wang & Yang 2019, Sect. 5, Tables 1-4), typed from the paper. Order x, y, z, gx, gy;
# positions in m, angles in deg, times in s.
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class PaperTable:
    """One controller's row block of a paper table: ``T_a`` (s), ``Sigma_d`` and ``M_r`` (m, deg)."""

    T_a: Vec5
    sigma_d: Vec5
    M_r: Vec5


PAPER_TABLES: dict[int, dict[str, PaperTable]] = {
    1: {
        "adaptive": PaperTable(
            T_a=(4.7850, 7.4950, 4.1920, 3.9610, 9.0190),
            sigma_d=(0.0142, 0.0148, 0.0066, 0.6759, 0.7286),
            M_r=(0.0177, 0.0310, 0.0185, 1.8143, 1.9723),
        ),
        "lqr": PaperTable(
            T_a=(6.7290, 9.0870, 7.4700, 11.4340, 13.5370),
            sigma_d=(0.0167, 0.0250, 0.0069, 0.9836, 1.2965),
            M_r=(0.0435, 0.0650, 0.0161, 2.3038, 3.2150),
        ),
    },
    2: {
        "adaptive": PaperTable(
            T_a=(4.3260, 7.5190, 9.7990, 3.5600, 9.9320),
            sigma_d=(0.0165, 0.0230, 0.0065, 0.4720, 0.5322),
            M_r=(0.0562, 0.0498, 0.0147, 0.9841, 1.5709),
        )
    },
    3: {
        "adaptive": PaperTable(
            T_a=(8.9730, 10.0900, 3.2150, 10.4090, 12.7920),
            sigma_d=(0.0141, 0.0191, 0.0067, 0.7294, 0.7987),
            M_r=(0.0415, 0.0360, 0.0136, 1.9232, 1.9803),
        )
    },
    4: {
        "adaptive": PaperTable(
            T_a=(2.9075, 2.7092, 0.0000, 4.4900, 6.2990),
            sigma_d=(0.0109, 0.0110, 0.0047, 0.6672, 0.4692),
            M_r=(0.0235, 0.0330, 0.0114, 2.0438, 1.0221),
        )
    },
}
#: Final mass estimate and true payload mass in kg (Sect. 5, Figs. 5 and 8).
PAPER_MASS: dict[int, tuple[float, float]] = {1: (0.0743, 0.0761), 2: (0.1825, 0.1789)}
#: "converges to within 2-4 g": the largest estimation error the claim allows, kg.
PAPER_MASS_TOLERANCE = 0.004
#: Case 2: steady-state mean of z, m.
PAPER_CASE2_MEAN_Z = -1.7037
#: Case 3: maximum swing angles (deg) and the time in which they drop to half of it (s).
PAPER_CASE3_PEAK = (23.9, 21.2)
PAPER_CASE3_HALF_TIME = (2.6, 5.2)
#: Case 4: swing peaks the disturbance induced (deg); settling of the swing is Table 4's T_a.
PAPER_CASE4_PEAK = (32.5, 36.0)

#: Verdict rules for the paper's qualitative words, stated in the report.
ABOUT_FACTOR = 1.25  # "about X s" is supported by a simulated time of at most 1.25 X
VARY_T_A_FACTOR = 1.5  # case 2 "does not vary much": T_a within a factor 1.5 of case 1 ...
VARY_SIGMA_FACTOR = 2.0  # ... and the steady sigma_d within a factor 2

SWAPPED_TEXT = ", ".join(f"{k} = {v:g}" for k, v in SWAPPED_GAMMA_Z.items())
UNITS = {"x": "m", "y": "m", "z": "m", "gamma_x": "deg", "gamma_y": "deg"}
AXIS_LABEL = {"x": "x", "y": "y", "z": "z", "gamma_x": "γx", "gamma_y": "γy"}


# --------------------------------------------------------------------------------------------------------------
# Flights
# --------------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Outcome:
    """One simulated flight: its scenario, metrics (docs/interfaces.md 3.2) and the swing angles in deg."""

    scenario: Scenario
    controller: str
    label: str
    metrics: dict[str, Any]
    t: np.ndarray
    gamma_x_deg: np.ndarray
    gamma_y_deg: np.ndarray
    mp_hat_final: float | None
    true_m_p: float
    wall_seconds: float


@dataclass
class Runs:
    """Flights on demand, each flown once. ``durations`` (s per case number) shortens flights for tests."""

    durations: dict[int, float] | None = None
    cache: dict[tuple[Any, ...], Outcome] = field(default_factory=dict)

    def get(
        self, number: int, controller: str, overrides: Sequence[tuple[str, object]] = (), label: str = ""
    ) -> Outcome:
        key = (number, controller, tuple(overrides))
        if key not in self.cache:
            self.cache[key] = self._fly(number, controller, dict(overrides), label)
        return self.cache[key]

    def _fly(self, number: int, controller: str, overrides: dict[str, object], label: str) -> Outcome:
        if self.durations is not None and number in self.durations:
            overrides = {**overrides, "scenario.duration": self.durations[number]}
        # The paper's model: the force applied unlimited and unsupervised (swingfree's default is
        # scenario.limits = vehicle, which the paper did not fly).
        sc = apply_overrides(case(number), {"scenario.limits": PAPER_LIMITS, **overrides})
        start = time.perf_counter()
        result = fly_sim(sc, controller)
        wall = time.perf_counter() - start
        df = result.recorder.frame()
        columns = {name: df[name].to_numpy() for name in df.columns if name != "mode"}
        metrics = compute_metrics(columns, t0=sc.t0)
        return Outcome(
            scenario=sc,
            controller=controller,
            label=label or controller,
            metrics=metrics,
            t=columns["t"],
            gamma_x_deg=np.degrees(columns["gamma_x"]),
            gamma_y_deg=np.degrees(columns["gamma_y"]),
            mp_hat_final=metrics.get("mp_hat_final"),
            true_m_p=sc.plant.m_p,
            wall_seconds=wall,
        )

    def adaptive(self, number: int) -> Outcome:
        return self.get(number, "adaptive")

    def lqr(self, number: int) -> Outcome:
        return self.get(number, "lqr")

    def swapped(self, number: int) -> Outcome:
        overrides = tuple((f"gains.{k}", v) for k, v in SWAPPED_GAMMA_Z.items())
        return self.get(number, "adaptive", overrides, label="adaptive, swapped Gamma_z")


# --------------------------------------------------------------------------------------------------------------
# Measures beyond the metrics
# --------------------------------------------------------------------------------------------------------------
def half_time(t: np.ndarray, angle_deg: np.ndarray, t0: float = 0.0) -> tuple[float, float | None]:
    """``(peak, t_half)``: the largest ``|angle|`` at ``t >= t0`` (deg), and the time after ``t0`` (s) from which
    ``|angle|`` stays below half of it (None if it never does). "Stays", because an oscillation crosses zero
    every half period; the envelope is what halves."""
    keep = t >= t0
    tt, a = t[keep], np.abs(angle_deg[keep])
    peak = float(a.max())
    above = np.flatnonzero(a > 0.5 * peak)
    last = int(above[-1])
    if last == a.size - 1:
        return peak, None
    return peak, float(tt[last + 1] - t0)


def axis_value(m: dict[str, Any], axis: str, key: str, window: str = "steady") -> float | None:
    entry = m["axes"][axis]
    return entry["tail"][key] if window == "tail" else entry[key]


def smaller(a: float | None, b: float | None) -> bool:
    """``a < b`` where None means "not settled" (worse than any number). Two unsettled values are not smaller."""
    if a is None:
        return False
    return b is None or a < b


def within_factor(a: float | None, b: float | None, factor: float) -> bool:
    """``a`` and ``b`` both defined and within ``factor`` of each other (zero only matches zero)."""
    if a is None or b is None:
        return False
    if a == 0.0 or b == 0.0:
        return a == b
    return 1.0 / factor <= a / b <= factor


def verdict(n_ok: int, n_total: int) -> str:
    if n_ok == n_total:
        return "Supported"
    return "Partly supported" if n_ok > 0 else "Not supported"


# --------------------------------------------------------------------------------------------------------------
# Formatting
# --------------------------------------------------------------------------------------------------------------
def cell(v: float | None, digits: int) -> str:
    return "not settled" if v is None else f"{v:.{digits}f}"


def seconds(v: float | None) -> str:
    return "not settled" if v is None else f"{v:.2f} s"


def _digits(axis: str) -> int:
    return 4 if UNITS[axis] == "m" else 3


MetricRow = tuple[str, str, list[str]]


def metric_rows(paper: PaperTable | None, outcome: Outcome, who: str) -> list[MetricRow]:
    """Rows ``(metric, source, cells per axis)`` of one controller: the paper's (when it has one) and the sim's."""
    rows: list[MetricRow] = []
    m = outcome.metrics
    for key, name in (("T_a", "T_a (s)"), ("sigma_d", "σ_d"), ("M_r", "M_r")):
        if paper is not None:
            values = getattr(paper, key)
            rows.append(
                (name, f"paper, {who}", [cell(v, _digits(a)) for a, v in zip(AXES, values, strict=True)])
            )
        label = "sim, " + who + (", steady" if key != "T_a" else "")
        rows.append((name, label, [cell(axis_value(m, a, key), _digits(a)) for a in AXES]))
        if key != "T_a":
            rows.append(
                (
                    name,
                    f"sim, {who}, last {TAIL_SECONDS:g} s",
                    [cell(axis_value(m, a, key, "tail"), _digits(a)) for a in AXES],
                )
            )
    return rows


def metrics_table(rows: Sequence[MetricRow]) -> str:
    """A markdown table: metric, source, then x, y, z (m), γx, γy (deg); rows grouped by metric."""
    header = "| metric | source | " + " | ".join(f"{AXIS_LABEL[a]} ({UNITS[a]})" for a in AXES) + " |"
    lines = [header, "|" + "---|" * (2 + len(AXES))]
    order = {"T_a (s)": 0, "σ_d": 1, "M_r": 2}
    previous = None
    for name, source, cells in sorted(rows, key=lambda r: order.get(r[0], 9)):
        shown = name if name != previous else ""
        previous = name
        lines.append(f"| {shown} | {source} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def case_table(runs: Runs, number: int) -> list[MetricRow]:
    """The side-by-side rows of one case: adaptive and LQR, the paper's values where it has them."""
    paper = PAPER_TABLES.get(number, {})
    rows = metric_rows(paper.get("adaptive"), runs.adaptive(number), "adaptive")
    rows += metric_rows(paper.get("lqr"), runs.lqr(number), "LQR")
    return rows


def git_revision() -> str:
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown (not a git checkout)"
    return f"{rev}" + (" with uncommitted changes" if dirty else "")


# --------------------------------------------------------------------------------------------------------------
# Sections
# --------------------------------------------------------------------------------------------------------------
def section_header(runs: Runs) -> str:
    now = dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return (
        "# Reproduction of Xian, Wang & Yang (2019), Tables 1-4\n\n"
        f"Generated by `scripts/reproduce.py` on {now} at git revision {git_revision()}. "
        "Do not edit by hand: run `.venv/bin/python scripts/reproduce.py` to regenerate it.\n\n"
        "The paper's values are typed into the script from the paper (its Tables 1-4 and Sect. 5 text); every "
        "simulated value and every verdict below is computed from the flights by the script. The simulation is "
        "the paper's 5-DOF model (with the corrected Coriolis matrix) and the controller readings of "
        "`docs/paper-notes.md`; the paper's experiment flew a real quadrotor, so agreement is not expected to be "
        "exact, and where the simulation disagrees the report says so."
    )


def section_settings(runs: Runs) -> str:
    c1 = runs.adaptive(1).scenario
    plant, gains = as_dict(c1.plant), as_dict(c1.gains)
    sc4 = CASES[4]
    dist = sc4.disturbance
    lines = [
        "## Run settings",
        "",
        "Defaults of docs/paper-notes.md section 4 unless stated.",
        "",
        "| item | value |",
        "|---|---|",
        "| plant (case 1, 3, 4) | "
        + ", ".join(f"{k} = {v:g}" for k, v in plant.items())
        + " (kg, m, m/s², N s/m, N m s/rad) |",
        f"| plant (case 2) | m_p = {CASES[2].plant.m_p:g} kg, otherwise as case 1 |",
        "| adaptive gains | " + ", ".join(f"{k} = {v:g}" for k, v in gains.items()) + " |",
        f"| overshoot barrier | {c1.barrier} reading (`s_i = 2 eps^2/(eps^2 - e^2)^2`), s_z in Delta_z: {c1.barrier_in_z} |",
        f"| Gamma_z | literal `diag(mu_mp, mu_z) = diag({gains['mu_mp']:g}, {gains['mu_z']:g})`; the swapped reading "
        f"({SWAPPED_TEXT}) is flown for the mass estimate only |",
        "| initial estimates | c_hat = 0, m_p_hat(0) = 0 |",
        f"| start, target | q0 = ({', '.join(f'{v:g}' for v in c1.q0[:3])}) m, target = ({', '.join(f'{v:g}' for v in c1.target)}) m |",
        f"| case 3 initial swing | ({math.degrees(CASES[3].q0[3]):.1f}, {math.degrees(CASES[3].q0[4]):.1f}) deg, rates 0 |",
        f"| case 4 disturbance | at t = {dist.t if dist else 0:g} s the payload rates jump by ({dist.dgamma_x if dist else 0:g}, "
        f"{dist.dgamma_y if dist else 0:g}) rad/s; metrics from t0 = {sc4.t0:g} s |",
        f"| LQR baseline | linearised at hover, zero drag, nominal m_p = {NOMINAL_M_P:g} kg; Q = diag({', '.join(f'{v:g}' for v in DEFAULT_Q)}), R = diag({', '.join(f'{v:g}' for v in DEFAULT_R)}) |",
        f"| integration | fixed-step RK4, physics {c1.physics_rate:g} Hz, controller {c1.control_rate:g} Hz |",
        f"| command limits | `scenario.limits = {PAPER_LIMITS}`: the paper's model, the controller's force applied "
        "unlimited, no failsafes (swingfree flies `vehicle` by default: tilt and thrust limits, failsafes) |",
        "| durations | "
        + ", ".join(f"case {n}: {runs.adaptive(n).scenario.duration:g} s" for n in sorted(CASES))
        + " |",
        "| metric bands Θ | "
        + ", ".join(f"{AXIS_LABEL[a]} {v:g} {UNITS[a]}" for a, v in THRESHOLDS.items())
        + " |",
        f"| windows | steady: from T_a to the end (docs/interfaces.md 3.2); last {TAIL_SECONDS:g} s of the record |",
    ]
    return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class Claim:
    """One claim of the paper, the simulation's verdict on it, and the evidence in one sentence."""

    claim: str
    verdict: str
    evidence: str


def paper_pairs(axes: Sequence[str]) -> str:
    """The paper's case-1 ``T_a`` of the adaptive controller vs the LQR on ``axes``, as text."""
    a, lq = PAPER_TABLES[1]["adaptive"].T_a, PAPER_TABLES[1]["lqr"].T_a
    return ", ".join(f"{a[AXES.index(ax)]:.2f} vs {lq[AXES.index(ax)]:.2f} s" for ax in axes)


def claims(runs: Runs) -> list[Claim]:
    """Every claim of the paper's Sect. 5, decided by comparisons on the flights."""
    out: list[Claim] = []
    a1, l1 = runs.adaptive(1).metrics, runs.lqr(1).metrics
    t = {(who, ax): axis_value(m, ax, "T_a") for who, m in (("a", a1), ("l", l1)) for ax in AXES}

    xy = [smaller(t["a", ax], t["l", ax]) for ax in ("x", "y")]
    out.append(
        Claim(
            "Faster x/y convergence than the LQR (case 1)",
            verdict(sum(xy), 2),
            f"T_a x {seconds(t['a', 'x'])} vs LQR {seconds(t['l', 'x'])}, "
            f"y {seconds(t['a', 'y'])} vs {seconds(t['l', 'y'])} (paper: {paper_pairs(('x', 'y'))}).",
        )
    )
    sw = [smaller(t["a", ax], t["l", ax]) for ax in ("gamma_x", "gamma_y")]
    out.append(
        Claim(
            "Faster swing suppression than the LQR (case 1)",
            verdict(sum(sw), 2),
            f"T_a γx {seconds(t['a', 'gamma_x'])} vs LQR {seconds(t['l', 'gamma_x'])}, "
            f"γy {seconds(t['a', 'gamma_y'])} vs {seconds(t['l', 'gamma_y'])} (paper: {paper_pairs(('gamma_x', 'gamma_y'))}).",
        )
    )
    for window, words in (("steady", "steady window"), ("tail", f"last {TAIL_SECONDS:g} s")):
        wins = [
            (key, ax)
            for key in ("sigma_d", "M_r")
            for ax in AXES
            if smaller(axis_value(a1, ax, key, window), axis_value(l1, ax, key, window))
        ]
        paper_a, paper_l = PAPER_TABLES[1]["adaptive"], PAPER_TABLES[1]["lqr"]
        paper_wins = sum(
            pa < pl
            for key in ("sigma_d", "M_r")
            for pa, pl in zip(getattr(paper_a, key), getattr(paper_l, key), strict=True)
        )
        symbol = {"sigma_d": "σ_d", "M_r": "M_r"}
        lost = [
            f"{symbol[k]} {AXIS_LABEL[ax]}" for k in ("sigma_d", "M_r") for ax in AXES if (k, ax) not in wins
        ]
        out.append(
            Claim(
                f"Smaller steady-state σ_d and M_r than the LQR (case 1, {words})",
                verdict(len(wins), 2 * len(AXES)),
                f"the adaptive value is smaller in {len(wins)} of {2 * len(AXES)} comparisons (σ_d and M_r on 5 axes)"
                + (f"; not smaller: {', '.join(lost)}" if lost else "")
                + f". The paper's own Table 1 has it smaller in {paper_wins} of 10.",
            )
        )

    for reading, pick in (("literal Γz, the default reading", runs.adaptive), ("swapped Γz", runs.swapped)):
        mass_ok: list[bool] = []
        parts: list[str] = []
        for n in (1, 2):
            outcome = pick(n)
            est = outcome.mp_hat_final
            if est is None:
                mass_ok.append(False)
                parts.append(f"case {n}: no estimate")
                continue
            err = est - outcome.true_m_p
            mass_ok.append(abs(err) <= PAPER_MASS_TOLERANCE)
            parts.append(f"case {n}: {est:.4f} of {outcome.true_m_p:.4f} kg ({1000 * err:+.2f} g)")
        out.append(
            Claim(
                f"The mass estimate converges to within 2-4 g ({reading})",
                verdict(sum(mass_ok), len(mass_ok)),
                "final estimates "
                + "; ".join(parts)
                + f" (supported if off by at most {1000 * PAPER_MASS_TOLERANCE:g} g; "
                "paper: " + ", ".join(f"{e:.4f} of {m:.4f} kg" for e, m in PAPER_MASS.values()) + ").",
            )
        )

    a2 = runs.adaptive(2).metrics
    same_t = [
        within_factor(axis_value(a2, ax, "T_a"), axis_value(a1, ax, "T_a"), VARY_T_A_FACTOR) for ax in AXES
    ]
    same_s = [
        within_factor(axis_value(a2, ax, "sigma_d"), axis_value(a1, ax, "sigma_d"), VARY_SIGMA_FACTOR)
        for ax in AXES
    ]
    p1, p2 = PAPER_TABLES[1]["adaptive"], PAPER_TABLES[2]["adaptive"]
    paper_same = sum(within_factor(b, a, VARY_T_A_FACTOR) for a, b in zip(p1.T_a, p2.T_a, strict=True)) + sum(
        within_factor(b, a, VARY_SIGMA_FACTOR) for a, b in zip(p1.sigma_d, p2.sigma_d, strict=True)
    )
    differ = [f"T_a {AXIS_LABEL[ax]}" for ax, ok in zip(AXES, same_t, strict=True) if not ok] + [
        f"σ_d {AXIS_LABEL[ax]}" for ax, ok in zip(AXES, same_s, strict=True) if not ok
    ]
    mean_z2 = axis_value(a2, "z", "mean")
    mean_z2_window = "steady"
    if mean_z2 is None:
        mean_z2, mean_z2_window = axis_value(a2, "z", "mean", "tail"), f"last {TAIL_SECONDS:g} s"
    out.append(
        Claim(
            "Case 2 (heavier payload): performance does not vary much from case 1",
            verdict(sum(same_t) + sum(same_s), 2 * len(AXES)),
            f"rule: T_a within a factor {VARY_T_A_FACTOR:g} and steady σ_d within a factor {VARY_SIGMA_FACTOR:g} of "
            f"case 1's on each axis; {sum(same_t) + sum(same_s)} of 10 hold"
            + (f" (outside: {', '.join(differ)})" if differ else "")
            + f". The paper's own Tables 1-2 meet this rule in {paper_same} of 10. Mean z over the {mean_z2_window} "
            + (f"window {mean_z2:.4f} m" if mean_z2 is not None else "window undefined")
            + f" (paper, steady: {PAPER_CASE2_MEAN_Z:g} m; target {runs.adaptive(2).scenario.target[2]:g} m).",
        )
    )

    o3 = runs.adaptive(3)
    halves = [half_time(o3.t, o3.gamma_x_deg), half_time(o3.t, o3.gamma_y_deg)]
    ok3 = [
        h is not None and h <= ABOUT_FACTOR * p
        for (_, h), p in zip(halves, PAPER_CASE3_HALF_TIME, strict=True)
    ]
    out.append(
        Claim(
            f"Case 3: the swing drops to half its maximum in about {PAPER_CASE3_HALF_TIME[0]:g} s (γx) and "
            f"{PAPER_CASE3_HALF_TIME[1]:g} s (γy)",
            verdict(sum(ok3), 2),
            "simulated maxima "
            + ", ".join(f"{pk:.1f} deg" for pk, _ in halves)
            + f" (paper {PAPER_CASE3_PEAK[0]:g}, {PAPER_CASE3_PEAK[1]:g}); |γ| stays below half of it from "
            + ", ".join(seconds(h) for _, h in halves)
            + f" after the start (supported if at most {ABOUT_FACTOR:g}x the paper's time).",
        )
    )

    o4 = runs.adaptive(4)
    sc4 = o4.scenario
    settle4 = [axis_value(o4.metrics, ax, "T_a") for ax in ("gamma_x", "gamma_y")]
    paper4 = PAPER_TABLES[4]["adaptive"].T_a[3:]
    ok4 = [s is not None and s <= ABOUT_FACTOR * p for s, p in zip(settle4, paper4, strict=True)]
    peaks4 = [half_time(o4.t, a, sc4.t0)[0] for a in (o4.gamma_x_deg, o4.gamma_y_deg)]
    out.append(
        Claim(
            f"Case 4: after the disturbance the swing settles in {paper4[0]:.2f} s (γx) and {paper4[1]:.2f} s (γy)",
            verdict(sum(ok4), 2),
            f"simulated T_a from t0 = {sc4.t0:g} s: γx {seconds(settle4[0])}, γy {seconds(settle4[1])} "
            f"(supported if at most {ABOUT_FACTOR:g}x the paper's); peaks after the disturbance "
            f"{peaks4[0]:.1f}, {peaks4[1]:.1f} deg (paper about {PAPER_CASE4_PEAK[0]:g}, {PAPER_CASE4_PEAK[1]:g}).",
        )
    )
    return out


def section_claims(runs: Runs) -> str:
    lines = [
        "## The paper's claims",
        "",
        "Each verdict comes from the comparison stated beside it, computed on the flights below.",
        "",
    ]
    lines += [
        f"- **{c.claim}: {c.verdict.lower()}.** {c.evidence[0].upper() + c.evidence[1:]}"
        for c in claims(runs)
    ]
    return "\n".join(lines)


def _case_section(runs: Runs, number: int, title: str, extra: str = "") -> str:
    sc = runs.adaptive(number).scenario
    paper_lqr = (
        ""
        if "lqr" in PAPER_TABLES.get(number, {})
        else " The paper flew the LQR in case 1 only; its rows here are the simulation's, for reference."
    )
    head = (
        f"## Case {number}: {title}\n\n{sc.duration:g} s simulated, metrics from t0 = {sc.t0:g} s.{paper_lqr}"
    )
    return head + "\n\n" + metrics_table(case_table(runs, number)) + ("\n\n" + extra if extra else "")


def section_case1(runs: Runs) -> str:
    return _case_section(runs, 1, "comparison with the LQR (Table 1)")


def section_case2(runs: Runs) -> str:
    return _case_section(runs, 2, "heavier payload, 0.1789 kg (Table 2)")


def section_case3(runs: Runs) -> str:
    o3 = runs.adaptive(3)
    rows = []
    for name, angle, peak, half in (
        ("γx", o3.gamma_x_deg, PAPER_CASE3_PEAK[0], PAPER_CASE3_HALF_TIME[0]),
        ("γy", o3.gamma_y_deg, PAPER_CASE3_PEAK[1], PAPER_CASE3_HALF_TIME[1]),
    ):
        pk, h = half_time(o3.t, angle)
        rows.append(f"| {name} | {peak:g} | {pk:.1f} | {half:g} | {cell(h, 2)} |")
    extra = (
        "Swing halving (the time from the start after which |γ| stays below half its maximum; the paper does not "
        "say whether it counts from the start or from the peak):\n\n"
        "| angle | paper max (deg) | sim max (deg) | paper half time (s) | sim half time (s) |\n|---|---|---|---|---|\n"
        + "\n".join(rows)
    )
    return _case_section(runs, 3, "initial swing (Table 3)", extra)


def section_case4(runs: Runs) -> str:
    o4 = runs.adaptive(4)
    t0 = o4.scenario.t0
    peaks = [half_time(o4.t, a, t0)[0] for a in (o4.gamma_x_deg, o4.gamma_y_deg)]
    extra = (
        f"Swing peaks after the disturbance at {t0:g} s: γx {peaks[0]:.1f} deg, γy {peaks[1]:.1f} deg "
        f"(paper: about {PAPER_CASE4_PEAK[0]:g} and {PAPER_CASE4_PEAK[1]:g} deg; the rate jump of docs/paper-notes.md "
        "section 4 was chosen to give them)."
    )
    return _case_section(runs, 4, "disturbance at 19.5 s (Table 4)", extra)


def section_mass(runs: Runs) -> str:
    lines = [
        "## Final mass estimates",
        "",
        "| case | true m_p (kg) | paper m_p_hat (kg) | sim, literal Γz (kg) | sim, swapped Γz (kg) |",
        "|---|---|---|---|---|",
    ]
    for n in (1, 2):
        lit, sw = runs.adaptive(n), runs.swapped(n)
        paper_est, paper_true = PAPER_MASS[n]
        lines.append(
            f"| {n} | {lit.true_m_p:.4f} | {paper_est:.4f} (of {paper_true:.4f}) | {cell(lit.mp_hat_final, 4)} | "
            f"{cell(sw.mp_hat_final, 4)} |"
        )
    for n in (3, 4):
        lines.append(
            f"| {n} | {runs.adaptive(n).true_m_p:.4f} | not reported | {cell(runs.adaptive(n).mp_hat_final, 4)} | not flown |"
        )
    lines += [
        "",
        f"Literal Γz puts {as_dict(CASES[1].gains)['mu_mp']:g} on the weight estimate `(m_q + m_p_hat) g`; the "
        f"swapped reading ({SWAPPED_TEXT}) is the one docs/paper-notes.md section 2 expects to reproduce the paper's "
        "2-4 g. Estimates are the last sample of each flight.",
    ]
    return "\n".join(lines)


def section_attitude(runs: Runs) -> str:
    """What the paper's Remark 3 (attitude faster than translation) costs: the attitude-lag plant."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # attitude_section.py lies beside this script
    from attitude_section import attitude_section

    return attitude_section(duration=None if runs.durations is None else runs.durations.get(1))


def section_tuned(runs: Runs) -> str:
    """The paper's central claim made true by tuning: cases 1-4 with ``docs/tuned-gains.toml`` (vehicle limits)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # tuned_section.py lies beside this script
    from tuned_section import tuned_section

    return tuned_section(durations=runs.durations)


def section_footer(runs: Runs) -> str:
    n = len(runs.cache)
    wall = sum(o.wall_seconds for o in runs.cache.values())
    return (
        "## About the windows\n\n"
        "For a smooth noise-free signal the deviation equals Θ at the moment it enters the band, so `M_r` over the "
        "steady window (from T_a to the end) is close to Θ by construction; the paper's `M_r` values are well "
        f"below Θ, so it must have measured a later window. Both the steady window and the last {TAIL_SECONDS:g} s "
        "are reported (docs/paper-notes.md section 6).\n\n"
        f"{n} flights, {wall:.1f} s of wall time for the flights."
    )


#: The report, in order. Append a function ``(runs) -> str`` to add a section (e.g. an attitude-lag plant).
SECTIONS: tuple[Callable[[Runs], str], ...] = (
    section_header,
    section_claims,
    section_settings,
    section_case1,
    section_case2,
    section_case3,
    section_case4,
    section_mass,
    section_attitude,
    section_tuned,
    section_footer,
)


def build_report(runs: Runs, sections: Sequence[Callable[[Runs], str]] = SECTIONS) -> str:
    return "\n\n".join(section(runs) for section in sections) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Regenerate docs/reproduction.md from simulated flights.")
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"report file (default {DEFAULT_OUT.relative_to(ROOT)})"
    )
    args = parser.parse_args(argv)
    start = time.perf_counter()
    report = build_report(Runs())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(report)
    print(f"wrote {args.out} in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
