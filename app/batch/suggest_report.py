"""``report.md`` of ``swingfree suggest`` (``app.batch.suggest``): a readable page of its ``suggest.json``.

The identified plant with its 95 % intervals, then per metric the recorded flight's value, and the current
and the suggested gains' values predicted on the identified plant (``T_a`` in s, angles in deg), then both
gain sets.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from core.metrics import AXES


def _fmt(v: object, digits: int = 3) -> str:
    if v is None:
        return "not settled"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int | float):
        return f"{float(v):.{digits}f}"
    return str(v)


def report_markdown(doc: Mapping[str, Any]) -> str:
    """``report.md`` from the ``suggest.json`` document ``doc``: the finding, the identified plant, and the
    metrics of the current and the suggested gains on it side by side."""
    cur = doc["predicted"]["current"]
    sug = doc["predicted"]["suggested"]
    flown = doc["flown"]["T_a"]
    gains, now = doc["suggested_gains"], doc["current_gains"]
    lines = [
        "# swingfree suggest",
        "",
        f"**{doc['message']}**",
        "",
        f"Flights: {', '.join(doc['flights'])}. Scenario: {doc['scenario']}. Objective: {doc['objective']}. "
        f"{doc['trials']} candidates in {doc['wall_s']:.1f} s (time limit {doc['time_limit_s']:g} s).",
        "",
        "## Identified plant (95 % intervals)",
        "",
        "| parameter | value | 95 % interval | unit |",
        "|---|---|---|---|",
    ]
    for name, e in doc["plant"].items():
        if e["identifiable"] and e["value"] is not None and e["ci"] is not None:
            lines.append(
                f"| {name} | {e['value']:.5g} | [{e['ci'][0]:.5g}, {e['ci'][1]:.5g}] | {e['unit']} |"
            )
        else:
            lines.append(f"| {name} | not identifiable | | {e['unit']} |")
    lines += [
        "",
        "## Predicted on the identified plant",
        "",
        "| metric | flown (recorded) | current | suggested |",
        "|---|---|---|---|",
    ]

    def cell(m: Mapping[str, Any] | None, *keys: str) -> str:
        if m is None:
            return "-"
        v: Any = m
        for k in keys:
            v = v[k]
        return _fmt(v)

    for axis in AXES:
        lines.append(
            f"| T_a {axis} (s) | {_fmt(flown[axis]) if axis in flown else '-'} | {cell(cur, 'T_a', axis)} | "
            f"{cell(sug, 'T_a', axis)} |"
        )
    lines.append(f"| max swing (deg) | | {cell(cur, 'max_swing_deg')} | {cell(sug, 'max_swing_deg')} |")
    lines.append(f"| max tilt (deg) | | {cell(cur, 'max_tilt_deg')} | {cell(sug, 'max_tilt_deg')} |")
    lines.append(f"| score on the identified plant (s) | | {cell(cur, 'score_s')} | {cell(sug, 'score_s')} |")
    lines.append(
        f"| objective over the tuning plants (s) | | {cell(cur, 'objective_s')} | {cell(sug, 'objective_s')} |"
    )
    if "legs" in cur:
        for leg in cur["legs"]:
            for axis in AXES:
                lines.append(
                    f"| leg {leg} T_a {axis} (s) | | {cell(cur, 'legs', leg, axis)} | {cell(sug, 'legs', leg, axis)} |"
                )
        lines.append(f"| mission done | | {cell(cur, 'mission_done')} | {cell(sug, 'mission_done')} |")
    lines += ["", "## Gains", "", "| gain | current | suggested |", "|---|---|---|"]
    for name, value in now.items():
        new = "-" if gains is None else f"{gains[name]:.6g}"
        lines.append(f"| {name} | {value:.6g} | {new} |")
    lines.append("")
    if doc["proposed"]:
        lines.append(
            "Fly them: `swingfree fly --config suggested.toml` (with the flight's own case and settings)."
        )
    else:
        lines.append("Nothing is proposed: no suggested.toml was written.")
    return "\n".join(lines) + "\n"
