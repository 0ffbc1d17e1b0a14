"""``swingfree tune`` on a mission (``--case floor``, ``--mission FILE``): gains that settle the swing of every
leg fastest, floor to floor.

The flights: the mission's scenario on ``samples`` plants (``app.batch.tune.sampled_plants``: the configured
one first), each flown by the compiled station through the mission's phases. A flight's score is
``app.batch.score.mission_score``: the SUM over the legs of every axis's ``T_a`` (x, y, z, ``gamma_x``,
``gamma_y``, counted from the leg's start; unsettled: the leg's ``hold_s``), and a penalty (twice the worst
leg score) for a flight in
which a failsafe acted (the lift, the set-down or anywhere else), that did not finish the mission or is not
``ok``. The candidate's objective aggregates its flights' scores (``--objective``).

Afterwards the configured plant flies the mission with the starting (the paper's) gains and with the tuned
ones; ``tune.json`` records both outcomes per leg (``mission_legs``) and ``tune.html`` tabulates them.
"""

from __future__ import annotations

import dataclasses
import html
import math
from collections.abc import Mapping, Sequence
from typing import Any

from app.batch.html_page import page
from core.engine import FlightSpec, Supervision, run_flight
from core.metrics import AXES
from core.params import Gains
from core.scenarios import Scenario

SWING = ("gamma_x", "gamma_y")


def mission_outcome(sc: Scenario, gains: Gains, supervision: Supervision) -> dict[str, Any]:
    """``sc`` flown with ``gains`` by the compiled station: the mission's outcome (``core.engine``'s
    ``FlightArrays.mission``) with the swing's ``T_a`` of each leg under ``swing_T_a`` (leg number: axis: s or
    None) and their sum (``swing_T_a_sum``, unsettled counted as the leg's ``hold_s``)."""
    flight = run_flight(
        FlightSpec(dataclasses.replace(sc, gains=gains), "adaptive", 0, supervision, station=True)
    )
    out = dict(flight.mission or {})
    legs: list[dict[str, Any]] = out.get("legs_flown") or []  # type: ignore[assignment]
    assert sc.mission is not None
    swing: dict[str, dict[str, float | None]] = {}
    total = 0.0
    for k, leg in enumerate(sc.mission.legs, start=1):
        entry = next((e for e in legs if e["leg"] == k), None)
        values = {a: (entry["axes"][a]["T_a"] if entry is not None else None) for a in SWING}
        swing[str(k)] = values
        total += sum(leg.hold_s if v is None else float(v) for v in values.values())
    out["swing_T_a"] = swing
    out["swing_T_a_sum"] = total
    out["ok"] = bool(flight.summary["ok"])
    return out


def leg_swing(axes: Mapping[str, object]) -> float:
    """A leg's swing ``T_a`` (s): the later of ``gamma_x``'s and ``gamma_y``'s (inf: one did not settle)."""
    return max(math.inf if v is None else float(v) for v in axes.values())  # type: ignore[arg-type]


def beats_on_every_leg(paper: Mapping[str, Any], tuned: Mapping[str, Any]) -> bool:
    """On every leg the tuned flight's swing settles (``leg_swing``) before the paper's (an unsettled paper
    swing is beaten by a settled one), with no failsafe and the mission done."""
    for leg, axes in tuned["swing_T_a"].items():
        t, r = leg_swing(axes), leg_swing(paper["swing_T_a"][leg])
        if not (t < r or (t == r == 0.0)):
            return False
    return tuned.get("failsafes") == 0.0 and tuned.get("done") is True


def mission_lines(results: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """What ``tune`` prints: per leg and swing axis the paper's and the tuned ``T_a`` (s)."""

    def fmt(v: object) -> str:
        return "unsettled" if v is None else f"{float(v):7.3f} s"  # type: ignore[arg-type]

    paper, tuned = results["paper"], results["tuned"]
    lines = []
    for leg, axes in tuned["swing_T_a"].items():
        for axis in axes:
            lines.append(
                f"  leg {leg} {axis:<8} paper {fmt(paper['swing_T_a'][leg][axis])}  tuned {fmt(axes[axis])}"
            )
    for leg, axes in tuned["swing_T_a"].items():
        lines.append(
            f"  leg {leg} swing (the later axis) paper {leg_swing(paper['swing_T_a'][leg]):.3f} s  "
            f"tuned {leg_swing(axes):.3f} s"
        )
    for name in ("paper", "tuned"):
        r = results[name]
        lines.append(
            f"  {name}: failsafes {r.get('failsafes'):g}, mission done {r.get('done')}, "
            f"swing T_a sum {r['swing_T_a_sum']:.3f} s"
        )
    return lines


def mission_report(info: Mapping[str, Any], names: Sequence[str]) -> str:
    """``tune.html`` of a mission: the run, and per leg the paper's and the tuned metrics."""
    results = info["mission_legs"]
    rows = []
    for name in ("paper", "tuned"):
        for entry in results[name].get("legs_flown") or []:
            cells = "".join(
                f"<td>{'' if entry['axes'][a]['T_a'] is None else format(entry['axes'][a]['T_a'], '.3f')}</td>"
                for a in AXES
            )
            rows.append(f"<tr><td>{name}</td><td>{entry['leg']}</td>{cells}</tr>")
    head = "".join(f"<th>T_a.{a} (s)</th>" for a in AXES)
    body = (
        f"<p>Mission {html.escape(str(info['mission']['name']))}: {info['trials']} candidates in "
        f"{info['wall_s']} s, best objective {info['best_objective']} s (sum over legs of the swing's T_a). "
        f"Gains searched: {html.escape(', '.join(names))}. Tuned beats the paper on every leg: "
        f"{info['beats_paper_every_leg']}.</p>"
        f"<table><tr><th>gains</th><th>leg</th>{head}</tr>{''.join(rows)}</table>"
    )
    return page(f"Tune: mission {info['mission']['name']}", body)
