"""The post-flight report: one self-contained HTML file in the manner of the paper's Figs. 3-5 and Table 1.

Figures are rendered with matplotlib's Agg backend and embedded as base64 PNG, styles are inline, and the page
loads nothing from anywhere, so it opens offline from a file or a USB stick. Long logs are decimated for
plotting (min/max per bucket, so peaks and band crossings stay visible); metrics always use every sample.

With several logs the curves are overlaid (one colour per flight, as the paper's blue/red) and the metrics
tables are side by side, the better value of each (metric, axis) cell marked.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import html
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from app.errors import LogError
from app.recording.logfile import FlightLog, read_log, require_settling_window
from core.log_schema import GAIN_COLUMNS
from core.metrics import AXES, THRESHOLDS, compute_metrics
from core.model import payload_position
from core.params import GAIN_NAMES, PLANT_NAMES, Gains, PlantParams, field_meta

Array = NDArray[np.float64]

COLORS = ("#1f4fd8", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf", "#7f7f7f")
#: Buckets per curve: each keeps its min and max, so at most twice this many points are drawn.
PLOT_BUCKETS = 1500
#: Samples of the quad and payload paths (uniform in time).
PATH_SAMPLES = 3000
#: At most this many event lines are drawn on the time plots (the table lists them all).
MAX_EVENT_LINES = 40
UNITS = {"x": "m", "y": "m", "z": "m", "gamma_x": "deg", "gamma_y": "deg"}
AXIS_LABELS = {"x": "x", "y": "y", "z": "z", "gamma_x": "γx", "gamma_y": "γy"}
DPI = 96


@dataclass(frozen=True)
class Flight:
    """One log prepared for the report: its metrics (INTERFACES.md 3.2), label and colour."""

    log: FlightLog
    label: str
    color: str
    metrics: dict[str, Any]
    t0: float

    @property
    def meta(self) -> dict[str, Any]:
        return self.log.metadata

    def col(self, name: str) -> Array:
        return self.log.frame[name].to_numpy(dtype=np.float64)

    @property
    def events(self) -> list[dict[str, Any]]:
        ev = self.meta.get("events") or []
        return [e for e in ev if isinstance(e, dict) and isinstance(e.get("t"), int | float)]


def prepare(logs: Sequence[FlightLog]) -> list[Flight]:
    """Metrics, labels and colours for ``logs``; ``LogError`` for a flight too short to settle."""
    if not logs:
        raise LogError("no flight log given")
    labels = [f"{log.metadata.get('controller', '?')} / {log.metadata.get('scenario', '?')}" for log in logs]
    for i, label in enumerate(labels):
        if labels.count(label) > 1:
            labels[i] = f"{label} ({log_name(logs[i])})"
    flights = []
    for i, log in enumerate(logs):
        t0 = require_settling_window(log)
        thresholds = log.metadata.get("thresholds")
        m = compute_metrics(log.frame, t0=t0, thresholds=thresholds if isinstance(thresholds, dict) else None)
        if "true_m_p" in log.frame:
            m["true_m_p"] = float(log.frame["true_m_p"].iloc[-1])
        flights.append(Flight(log, labels[i], COLORS[i % len(COLORS)], m, t0))
    return flights


def log_name(log: FlightLog) -> str:
    """The flight folder's name, or the file name for a log outside a flight folder."""
    return log.path.parent.name if log.path.name == "flight.parquet" else log.path.name


# ---------------------------------------------------------------------------------------------- decimation


def decimate_minmax(t: Array, y: Array, buckets: int = PLOT_BUCKETS) -> tuple[Array, Array]:
    """At most ``2 * buckets + 4`` samples of ``(t, y)``: each bucket's minimum and maximum, in time order.

    The first and the last sample are always kept; NaN samples are skipped when a bucket has numbers.
    Short signals come back unchanged.
    """
    n = y.size
    if n <= 2 * buckets + 4:
        return t, y
    size = math.ceil(n / buckets)
    m = (n // size) * size
    picks = [np.array([0, n - 1])]
    for start, block in ((0, y[:m].reshape(-1, size)), (m, y[m:].reshape(1, -1))):
        if block.size == 0:
            continue
        nan = np.isnan(block)
        base = start + np.arange(block.shape[0]) * block.shape[1]
        picks.append(base + np.argmin(np.where(nan, np.inf, block), axis=1))
        picks.append(base + np.argmax(np.where(nan, -np.inf, block), axis=1))
    idx = np.unique(np.concatenate(picks))
    return t[idx], y[idx]


def stride(n: int, samples: int) -> NDArray[np.int64]:
    """Indices of at most ``samples`` evenly spaced samples of ``n``, the last one included."""
    if n <= samples:
        return np.arange(n)
    idx = np.linspace(0, n - 1, samples).round().astype(np.int64)
    return np.unique(idx)


# ----------------------------------------------------------------------------------------------- figures


def _png(fig: Figure) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return data


def _figure_html(fig: Figure, alt: str, caption: str) -> str:
    return (
        f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{_png(fig)}">'
        f"<figcaption>{caption}</figcaption></figure>"
    )


def _signal(f: Flight, axis: str) -> tuple[Array, Array]:
    """Signal of ``axis`` (m, or deg for the swing angles) and its target."""
    y = f.col(axis)
    if axis.startswith("gamma"):
        return np.degrees(y), np.zeros_like(y)
    return y, f.col(f"{axis}_d")


def _band(f: Flight, axis: str) -> float:
    th = f.metrics.get("thresholds") or THRESHOLDS
    return float(th.get(axis, THRESHOLDS[axis]))


def _mark_events(ax: Axes, flights: Sequence[Flight], label_them: bool) -> None:
    for f in flights:
        shown = [e for e in f.events if e.get("kind") not in ("gain_change", "mode_change")]
        shown += [e for e in f.events if e.get("kind") in ("gain_change", "mode_change")]
        for e in shown[:MAX_EVENT_LINES]:
            ax.axvline(float(e["t"]), color=f.color, linestyle=":", linewidth=0.9, alpha=0.7)
            if label_them:
                ax.annotate(
                    str(e.get("kind", "")),
                    xy=(float(e["t"]), 1.0),
                    xycoords=("data", "axes fraction"),
                    xytext=(2, -2),
                    textcoords="offset points",
                    fontsize=7,
                    color=f.color,
                    va="top",
                    rotation=90,
                )


def _time_axes_figure(flights: Sequence[Flight], axes: Sequence[str], title: str) -> Figure:
    """Signals against time with their target, the band ``Theta`` shaded around it and ``T_a`` marked."""
    fig = Figure(figsize=(10, 2.3 * len(axes) + 0.6), layout="constrained")
    subplots = fig.subplots(len(axes), 1, sharex=True, squeeze=False)[:, 0]
    for k, (ax, axis) in enumerate(zip(subplots, axes, strict=True)):
        notes: list[str] = []
        for i, f in enumerate(flights):
            t = f.col("t")
            y, target = _signal(f, axis)
            band = _band(f, axis)
            if i == 0 or not np.array_equal(target, _signal(flights[0], axis)[1]):
                ts, tg = t[stride(t.size, PATH_SAMPLES)], target[stride(t.size, PATH_SAMPLES)]
                ax.fill_between(
                    ts,
                    tg - band,
                    tg + band,
                    color=f.color if i else "#888888",
                    alpha=0.13,
                    linewidth=0,
                    label=f"Θ = ±{band:g} {UNITS[axis]}" if i == 0 else None,
                )
                ax.plot(
                    ts, tg, color="#333333", linestyle="--", linewidth=0.9, label="target" if i == 0 else None
                )
            td, yd = decimate_minmax(t, y)
            ax.plot(
                td, yd, color=f.color, linewidth=1.1, label=f.label if len(flights) > 1 or k == 0 else None
            )
            t_a = f.metrics["axes"][axis]["T_a"]
            if t_a is None:
                notes.append(f"{f.label}: not settled" if len(flights) > 1 else "not settled")
            else:
                ax.axvline(
                    f.t0 + t_a,
                    color=f.color,
                    linestyle="-.",
                    linewidth=1.0,
                    label=f"T_a = {t_a:.3f} s" + (f" ({f.label})" if len(flights) > 1 else ""),
                )
            if f.t0 > 0 and i == 0:
                ax.axvspan(
                    float(t[0]),
                    f.t0,
                    color="#000000",
                    alpha=0.04,
                    linewidth=0,
                    label=f"before t0 = {f.t0:g} s (not in the metrics)",
                )
        _mark_events(ax, flights, label_them=k == 0)
        if notes:
            ax.text(
                0.99,
                0.04,
                "\n".join(notes),
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize=9,
                color="#b00020",
                bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "#b00020"},
            )
        ax.set_ylabel(f"{AXIS_LABELS[axis]} ({UNITS[axis]})")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper right", fontsize=7, ncol=2, framealpha=0.8)
    subplots[-1].set_xlabel("t (s)")
    fig.suptitle(title, fontsize=11)
    return fig


def _forces_figure(flights: Sequence[Flight]) -> Figure:
    fig = Figure(figsize=(10, 6.5), layout="constrained")
    subplots = fig.subplots(3, 1, sharex=True)
    for ax, name in zip(subplots, ("f_x", "f_y", "f_z"), strict=True):
        for f in flights:
            td, yd = decimate_minmax(f.col("t"), f.col(name))
            ax.plot(td, yd, color=f.color, linewidth=1.0, label=f.label)
        _mark_events(ax, flights, label_them=False)
        ax.set_ylabel(f"{name} (N)")
        ax.grid(True, alpha=0.3)
    subplots[0].legend(loc="upper right", fontsize=7)
    subplots[-1].set_xlabel("t (s)")
    fig.suptitle("Control forces, world frame (paper Fig. 4)", fontsize=11)
    return fig


def _plant_value(f: Flight, name: str) -> float:
    plant = f.meta.get("plant") or {}
    v = plant.get(name)
    return float(v) if isinstance(v, int | float) else math.nan


def _estimates_figure(flights: Sequence[Flight]) -> Figure | None:
    """Mass estimate against the true mass (paper Fig. 5), and the drag estimates against the plant's."""
    adaptive = [f for f in flights if np.isfinite(f.col("mp_hat")).any()]
    if not adaptive:
        return None
    fig = Figure(figsize=(10, 5.2), layout="constrained")
    ax_m, ax_c = fig.subplots(2, 1, sharex=True)
    for f in adaptive:
        t = f.col("t")
        ax_m.plot(*decimate_minmax(t, f.col("mp_hat")), color=f.color, linewidth=1.1, label=f"m̂_p {f.label}")
        true = f.col("true_m_p") if "true_m_p" in f.log.frame else np.full(t.size, _plant_value(f, "m_p"))
        if np.isfinite(true).any():
            idx = stride(t.size, PATH_SAMPLES)
            ax_m.plot(
                t[idx], true[idx], color=f.color, linestyle="--", linewidth=1.0, label=f"true m_p {f.label}"
            )
        for name, plant_name, style in (
            ("cx_hat", "c_x", "-"),
            ("cy_hat", "c_y", "--"),
            ("cz_hat", "c_z", ":"),
        ):
            ax_c.plot(
                *decimate_minmax(t, f.col(name)),
                color=f.color,
                linestyle=style,
                linewidth=1.0,
                label=f"{name} {f.label}",
            )
            c = _plant_value(f, plant_name)
            if math.isfinite(c) and f is adaptive[0]:
                ax_c.axhline(c, color="#555555", linestyle=style, linewidth=0.7)
    ax_m.set_ylabel("payload mass (kg)")
    ax_c.set_ylabel("drag (N s/m)")
    ax_c.set_xlabel("t (s)")
    for ax in (ax_m, ax_c):
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7, ncol=2)
    fig.suptitle("Adaptive estimates (paper Fig. 5); grey lines: the plant's drag", fontsize=11)
    return fig


def _plant_params(f: Flight) -> PlantParams:
    plant = f.meta.get("plant") or {}
    known = {k: float(v) for k, v in plant.items() if k in PLANT_NAMES and isinstance(v, int | float)}
    try:
        return dataclasses.replace(PlantParams(), **known)
    except (TypeError, ValueError):
        return PlantParams()


def payload_path(f: Flight, idx: NDArray[np.int64]) -> Array:
    """Payload positions (m, world frame) at samples ``idx``, from ``core.model.payload_position``."""
    p = _plant_params(f)
    q = np.column_stack([f.col(c)[idx] for c in ("x", "y", "z", "gamma_x", "gamma_y")])
    return np.array([payload_position(row, p) for row in q]).reshape(-1, 3)


def _paths_figure(flights: Sequence[Flight]) -> Figure:
    fig = Figure(figsize=(12, 4.6), layout="constrained")
    ax_top, ax_xz, ax_yz = fig.subplots(1, 3)
    views = (
        (ax_top, 0, 1, "top view", "x (m)", "y (m)"),
        (ax_xz, 0, 2, "side view (x-z)", "x (m)", "z (m)"),
        (ax_yz, 1, 2, "side view (y-z)", "y (m)", "z (m)"),
    )
    for f in flights:
        idx = stride(len(f.log.frame), PATH_SAMPLES)
        quad = np.column_stack([f.col(c)[idx] for c in ("x", "y", "z")])
        pay = payload_path(f, idx)
        target = [f.col(c)[-1] for c in ("x_d", "y_d", "z_d")]
        for ax, a, b, _title, _xl, _yl in views:
            ax.plot(quad[:, a], quad[:, b], color=f.color, linewidth=1.3, label=f"quad {f.label}")
            ax.plot(
                pay[:, a],
                pay[:, b],
                color=f.color,
                linewidth=0.8,
                linestyle="--",
                alpha=0.8,
                label=f"payload {f.label}",
            )
            ax.plot(quad[0, a], quad[0, b], "o", color=f.color, markersize=5)
            ax.plot(target[a], target[b], "x", color="#000000", markersize=8)
    for ax, _a, _b, title, xl, yl in views:
        ax.set_title(title, fontsize=10)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
    ax_top.legend(loc="best", fontsize=7)
    fig.suptitle("Quadrotor (solid) and payload (dashed) paths; o start, x target", fontsize=11)
    return fig


# -------------------------------------------------------------------------------------------------- tables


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


def _kv_table(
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


def _scenario_value(f: Flight, key: str) -> Any:
    if key == "rows":
        return len(f.log.frame)
    if key == "t_end":
        return float(f.col("t")[-1])
    v = f.meta.get(key)
    if key == "q0" and isinstance(v, list) and len(v) == 5:
        return [*v[:3], *(round(math.degrees(a), 3) for a in v[3:])]
    return v


def _scenario_unit(key: str) -> str:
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


def _param_value(group: str) -> Callable[[Flight, str], Any]:
    def get(f: Flight, name: str) -> Any:
        d = f.meta.get(group) or {}
        return d.get(name)

    return get


def _unit_of(cls: type) -> Callable[[str], str]:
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
            result = evaluate(_gains_in_force(f), _plant_params(f), initial_error=e0)  # type: ignore[arg-type]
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


# -------------------------------------------------------------------------------------------------- page

CSS = """
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:24px auto;max-width:1280px;color:#222;
padding:0 16px}
h1{font-size:22px;margin-bottom:4px}h2{font-size:18px;border-bottom:1px solid #ccc;padding-bottom:3px;
margin-top:30px}h3{font-size:15px;margin-bottom:6px}
table{border-collapse:collapse;margin:8px 0 14px;font-size:13px}th,td{border:1px solid #ccc;padding:3px 7px;
text-align:right}th{background:#f2f2f2}caption{caption-side:bottom;text-align:left;font-size:12px;color:#555;
padding-top:4px}td.best{background:#e5f5e0;font-weight:bold}.ns{color:#b00020;font-style:italic}
table.kv td,table.kv th,table.events td,table.cond td{text-align:left}tr.differs td{background:#fff6d6}
tr.bad td{background:#fdeaea}tr.ok td{background:#eef8ee}td.note{font-size:11px;color:#555;max-width:420px}
.warn{color:#8a5300}.fail{color:#b00020;font-weight:bold}.pass{color:#1b6e20;font-weight:bold}
.banner{background:#fff3cd;border:1px solid #e0b000;padding:8px 12px;margin:10px 0}
figure{margin:10px 0 20px}figure img{max-width:100%}figcaption{font-size:12px;color:#555}
.meta{color:#555;font-size:13px}code{font-size:12px}
"""


def render_report(logs: Sequence[FlightLog]) -> str:
    """The report of ``logs`` as one self-contained HTML document."""
    flights = prepare(logs)
    multi = len(flights) > 1
    title = (
        "swingfree comparison: " + " vs ".join(f.label for f in flights)
        if multi
        else f"swingfree flight report: {flights[0].label}"
    )
    sources = ", ".join(html.escape(str(f.log.path)) for f in flights)
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
        f"<p class='meta'>Logs: {sources}. Generated {dt.datetime.now(dt.UTC).isoformat(timespec='seconds')}.</p>",
    ]
    for f in flights:
        if f.meta.get("recovered"):
            parts.append(
                f"<p class='banner'><b>{html.escape(f.label)}: recovered flight.</b> The flight was interrupted "
                f"(the program stopped before it finished); this log was recovered from its journal and ends at "
                f"t = {f.col('t')[-1]:.3f} s.</p>"
            )
    for f in flights:
        unsettled = [AXIS_LABELS[a] for a in AXES if f.metrics["axes"][a]["T_a"] is None]
        if unsettled:
            parts.append(
                f"<p class='banner'>{html.escape(f.label)}: not settled on {', '.join(unsettled)} "
                "(the signal ends outside its band, or less than 1 s of record follows its entry).</p>"
            )
    parts.append("<h2>Metrics (paper Table 1)</h2>")
    parts.append(metrics_table(flights, "steady"))
    parts.append(metrics_table(flights, "tail"))
    mass_rows = []
    for f in flights:
        mp = f.metrics.get("mp_hat_final")
        if mp is not None:
            truth = f.metrics.get("true_m_p", _plant_value(f, "m_p"))
            mass_rows.append(f"{html.escape(f.label)}: final m̂_p = {mp:.4f} kg (true {truth:.4f} kg)")
    if mass_rows:
        parts.append("<p>" + "<br>".join(mass_rows) + "</p>")
    parts.append("<h2>Figures</h2>")
    parts.append(
        _figure_html(
            _time_axes_figure(
                flights, ("x", "y", "z"), "Quadrotor position against the target (paper Fig. 3)"
            ),
            "positions",
            "Positions x, y, z with the target (dashed), the band Θ shaded around it and the adjusting time "
            "T<sub>a</sub> marked (dash-dot). Dotted lines: events.",
        )
    )
    parts.append(
        _figure_html(
            _time_axes_figure(flights, ("gamma_x", "gamma_y"), "Payload swing angles (paper Fig. 3)"),
            "swing angles",
            "Swing angles γ<sub>x</sub>, γ<sub>y</sub> in degrees with the band Θ and T<sub>a</sub>.",
        )
    )
    parts.append(_figure_html(_forces_figure(flights), "control forces", "Commanded force f, world frame."))
    est = _estimates_figure(flights)
    if est is not None:
        parts.append(
            _figure_html(est, "mass estimate", "Payload mass estimate against the true mass (dashed).")
        )
    else:
        parts.append("<p>No adaptive estimates in these flights (the LQR estimates nothing).</p>")
    parts.append(
        _figure_html(
            _paths_figure(flights),
            "paths",
            "Top and side views of the quadrotor and payload paths; the payload from "
            "<code>core.model.payload_position</code> with the log's cable length.",
        )
    )
    parts.append("<h2>Flight</h2>")
    parts.append(_kv_table("Scenario", SCENARIO_KEYS, flights, _scenario_value, _scenario_unit))
    parts.append(_kv_table("Plant", PLANT_NAMES, flights, _param_value("plant"), _unit_of(PlantParams)))
    parts.append(
        _kv_table("Gains (at the start)", GAIN_NAMES, flights, _param_value("gains"), _unit_of(Gains))
    )
    parts.append(events_table(flights))
    parts.append(verdict_section(flights))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(logs: Sequence[FlightLog | str | Path], out: Path) -> Path:
    """Render the report of ``logs`` (logs or paths) into ``out`` (written atomically)."""
    loaded = [log if isinstance(log, FlightLog) else read_log(log) for log in logs]
    page = render_report(loaded)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    return out


__all__ = ["Flight", "decimate_minmax", "render_report", "write_report"]
