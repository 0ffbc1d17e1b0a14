"""The ``docs/reproduction.md`` section on what the attitude lag costs (the paper's Remark 3 assumption).

``attitude_section()`` flies one case on the paper's point plant (the force applied at once) and on the
attitude-lag plant (``core.plant_attitude``: the force realised as ``T b3`` with a 35 deg tilt limit, thrust
saturated at twice the hover weight, and a first-order attitude lag of time constant ``tau``), and returns
the markdown section comparing ``T_a`` per axis. ``tau = 0`` isolates the tilt and thrust limits.

Usage: ``.venv/bin/python scripts/attitude_section.py [--case 1] [--controller adaptive]`` prints the section;
``scripts/reproduce.py`` can call ``attitude_section()`` and paste the string.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.sim.headless import fly_sim
from core.attitude import limit_force
from core.metrics import AXES, compute_metrics
from core.plant_attitude import default_limits
from core.scenarios import apply_overrides, case

DEFAULT_TAUS: tuple[float, ...] = (0.0, 0.05, 0.1, 0.2)


@dataclass(frozen=True, slots=True)
class Run:
    """One flight: its label, ``T_a`` per axis (s, None if not settled), the tail ``M_r`` per axis."""

    label: str
    tau: float | None
    t_a: dict[str, float | None]
    tail_m_r: dict[str, float | None]
    extra: dict[str, Any]


def fly(case_number: int, controller: str, tau: float | None, duration: float | None = None) -> Run:
    """Case ``case_number`` on the point plant (``tau=None``) or the attitude-lag plant with ``tau`` s."""
    # The paper's unlimited command path throughout: the point plant is Remark 3's model, and the attitude
    # plant's own tilt and thrust limits are then the only ones (the vehicle default would limit both).
    overrides: dict[str, object] = {"scenario.limits": "paper"}
    if tau is not None:
        overrides.update({"scenario.plant_model": "attitude", "scenario.attitude_tau": tau})
    if duration is not None:
        overrides["scenario.duration"] = duration
    sc = apply_overrides(case(case_number), overrides)
    result = fly_sim(sc, controller)
    df = result.recorder.frame()
    m = compute_metrics(df, t0=sc.t0)
    extra: dict[str, Any] = {
        "peak_gamma_x": math.degrees(float(df["gamma_x"].abs().max())),
        "peak_gamma_y": math.degrees(float(df["gamma_y"].abs().max())),
        "half_period": math.pi * math.sqrt(sc.plant.l / sc.plant.g),
    }
    if tau is None:  # how much of the point-plant flight asks for more than the vehicle can give
        lim = default_limits(sc.plant)
        forces = df[["f_x", "f_y", "f_z"]].to_numpy()
        beyond = [limit_force(tuple(f), lim)[1] for f in forces]
        tilts = [math.degrees(math.atan2(math.hypot(f[0], f[1]), f[2])) for f in forces]
        dt = float(df["t"].iloc[1] - df["t"].iloc[0])
        extra.update(saturated_s=sum(beyond) * dt, max_tilt_deg=max(tilts))
    label = "point plant (paper, Remark 3)" if tau is None else f"attitude lag, tau = {tau:g} s"
    if tau == 0.0:
        label = "attitude plant, tau = 0 (limits only)"
    return Run(
        label=label,
        tau=tau,
        t_a={a: m["axes"][a]["T_a"] for a in AXES},
        tail_m_r={a: m["axes"][a]["tail"]["M_r"] for a in AXES},
        extra=extra,
    )


def _s(v: float | None) -> str:
    return "not settled" if v is None else f"{v:.2f}"


def _delta(v: float | None, ref: float | None) -> str:
    if v is None or ref is None:
        return "n/a"
    return f"{v - ref:+.2f}"


def attitude_section(
    case_number: int = 1,
    controller: str = "adaptive",
    taus: Sequence[float] = DEFAULT_TAUS,
    heading: str = "##",
    duration: float | None = None,
) -> str:
    """The markdown section (a heading, an explanation, a ``T_a`` table, the differences, notes).

    ``duration`` (s) shortens the flights (tests); None flies the case's own duration.
    """
    t0 = time.perf_counter()
    point = fly(case_number, controller, None, duration)
    runs = [point] + [fly(case_number, controller, tau, duration) for tau in taus]
    wall = time.perf_counter() - t0
    axes = list(AXES)
    names = {"x": "x", "y": "y", "z": "z", "gamma_x": "gamma_x", "gamma_y": "gamma_y"}
    lines = [
        f"{heading} What the attitude lag costs (Remark 3)",
        "",
        "The paper treats the commanded force as applied at once (Remark 3). A real quadrotor turns the force "
        "into an attitude and a thrust, and its attitude loop follows with some lag. swingfree's "
        "attitude-lag plant (`--set scenario.plant_model=attitude --set scenario.attitude_tau=TAU`) realises "
        "the force as `T b3` with a 35 deg tilt limit and the thrust saturated at twice the hover weight "
        "(vertical component kept first), the attitude following its setpoint as a first-order lag of time "
        "constant `tau`. `tau = 0` keeps only the limits.",
        "",
        f"Case {case_number}, {controller} controller, 1 kHz control and physics, `T_a` in s "
        "(docs/interfaces.md 3.2; angles' bands 3 and 3.5 deg):",
        "",
        "| plant | " + " | ".join(f"`T_a` {names[a]}" for a in axes) + " |",
        "|---|" + "---:|" * len(axes),
    ]
    for r in runs:
        lines.append(f"| {r.label} | " + " | ".join(_s(r.t_a[a]) for a in axes) + " |")
    lines += [
        "",
        "Change against the point plant (s; positive = slower):",
        "",
        "| plant | " + " | ".join(names[a] for a in axes) + " |",
        "|---|" + "---:|" * len(axes),
    ]
    for r in runs[1:]:
        lines.append(f"| {r.label} | " + " | ".join(_delta(r.t_a[a], point.t_a[a]) for a in axes) + " |")
    lines += [
        "",
        "Swing: peak over the flight and largest in the last 10 s (`M_r` of the tail), deg:",
        "",
        "| plant | peak gamma_x | peak gamma_y | last 10 s gamma_x | last 10 s gamma_y |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in runs:
        e = r.extra
        lines.append(
            f"| {r.label} | {e['peak_gamma_x']:.1f} | {e['peak_gamma_y']:.1f} | "
            f"{_s(r.tail_m_r['gamma_x'])} | {_s(r.tail_m_r['gamma_y'])} |"
        )
    ex = point.extra
    small = [r for r in runs[1:] if r.tau is not None and r.tau <= 0.1]
    pos_deltas = [
        r.t_a[a] - point.t_a[a]  # type: ignore[operator]
        for r in small
        for a in ("x", "y", "z")
        if r.t_a[a] is not None and point.t_a[a] is not None
    ]
    worst = max(pos_deltas) if pos_deltas else math.nan
    big = [
        f"{a} at tau = {r.tau:g} s ({_delta(r.t_a[a], point.t_a[a])} s)"
        for r in runs[1:]
        for a in ("x", "y", "z")
        if r.t_a[a] is not None and point.t_a[a] is not None and r.t_a[a] - point.t_a[a] > 0.5  # type: ignore[operator]
    ]
    lines += [
        "",
        f"- The limits alone matter little here: the point-plant controller asks for more than they allow for "
        f"{ex['saturated_s']:.2f} s, at the start (largest commanded tilt {ex['max_tilt_deg']:.0f} deg, "
        "from `e_y(0) = 2.5 m`).",
        f"- Up to `tau = 0.1 s` the positions settle at most {worst:.2f} s later than on the point plant."
        if math.isfinite(worst)
        else "- Up to `tau = 0.1 s` the positions do not all settle on both plants, so no delay is given.",
    ]
    if big:
        lines.append(
            "- A slow attitude loop shows: "
            + "; ".join(big)
            + ". The larger swing it leaves pushes the position back out of its band once more."
        )
    lines += [
        "- The lag makes the swing larger at its peak but it decays no slower: the swing's `T_a` moves in "
        f"steps of about half a swing period ({ex['half_period']:.2f} s), as the last excursion beyond the band "
        "moves from one oscillation to the next, so its differences are not a trend.",
        "- Remark 3 (force applied at once) is a fair assumption for this controller at swingfree's default "
        "`tau = 0.05 s`; fly `--set scenario.plant_model=attitude` with your vehicle's attitude time constant "
        "before trusting the point plant's settling times.",
        "",
        f"(Computed by `scripts/attitude_section.py` in {wall:.0f} s.)",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--case", type=int, default=1)
    ap.add_argument("--controller", default="adaptive")
    ap.add_argument("--taus", default=",".join(str(t) for t in DEFAULT_TAUS), help="comma-separated, s")
    args = ap.parse_args(argv)
    taus = [float(t) for t in args.taus.split(",") if t.strip()]
    print(attitude_section(args.case, args.controller, taus))
    return 0


if __name__ == "__main__":
    sys.exit(main())
