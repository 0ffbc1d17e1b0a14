"""The report's HTML tables: metrics (paper Table 1) side by side, scenario, plant, gains, events, gain conditions."""

from __future__ import annotations

import dataclasses
import html
import json
import math
from collections.abc import Callable, Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np
from numpy.typing import NDArray

from app.recording.report.figures import AXIS_LABELS, Flight, plant_params
from core.log_schema import GAIN_COLUMNS
from core.metrics import AXES, leg_metrics
from core.params import GAIN_NAMES, Gains, as_dict, field_meta

Array = NDArray[np.float64]


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return '<span class="ns">not settled</span>'
    if isinstance(v, float) and not math.isfinite(v):
        return "–"
    return f"{v:.{digits}f}"


def _target_value(f: Flight, axis: str) -> float:
    return 0.0 if axis.startswith("gamma") else float(f.col(f"{axis}_d")[-1])


def _score(f: Flight, axis: str, key: str, window: str) -> float:
    """Smaller is better; ``inf`` for missing (not settled) values."""
    entry = f.metrics["axes"][axis]
    v = entry["T_a"] if key == "T_a" else (entry["tail"] if window == "tail" else entry)[key]
    if v is None:
        return math.inf
    if key == "mean":
        target = _target_value(f, axis)
        return abs(v - (math.degrees(target) if axis.startswith("gamma") else target))
    return float(v)


METRIC_ROWS = (
    ("T_a", "T<sub>a</sub> (s)"),
    ("sigma_d", "σ<sub>d</sub> (m, deg)"),
    ("M_r", "M<sub>r</sub> (m, deg)"),
    ("mean", "mean (m, deg)"),
)


def metrics_table(flights: Sequence[Flight], window: str) -> str:
    """A Table-1 layout: one row per metric, one column group per flight with the five axes.

    ``window`` is ``steady`` (from ``T_a`` on) or ``tail`` (the last 10 s). With several flights the best
    value of each (metric, axis) is marked.
    """
    rows = METRIC_ROWS if window == "steady" else METRIC_ROWS[1:]
    head1 = "".join(
        f'<th colspan="{len(AXES)}" style="color:{f.color}">{html.escape(f.label)}</th>' for f in flights
    )
    head2 = "".join(f"<th>{AXIS_LABELS[a]}</th>" for _ in flights for a in AXES)
    body = []
    for key, label in rows:
        cells = []
        for f in flights:
            for axis in AXES:
                entry = f.metrics["axes"][axis]
                v = entry["T_a"] if key == "T_a" else (entry["tail"] if window == "tail" else entry)[key]
                best = False
                if len(flights) > 1:
                    scores = [_score(g, axis, key, window) for g in flights]
                    mine = _score(f, axis, key, window)
                    best = math.isfinite(mine) and mine == min(scores)
                text = _fmt(v)
                cells.append(f'<td class="best">★ {text}</td>' if best else f"<td>{text}</td>")
        body.append(f"<tr><th>{label}</th>{''.join(cells)}</tr>")
    caption = (
        "Steady window: samples from the adjusting time T<sub>a</sub> on"
        if window == "steady"
        else "Last 10 s of the record"
    )
    mark = (
        " ★ marks the better value of each cell (smaller; for the mean, closer to the target)."
        if len(flights) > 1
        else ""
    )
    return (
        f'<table class="metrics"><caption>{caption}.{mark}</caption>'
        f"<thead><tr><th rowspan=2></th>{head1}</tr><tr>{head2}</tr></thead>"
        f"<tbody>{''.join(body)}</tbody></table>"
    )


def kv_table(
    title: str,
    names: Sequence[str],
    flights: Sequence[Flight],
    value: Callable[[Flight, str], Any],
    unit: Callable[[str], str] | None = None,
) -> str:
    head = "".join(f'<th style="color:{f.color}">{html.escape(f.label)}</th>' for f in flights)
    unit_head = "<th>unit</th>" if unit else ""
    rows = []
    for name in names:
        vals = [value(f, name) for f in flights]
        differ = len(flights) > 1 and len({json.dumps(v, default=str) for v in vals}) > 1
        cls = ' class="differs"' if differ else ""
        cells = "".join(f"<td>{html.escape(_plain(v))}</td>" for v in vals)
        u = f"<td>{html.escape(unit(name))}</td>" if unit else ""
        rows.append(f"<tr{cls}><th>{html.escape(name)}</th>{u}{cells}</tr>")
    return f"<h3>{title}</h3><table class='kv'><thead><tr><th></th>{unit_head}{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"


def _plain(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_plain(x) for x in v) + "]"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_plain(x)}" for k, x in v.items())
    return str(v)


SCENARIO_KEYS = (
    "scenario",
    "controller",
    "source",
    "started_at",
    "duration",
    "t_end",
    "rows",
    "t0",
    "q0",
    "target",
    "disturbance",
    "barrier",
    "barrier_in_z",
    "plant_model",
    "control_rate",
    "physics_rate",
    "recovered",
)


def scenario_value(f: Flight, key: str) -> Any:
    if key == "rows":
        return f.log.rows
    if key == "t_end":
        return float(f.col("t")[-1])
    v = f.meta.get(key)
    if key == "q0" and isinstance(v, list) and len(v) == 5:
        return [*v[:3], *(round(math.degrees(a), 3) for a in v[3:])]
    return v


def scenario_unit(key: str) -> str:
    return {
        "duration": "s",
        "t_end": "s",
        "t0": "s",
        "q0": "m, m, m, deg, deg",
        "target": "m",
        "control_rate": "Hz",
        "physics_rate": "Hz",
        "disturbance": "s, rad/s",
    }.get(key, "")


def param_value(group: str) -> Callable[[Flight, str], Any]:
    def get(f: Flight, name: str) -> Any:
        d = f.meta.get(group) or {}
        return d.get(name)

    return get


def unit_of(cls: type) -> Callable[[str], str]:
    def unit(name: str) -> str:
        try:
            return str(field_meta(cls, name)["unit"])
        except ValueError:
            return ""

    return unit


def events_table(flights: Sequence[Flight]) -> str:
    rows = []
    for f in flights:
        for e in f.events:
            details = e.get("details")
            text = details if isinstance(details, str) else json.dumps(details, sort_keys=True)
            rows.append(
                f"<tr><td style='color:{f.color}'>{html.escape(f.label)}</td><td>{float(e['t']):.3f}</td>"
                f"<td>{html.escape(str(e.get('kind', '')))}</td><td><code>{html.escape(text)}</code></td></tr>"
            )
    if not rows:
        return (
            "<h3>Events</h3><p>No events were recorded (no disturbance, failsafe, gain or mode change).</p>"
        )
    return (
        "<h3>Events</h3><table class='events'><thead><tr><th>flight</th><th>t (s)</th><th>kind</th>"
        f"<th>details</th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _gains_in_force(f: Flight) -> Gains:
    gains = f.meta.get("gains") or {}
    known = {k: float(v) for k, v in gains.items() if k in GAIN_NAMES and isinstance(v, int | float)}
    return dataclasses.replace(Gains(), **known)


def verdict_section(flights: Sequence[Flight]) -> str:
    """The paper's sufficient gain conditions (``core.conditions``) for each flight's initial gains and plant."""
    parts = ["<h2 id='verdict'>Gain-condition verdict</h2>"]
    try:
        from core.conditions import SUFFICIENT_NOT_NECESSARY, evaluate
    except ImportError:
        parts.append(
            "<p class='warn'>VERDICT UNAVAILABLE: this build has no <code>core.conditions</code> "
            "(the paper's sufficient gain conditions).</p>"
        )
        return "".join(parts)
    for f in flights:
        head = f"<h3 style='color:{f.color}'>{html.escape(f.label)}</h3>"
        if f.meta.get("controller") != "adaptive":
            parts.append(
                head + "<p>The conditions concern the adaptive controller (eqs 16-22); this flight used the "
                f"{html.escape(str(f.meta.get('controller')))} controller, so no verdict applies.</p>"
            )
            continue
        try:
            q0, target = f.meta.get("q0"), f.meta.get("target")
            e0 = (
                tuple(float(q0[i]) - float(target[i]) for i in range(3))
                if isinstance(q0, list) and isinstance(target, list)
                else None
            )
            result = evaluate(_gains_in_force(f), plant_params(f), initial_error=e0)  # type: ignore[arg-type]
        except (ValueError, TypeError, ArithmeticError) as exc:
            parts.append(head + f"<p class='warn'>Verdict unavailable: {html.escape(str(exc))}</p>")
            continue
        failed = len(result.failed)
        verdict = (
            "<p class='pass'>All sufficient conditions hold.</p>"
            if result.all_passed
            else f"<p class='fail'>{failed} of {len(result.inequalities)} sufficient conditions fail.</p>"
        )
        changed = [c for c in GAIN_COLUMNS if c in f.log.frame and float(np.ptp(f.col(c))) > 0.0]
        if changed:
            verdict += (
                "<p class='warn'>Evaluated for the gains at the start; "
                f"{', '.join(c.removeprefix('gain_') for c in changed)} changed during the flight.</p>"
            )
        rows = "".join(
            f"<tr class='{'ok' if c.passed else 'bad'}'><td>{html.escape(c.name)}</td>"
            f"<td>({html.escape(c.equation)})</td><td><code>{html.escape(c.text)}</code></td>"
            f"<td>{c.lhs:.4g}</td><td>{html.escape(c.relation)}</td><td>{c.rhs:.4g}</td>"
            f"<td>{'PASS' if c.passed else 'FAIL'}</td><td class='note'>{html.escape(c.note)}</td></tr>"
            for c in result.inequalities
        )
        parts.append(
            head + verdict + "<table class='cond'><thead><tr><th>condition</th><th>eq</th><th>inequality</th>"
            "<th>lhs</th><th></th><th>rhs</th><th></th><th>reading</th></tr></thead>"
            f"<tbody>{rows}</tbody></table>"
        )
    parts.append(f"<p class='note'>{html.escape(SUFFICIENT_NOT_NECESSARY)}</p>")
    return "".join(parts)


def legs_section(flights: Sequence[Flight]) -> str:
    """A mission's legs: one table per flight and leg, each a step response counted from the leg's start
    (``core.metrics.leg_metrics``), with its target and the gains it flew where they differ from the start's."""
    parts: list[str] = []
    for f in flights:
        known = f.metrics.get("legs")  # metrics.json's, of every tick (the log may be decimated)
        legs = known if isinstance(known, list) else leg_metrics(f.log.frame, f.metrics.get("thresholds"))
        if not legs:
            continue
        start = as_dict(_gains_in_force(f))
        head = "".join(f"<th>{AXIS_LABELS[a]}</th>" for a in AXES)
        for leg in legs:
            changed = {k: v for k, v in leg["gains"].items() if start.get(k) != v}
            gains = ", ".join(f"{k} = {v:g}" for k, v in changed.items()) or "the flight's"
            target = ", ".join(f"{v:g}" for v in leg["target"])
            rows = []
            for key, label in METRIC_ROWS[:3]:
                cells = "".join(f"<td>{_fmt(leg['axes'][a][key])}</td>" for a in AXES)
                rows.append(f"<tr><th>{label}</th>{cells}</tr>")
            parts.append(
                f"<h3>{html.escape(f.label)}: leg {leg['leg']}, t = {leg['t_start']:.2f} to {leg['t_end']:.2f} s</h3>"
                f'<table class="metrics"><caption>Target ({target}) m; gains: {html.escape(gains)}. Counted from '
                f"the leg's start.</caption><thead><tr><th></th>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
            )
    if not parts:
        return ""
    intro = (
        "<h2>Legs</h2><p>Each leg of the mission is a step response of its own: T<sub>a</sub>, σ<sub>d</sub> and "
        "M<sub>r</sub> from the leg's start against its target. The figures shade the phases around the legs.</p>"
    )
    return intro + "".join(parts)
