"""The ``docs/reproduction.md`` section "with tuned gains": cases 1-4 under vehicle limits with the gains that
``swingfree tune`` found (``docs/tuned-gains.toml``), beside the paper's published adaptive ``T_a`` and our LQR.

``tuned_section()`` flies every case with the paper's gains and with the tuned ones (and the LQR on case 1),
all through the compiled engine in one batch, as the station flies them (modes and failsafes), and returns the markdown section with a verdict per axis.

Usage: ``.venv/bin/python scripts/tuned_section.py [--gains docs/tuned-gains.toml]`` prints the section.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.batch.tune_report import OUR_LQR_CASE1_T_A, PAPER_ADAPTIVE_T_A, beats
from core.engine import FlightSpec, run_batch
from core.metrics import AXES
from core.params import with_values
from core.scenarios import Scenario, apply_overrides, case

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_GAINS_FILE = ROOT / "docs" / "tuned-gains.toml"
AXIS_LABEL = {"x": "x", "y": "y", "z": "z", "gamma_x": "γx", "gamma_y": "γy"}


def _t_a(v: float) -> str:
    return "not settled" if not math.isfinite(v) else f"{v:.3f}"


def fly_cases(
    tuned: dict[str, float], durations: dict[int, float] | None = None
) -> dict[tuple[int, str], dict[str, float]]:
    """``T_a`` per axis (s, NaN if not settled) of ``(case, "paper"|"tuned"|"lqr")`` under vehicle limits."""
    specs: list[FlightSpec] = []
    keys: list[tuple[int, str]] = []
    for n in (1, 2, 3, 4):
        overrides: dict[str, object] = {"scenario.limits": "vehicle"}
        if durations and n in durations:
            overrides["scenario.duration"] = durations[n]
        sc: Scenario = apply_overrides(case(n), overrides)
        runs = [
            ("paper", sc, "adaptive"),
            ("tuned", dataclasses.replace(sc, gains=with_values(sc.gains, tuned)), "adaptive"),
        ]
        if n == 1:
            runs.append(("lqr", sc, "lqr"))
        for who, s, controller in runs:
            specs.append(FlightSpec(s, controller, 0, station=True))  # as `swingfree fly` flies it
            keys.append((n, who))
    summary = run_batch(specs)
    return {k: {a: float(summary.columns[f"T_a.{a}"][i]) for a in AXES} for i, k in enumerate(keys)}


def tuned_section(gains_file: Path = DEFAULT_GAINS_FILE, durations: dict[int, float] | None = None) -> str:
    """The markdown section; says so plainly when there is no tuned-gains file."""
    head = "## With tuned gains (vehicle limits)\n\n"
    if not gains_file.exists():
        return head + f"No tuned gains yet (`{gains_file.name}` is missing): run `swingfree tune` first.\n"
    tuned = {k: float(v) for k, v in tomllib.loads(gains_file.read_text())["gains"].items()}
    t_a = fly_cases(tuned, durations)
    lines = [
        head,
        f"The gains of `docs/{gains_file.name}` (found by `swingfree tune`: mean over cases 1-4 on sampled plants of "
        "the sum of the five `T_a`) flown on each case's own plant with `scenario.limits=vehicle` (35 deg tilt, "
        "thrust limit), beside the paper's gains on the same plant and the paper's published adaptive `T_a`.",
        "A tuned value is **bold** where it beats the paper's published value.\n",
        "| case | gains | " + " | ".join(AXIS_LABEL[a] for a in AXES) + " |",
        "|---|---|" + "---|" * len(AXES),
    ]
    met = total = 0
    for n in (1, 2, 3, 4):
        paper = PAPER_ADAPTIVE_T_A[n]
        lines.append(f"| {n} | paper (published) | " + " | ".join(f"{v:.3f}" for v in paper) + " |")
        lines.append(
            f"| {n} | paper gains, sim | " + " | ".join(_t_a(t_a[(n, "paper")][a]) for a in AXES) + " |"
        )
        cells = []
        for a, target in zip(AXES, paper, strict=True):
            v = t_a[(n, "tuned")][a]
            ok = beats(v, target)
            met += ok
            total += 1
            cells.append(f"**{_t_a(v)}**" if ok else _t_a(v))
        lines.append(f"| {n} | tuned, sim | " + " | ".join(cells) + " |")
        if n == 1:
            lines.append(
                "| 1 | our LQR (issue 9) | " + " | ".join(f"{v:.3f}" for v in OUR_LQR_CASE1_T_A) + " |"
            )
            lines.append("| 1 | LQR, sim | " + " | ".join(_t_a(t_a[(1, "lqr")][a]) for a in AXES) + " |")
            for a, target in zip(AXES, OUR_LQR_CASE1_T_A, strict=True):
                met += beats(t_a[(1, "tuned")][a], target)
                total += 1
    lines.append(
        f"\nTargets met: **{met} of {total}** (the paper's adaptive `T_a` on all five axes of cases 1-4, and our LQR "
        "on all five axes of case 1; a published 0 is met only by 0)."
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gains", type=Path, default=DEFAULT_GAINS_FILE)
    print(tuned_section(parser.parse_args().gains))


if __name__ == "__main__":
    main()
