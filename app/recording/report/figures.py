"""The report's flights and figures: matplotlib (Agg) figures embedded as base64 PNG, decimated for plotting."""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from app.errors import LogError
from app.recording.logfile import FlightLog, require_settling_window
from core.metrics import THRESHOLDS, compute_metrics
from core.model import payload_position
from core.params import PLANT_NAMES, PlantParams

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
    """One log prepared for the report: its metrics (docs/interfaces.md 3.2), label and colour."""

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


def prepare(
    logs: Sequence[FlightLog], metrics: Sequence[dict[str, Any] | None] | None = None
) -> list[Flight]:
    """Metrics, labels and colours for ``logs``; ``LogError`` for a flight too short to settle. ``metrics``:
    a log's metrics already known (``metrics.json``; those of a decimated log must be), else None: computed
    from the log."""
    if not logs:
        raise LogError("no flight log given")
    labels = [f"{log.metadata.get('controller', '?')} / {log.metadata.get('scenario', '?')}" for log in logs]
    for i, label in enumerate(labels):
        if labels.count(label) > 1:
            labels[i] = f"{label} ({log_name(logs[i])})"
    flights = []
    for i, log in enumerate(logs):
        t0 = require_settling_window(log)
        known = metrics[i] if metrics is not None and i < len(metrics) else None
        if known is not None:
            m = dict(known)
        else:
            thresholds = log.metadata.get("thresholds")
            m = compute_metrics(
                log.measured, t0=t0, thresholds=thresholds if isinstance(thresholds, dict) else None
            )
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


def figure_html(fig: Figure, alt: str, caption: str) -> str:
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


def slack_intervals(f: Flight) -> list[tuple[float, float]]:
    """The ``[start, end]`` times (s) of the runs of ticks whose ``slack`` column is true (none without one)."""
    if "slack" not in f.log.frame.columns:
        return []
    slack = f.log.frame["slack"].to_numpy(dtype=bool)
    t = f.col("t")
    edges = np.flatnonzero(np.diff(np.concatenate(([0], slack.astype(np.int8), [0]))))
    return [(float(t[a]), float(t[b - 1])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


#: The phases of a mission shaded in the time figures (the legs, ``track``, are not).
PHASE_COLORS = {
    "ground": "#7f7f7f", "takeoff": "#1f77b4", "lift": "#17becf", "setdown": "#9467bd", "offset": "#bcbd22",
    "landing": "#8c564b",
}  # fmt: skip


def phase_intervals(f: Flight) -> list[tuple[str, float, float]]:
    """The ``(phase, start, end)`` runs (s) of a mission's phases other than the legs (none without them)."""
    modes = f.log.frame["mode"].to_numpy()
    t = f.col("t")
    edges = np.concatenate(([0], np.flatnonzero(modes[1:] != modes[:-1]) + 1, [modes.size]))
    return [
        (str(modes[a]), float(t[a]), float(t[b - 1]))
        for a, b in itertools.pairwise(edges)
        if str(modes[a]) in PHASE_COLORS
    ]


def _mark_events(ax: Axes, flights: Sequence[Flight], label_them: bool) -> None:
    for f in flights:
        for name, a, b in phase_intervals(f):
            ax.axvspan(a, max(b, a + 1e-3), color=PHASE_COLORS[name], alpha=0.12, linewidth=0)
            if label_them:
                ax.annotate(
                    name, xy=(a, 0.5), xycoords=("data", "axes fraction"), xytext=(2, 0),
                    textcoords="offset points", fontsize=7, color=PHASE_COLORS[name], rotation=90, va="center",
                )  # fmt: skip
        for k, (a, b) in enumerate(slack_intervals(f)[:MAX_EVENT_LINES]):
            ax.axvspan(a, max(b, a + 1e-3), color="#d62728", alpha=0.15, linewidth=0, label=None)
            if label_them and k == 0:
                ax.annotate(
                    "cable slack",
                    xy=(a, 0.0),
                    xycoords=("data", "axes fraction"),
                    xytext=(2, 2),
                    textcoords="offset points",
                    fontsize=7,
                    color="#d62728",
                    va="bottom",
                )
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


def time_axes_figure(flights: Sequence[Flight], axes: Sequence[str], title: str) -> Figure:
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


def forces_figure(flights: Sequence[Flight]) -> Figure:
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


def plant_value(f: Flight, name: str) -> float:
    plant = f.meta.get("plant") or {}
    v = plant.get(name)
    return float(v) if isinstance(v, int | float) else math.nan


def estimates_figure(flights: Sequence[Flight]) -> Figure | None:
    """Mass estimate against the true mass (paper Fig. 5), and the drag estimates against the plant's."""
    adaptive = [f for f in flights if np.isfinite(f.col("mp_hat")).any()]
    if not adaptive:
        return None
    fig = Figure(figsize=(10, 5.2), layout="constrained")
    ax_m, ax_c = fig.subplots(2, 1, sharex=True)
    for f in adaptive:
        t = f.col("t")
        ax_m.plot(*decimate_minmax(t, f.col("mp_hat")), color=f.color, linewidth=1.1, label=f"m̂_p {f.label}")
        true = f.col("true_m_p") if "true_m_p" in f.log.frame else np.full(t.size, plant_value(f, "m_p"))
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
            c = plant_value(f, plant_name)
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


def plant_params(f: Flight) -> PlantParams:
    plant = f.meta.get("plant") or {}
    known = {k: float(v) for k, v in plant.items() if k in PLANT_NAMES and isinstance(v, int | float)}
    try:
        return dataclasses.replace(PlantParams(), **known)
    except (TypeError, ValueError):
        return PlantParams()


def payload_path(f: Flight, idx: NDArray[np.int64]) -> Array:
    """Payload positions (m, world frame) at samples ``idx``, from ``core.model.payload_position``."""
    p = plant_params(f)
    q = np.column_stack([f.col(c)[idx] for c in ("x", "y", "z", "gamma_x", "gamma_y")])
    return np.array([payload_position(row, p) for row in q]).reshape(-1, 3)


def paths_figure(flights: Sequence[Flight]) -> Figure:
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
