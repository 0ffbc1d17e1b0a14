"""``swingfree check-gains``: the paper's sufficient gain conditions for the gains and plant of a case.

Prints every inequality of (17), (32), (34), (49), (50), ``eta_1..eta_8`` (65) and the true positive
definiteness of ``P`` (67), with both sides and PASS/FAIL. It is a report: the exit status is 0 whether the
conditions pass or fail, and 2 only for bad input (unknown ``--set`` key, a value out of range, a bad prior).
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from app.config import load_config, overrides_from
from core.conditions import (
    DEFAULT_GRID_STEP,
    DEFAULT_SWING_RANGE,
    SUFFICIENT_NOT_NECESSARY,
    GainConditions,
    MassPrior,
    default_prior,
    evaluate,
)
from core.params import ParameterError
from core.scenarios import Scenario, apply_overrides, case

NAME = "check-gains"
HELP = (
    "the paper's sufficient gain conditions, each inequality with both sides and PASS/FAIL "
    "(a report: exit status 0 whether they pass or fail, 2 on bad input)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--case", type=int, default=1, help="paper case 1-4 for the plant and start (default 1)")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--json", action="store_true", help="print one JSON object with all conditions")
    p.add_argument(
        "--swing-range",
        type=float,
        default=math.degrees(DEFAULT_SWING_RANGE),
        metavar="DEG",
        help="admissible |gamma_x|, |gamma_y| for lambda_m, lambda_M in deg (default 40)",
    )
    p.add_argument(
        "--grid-step",
        type=float,
        default=math.degrees(DEFAULT_GRID_STEP),
        metavar="DEG",
        help="swing-angle grid step in deg (default 1)",
    )
    p.add_argument(
        "--mp-min", type=float, default=None, metavar="KG", help="payload-mass lower bound (default 0.5 m_p)"
    )
    p.add_argument(
        "--mp-max", type=float, default=None, metavar="KG", help="payload-mass upper bound (default 2 m_p)"
    )


def _scenario(args: argparse.Namespace) -> Scenario:
    overrides = overrides_from(load_config(args.config), args.assignments)
    return apply_overrides(case(args.case), overrides)


def _prior(args: argparse.Namespace, sc: Scenario) -> MassPrior:
    base = default_prior(sc.plant)
    if args.mp_min is None and args.mp_max is None:
        return base
    lo = base.m_p_min if args.mp_min is None else args.mp_min
    hi = base.m_p_max if args.mp_max is None else args.mp_max
    return MassPrior(lo, hi, "--mp-min/--mp-max")


def _number(v: float) -> float | None:
    """A JSON-safe number: NaN and infinities (undefined sides) become null."""
    return v if math.isfinite(v) else None


def conditions_json(res: GainConditions, sc: Scenario) -> dict[str, Any]:
    ib = res.inertia
    return {
        "scenario": sc.name,
        "all_passed": res.all_passed,
        "failed": [c.name for c in res.failed],
        "lambda_m": ib.lambda_m,
        "lambda_M": ib.lambda_M,
        "lambda_m_at": {
            "gamma_x_deg": math.degrees(ib.lambda_m_at[0]),
            "gamma_y_deg": math.degrees(ib.lambda_m_at[1]),
            "m_p": ib.lambda_m_at[2],
        },
        "lambda_M_at": {
            "gamma_x_deg": math.degrees(ib.lambda_M_at[0]),
            "gamma_y_deg": math.degrees(ib.lambda_M_at[1]),
            "m_p": ib.lambda_M_at[2],
        },
        "swing_range_deg": math.degrees(ib.swing_range),
        "grid_step_deg": math.degrees(ib.grid_step),
        "grid_points_per_angle": ib.grid_points,
        "mass_prior": {
            "m_p_min": res.prior.m_p_min,
            "m_p_max": res.prior.m_p_max,
            "source": res.prior.source,
        },
        "r": dict(zip("xyz", res.r, strict=True)),
        "zeta": dict(zip("xyz", res.zeta, strict=True)),
        "conditions": [
            {
                "name": c.name,
                "equation": c.equation,
                "text": c.text,
                "lhs": _number(c.lhs),
                "relation": c.relation,
                "rhs": _number(c.rhs),
                "passed": c.passed,
                "note": c.note,
            }
            for c in res.inequalities
        ],
        "sufficient_not_necessary": SUFFICIENT_NOT_NECESSARY,
    }


def _fmt(v: float) -> str:
    if math.isnan(v):
        return "undefined"
    if math.isinf(v):
        return "inf" if v > 0 else "-inf"
    return f"{v:.4g}"


def conditions_text(res: GainConditions, sc: Scenario) -> str:
    ib = res.inertia
    gx_m, gy_m, mp_m = ib.lambda_m_at
    gx_M, gy_M, mp_M = ib.lambda_M_at
    lines = [
        f"gain conditions for {sc.name}: payload-mass prior [{res.prior.m_p_min:.4g}, {res.prior.m_p_max:.4g}] kg"
        f" ({res.prior.source})",
        f"lambda_m = {ib.lambda_m:.5g} (at gamma = {math.degrees(gx_m):.0f}, {math.degrees(gy_m):.0f} deg,"
        f" m_p = {mp_m:.4g} kg), lambda_M = {ib.lambda_M:.5g} (at {math.degrees(gx_M):.0f},"
        f" {math.degrees(gy_M):.0f} deg, m_p = {mp_M:.4g} kg)",
        f"  over |gamma_x|, |gamma_y| <= {math.degrees(ib.swing_range):g} deg, grid {ib.grid_points} x"
        f" {ib.grid_points} ({math.degrees(ib.grid_step):.3g} deg step)",
        "",
    ]
    text_w = max(len(c.text) for c in res.inequalities)
    text_w = min(text_w, 60)
    name_w = max(len(c.name) for c in res.inequalities) + 2
    header = f"{'name (eq)':<{name_w}}{'condition':<{text_w + 2}}{'left':>11}{'':3}{'right':>11}  result"
    lines += [header, "-" * len(header)]
    for c in res.inequalities:
        text = c.text if len(c.text) <= text_w else c.text[: text_w - 3] + "..."
        lines.append(
            f"{c.name:<{name_w}}{text:<{text_w + 2}}{_fmt(c.lhs):>11} {c.relation} {_fmt(c.rhs):>11}  "
            f"{'PASS' if c.passed else 'FAIL'}"
        )
        if len(c.text) > text_w:
            lines.append(f"{'':{name_w}}full: {c.text}")
        if c.note:
            lines.append(f"{'':{name_w}}note: {c.note}")
    n_fail = len(res.failed)
    lines += [
        "",
        f"{n_fail} of {len(res.inequalities)} conditions fail"
        + (": " + ", ".join(c.name for c in res.failed) if n_fail else "."),
        SUFFICIENT_NOT_NECESSARY,
    ]
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    for flag, value in (("--swing-range", args.swing_range), ("--grid-step", args.grid_step)):
        if not math.isfinite(value):
            raise ParameterError(f"{flag} must be a finite number of degrees, got {value:g}")
    sc = _scenario(args)
    res = evaluate(
        sc.gains,
        sc.plant,
        _prior(args, sc),
        swing_range=math.radians(args.swing_range),
        grid_step=math.radians(args.grid_step),
        initial_error=sc.initial_error(),
    )
    if args.json:
        print(json.dumps(conditions_json(res, sc), indent=2))
    else:
        print(conditions_text(res, sc))
    return 0
