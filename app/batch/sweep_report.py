"""``sweep.html``: what a sweep found, in one self-contained page.

A heat map over the first two numeric varied names (the mean over the other names and the samples), a curve
for a single varied name, metric distributions for Monte Carlo (``--random``), the best and the worst rows by
the sum of the five ``T_a`` (an unsettled axis counts as the duration), and the base configuration. A diverged
row (``diverged_at`` set: its state left the model) is left out of the distributions, counted in their title
and marked in the tables: its numbers would measure nothing real.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from matplotlib.figure import Figure

from app.batch.html_page import figure_html, page, table_html
from app.batch.score import T_A_COLUMNS, t_a_total
from core.metrics import AXES

RANKED_ROWS = 5
MAX_TICKS = 12  # labelled ticks per heat-map axis
MAX_LISTED = 8  # values of a varied name listed in full
HEAT_METRICS = (("score", "sum of the five T_a (s)"), ("max_swing_deg", "maximum swing (deg)"))
HIST_METRICS = (*T_A_COLUMNS, "max_swing_deg", "max_tilt_deg", "mp_hat_final")


def _numeric(table: pa.Table, name: str) -> bool:
    return pa.types.is_floating(table.schema.field(name).type)


def _array(table: pa.Table, name: str) -> np.ndarray:
    col = table.column(name)
    if pa.types.is_boolean(col.type):
        return np.asarray(col.to_pylist(), dtype=bool)
    return np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)


def diverged_rows(table: pa.Table) -> np.ndarray:
    """Which rows diverged (bool per row; none for a table written before ``diverged_at`` existed)."""
    if "diverged_at" not in table.column_names:
        return np.zeros(table.num_rows, dtype=bool)
    return np.isfinite(_array(table, "diverged_at"))


def scores(table: pa.Table, duration: float) -> np.ndarray:
    """Sum of the five ``T_a`` per row in s (unsettled axes and not-ok rows count as ``duration``)."""
    cols: dict[str, Any] = {c: _array(table, c) for c in (*T_A_COLUMNS, "ok")}
    return t_a_total(cols, np.full(table.num_rows, duration))


def heat_map(table: pa.Table, x_name: str, y_name: str, metric: np.ndarray, label: str) -> Figure:
    """Mean of ``metric`` on the grid of two varied names (x across, y up)."""
    xs, ys = _array(table, x_name), _array(table, y_name)
    ux, uy = np.unique(xs), np.unique(ys)
    grid = np.full((uy.size, ux.size), np.nan)
    for j, yv in enumerate(uy):
        for i, xv in enumerate(ux):
            sel = (xs == xv) & (ys == yv) & np.isfinite(metric)
            if sel.any():
                grid[j, i] = float(np.mean(metric[sel]))
    fig = Figure(figsize=(6.4, 4.8))
    ax = fig.add_subplot()
    im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis_r")
    sx, sy = max(1, math.ceil(ux.size / MAX_TICKS)), max(1, math.ceil(uy.size / MAX_TICKS))
    ax.set_xticks(range(0, ux.size, sx), [f"{v:.3g}" for v in ux[::sx]], rotation=45 if ux.size > 8 else 0)
    ax.set_yticks(range(0, uy.size, sy), [f"{v:.3g}" for v in uy[::sy]])
    ax.set_xlabel(x_name)
    ax.set_ylabel(y_name)
    fig.colorbar(im, ax=ax, label=label)
    if grid.size <= 144:
        for j in range(uy.size):
            for i in range(ux.size):
                if np.isfinite(grid[j, i]):
                    ax.text(i, j, f"{grid[j, i]:.3g}", ha="center", va="center", fontsize=7, color="w")
    return fig


def curve(table: pa.Table, name: str, metrics: Mapping[str, np.ndarray]) -> Figure:
    """Each metric's mean against one varied name."""
    xs = _array(table, name)
    ux = np.unique(xs)
    fig = Figure(figsize=(7.0, 4.0))
    ax = fig.add_subplot()
    for label, m in metrics.items():
        means = [float(np.nanmean(m[xs == v])) if np.isfinite(m[xs == v]).any() else math.nan for v in ux]
        ax.plot(ux, means, marker="o", label=label)
    ax.set_xlabel(name)
    ax.set_ylabel("s")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def distributions(table: pa.Table, score: np.ndarray) -> Figure:
    """Histograms of the ``T_a`` of each axis, the score and the largest swing and tilt, over the rows that
    did not diverge (how many did is in each title)."""
    names = [*HIST_METRICS, "score"]
    fig = Figure(figsize=(10.0, 6.5))
    axes = fig.subplots(3, 3).ravel()
    kept = ~diverged_rows(table)
    n_diverged = int(np.sum(~kept))
    for ax, name in zip(axes, names, strict=False):
        v = (score if name == "score" else _array(table, name))[kept]
        finite = v[np.isfinite(v)]
        missing = v.size - finite.size
        if finite.size:
            lo, hi = float(finite.min()), float(finite.max())
            # Values that differ only in rounding (every flight at the tilt limit): one bar, not 30 empty bins.
            bins = min(30, max(5, finite.size // 4)) if hi - lo > 1e-9 * max(1.0, abs(hi)) else 1
            ax.hist(finite, bins=bins, color="#1f4fd8", alpha=0.8)
        title = "sum of T_a (s)" if name == "score" else name
        notes = [f"{missing} not settled"] if missing and name.startswith("T_a") else []
        notes += [f"{n_diverged} diverged left out"] if n_diverged else []
        ax.set_title(title + (f" ({'; '.join(notes)})" if notes else ""), fontsize=9)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return fig


def ranked_rows(table: pa.Table, score: np.ndarray, names: list[str]) -> str:
    order = np.argsort(score, kind="stable")
    header = ["flight", *names, *(f"T_a.{a}" for a in AXES), "sum T_a", "max_swing_deg", "ok"]
    diverged_at = (
        _array(table, "diverged_at")
        if "diverged_at" in table.column_names
        else np.full(table.num_rows, np.nan)
    )

    def rows(idx: np.ndarray) -> list[list[Any]]:
        out = []
        for i in idx:
            rec = {
                c: table.column(c)[int(i)].as_py()
                for c in ["flight", *names, *T_A_COLUMNS, "max_swing_deg", "ok"]
            }
            out.append(
                [
                    rec["flight"],
                    *(rec[n] for n in names),
                    *(rec[c] for c in T_A_COLUMNS),
                    float(score[i]),
                    rec["max_swing_deg"] if math.isnan(diverged_at[i]) else "diverged",
                    rec["ok"] if math.isnan(diverged_at[i]) else f"diverged at {diverged_at[i]:.2f} s",
                ]
            )
        return out

    k = min(RANKED_ROWS, table.num_rows)
    return (
        "<h2>Best rows</h2>"
        + table_html(header, rows(order[:k]))
        + "<h2>Worst rows</h2>"
        + table_html(header, rows(order[::-1][:k]))
        + '<p class="note">Ranked by the sum of the five T_a; an unsettled axis (–) counts as the duration. '
        "Fly a row again as a full logged flight: <code>swingfree fly --from-sweep DIR --row N</code>.</p>"
    )


def base_section(info: Mapping[str, Any]) -> str:
    gains = info.get("gains", {})
    plant = info.get("plant", {})
    over = info.get("base_overrides", {})
    parts = [
        "<h2>Base configuration</h2>",
        f"<p>Case {info['case']} ({html.escape(str(info['scenario']))}), controller "
        f"{html.escape(str(info['controller']))}, {info['duration']:g} s per flight.</p>",
    ]
    if over:
        parts.append(table_html(["override", "value"], [[k, v] for k, v in over.items()]))
    parts.append(table_html(["gain", "value"], [[k, v] for k, v in gains.items()]))
    parts.append(table_html(["plant", "value"], [[k, v] for k, v in plant.items()]))
    return "".join(parts)


def _values_text(values: list[Any]) -> str:
    text = [f"{x:g}" if isinstance(x, float) else str(x) for x in values]
    if len(text) <= MAX_LISTED:
        return ", ".join(text)
    return f"{text[0]}, {text[1]}, ..., {text[-1]} ({len(text)} values)"


def render_sweep_report(table: pa.Table, info: Mapping[str, Any]) -> str:
    names = [v["name"] for v in info["vary"]] + [r["name"] for r in info["random"]]
    score = scores(table, float(info["duration"]))
    engine = info.get("engine", {})
    head = [
        f"<p>{table.num_rows} of {info['flights']} flights"
        + (' <b class="bad">(partial: interrupted)</b>' if info.get("partial") else "")
        + f", engine {html.escape(str(engine.get('name')))}, {info.get('flights_per_s')} flights/s, "
        f"{info.get('simulated_s_per_wall_s')} simulated s per wall s, seed {info['seed']}.</p>",
        table_html(
            ["name", "values"],
            [[v["name"], _values_text(v["values"])] for v in info["vary"]]
            + [[r["name"], f"{r['dist']}, {info['samples']} samples per grid point"] for r in info["random"]],
        ),
        f"<p>Rows ok: {int(np.sum(_array(table, 'ok')))} of {table.num_rows}; diverged (the state left the "
        f"model; no metrics): {int(np.sum(diverged_rows(table)))}.</p>",
    ]
    numeric_vary = [v["name"] for v in info["vary"] if _numeric(table, v["name"]) and len(v["values"]) > 1]
    body = list(head)
    if len(numeric_vary) >= 2:
        x_name, y_name = numeric_vary[0], numeric_vary[1]
        body.append("<h2>Heat maps</h2>")
        for key, label in HEAT_METRICS:
            metric = score if key == "score" else _array(table, key)
            body.append(
                figure_html(
                    heat_map(table, x_name, y_name, metric, label),
                    f"heat map of {label}",
                    f"{label}: mean over the other names and samples at each ({x_name}, {y_name})",
                )
            )
    elif len(numeric_vary) == 1:
        metrics = {c: _array(table, c) for c in T_A_COLUMNS}
        body.append("<h2>Adjusting time against " + html.escape(numeric_vary[0]) + "</h2>")
        body.append(
            figure_html(
                curve(table, numeric_vary[0], metrics), "T_a curves", "mean T_a per axis (unsettled omitted)"
            )
        )
    if info["random"]:
        body.append("<h2>Distributions (Monte Carlo)</h2>")
        body.append(
            figure_html(
                distributions(table, score), "metric histograms", "metric distributions over all rows"
            )
        )
    body.append(ranked_rows(table, score, names))
    body.append(base_section(info))
    return page(f"Sweep: case {info['case']}, {info['controller']}", "".join(body))


def write_sweep_report(path: Path, table: pa.Table, info: Mapping[str, Any]) -> Path:
    tmp = path.with_suffix(".html.tmp")
    tmp.write_text(render_sweep_report(table, info))
    tmp.replace(path)
    return path
