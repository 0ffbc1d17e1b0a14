"""``sweep.html``: what a sweep found, in one self-contained page.

A heat map over the first two numeric varied names (the mean over the other names and the samples), a curve
for a single varied name, metric distributions for Monte Carlo (``--random``), the best and the worst rows by
the sum of the five ``T_a`` (an unsettled axis counts as the duration), and the base configuration. A diverged
row (``diverged_at`` set: its state left the model) is left out of the distributions, counted in their title
and marked in the tables: its numbers would measure nothing real (``app.batch.diverged``). Everything is
gathered from ``sweep.parquet`` a batch of rows at a time (``app.batch.sweep_summary``), so the page costs
the same memory for a million rows as for a thousand.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from app.batch import diverged
from app.batch.html_page import figure_html, page, table_html
from app.batch.score import T_A_COLUMNS
from app.batch.sweep_summary import (
    HEAT_METRICS,
    HIST_METRICS,
    GridMean,
    Histogram,
    Source,
    SweepSummary,
    numeric_names,
    summarise,
)
from core.metrics import AXES

MAX_TICKS = 12  # labelled ticks per heat-map axis
MAX_LISTED = 8  # values of a varied name listed in full


def heat_map(mean: GridMean, x_name: str, y_name: str, label: str) -> Figure:
    """Mean of a metric on the grid of two varied names (x across, y up)."""
    ux, uy, grid = mean.means()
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


def curve(name: str, means: Mapping[str, GridMean]) -> Figure:
    """Each metric's mean against one varied name."""
    fig = Figure(figsize=(7.0, 4.0))
    ax = fig.add_subplot()
    for label, mean in means.items():
        ux, _, grid = mean.means()
        ax.plot(ux, grid[0], marker="o", label=label)
    ax.set_xlabel(name)
    ax.set_ylabel("s")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def distributions(hist: Mapping[str, Histogram], n_diverged: int) -> Figure:
    """Histograms of the ``T_a`` of each axis, the score and the largest swing and tilt, over the rows that
    did not diverge (how many did is in each title)."""
    fig = Figure(figsize=(10.0, 6.5))
    axes = fig.subplots(3, 3).ravel()
    for ax, name in zip(axes, [*HIST_METRICS, "score"], strict=False):
        h = hist[name]
        if h.counts is not None and h.edges is not None:
            ax.hist(h.edges[:-1], bins=h.edges, weights=h.counts, color="#1f4fd8", alpha=0.8)
        title = "sum of T_a (s)" if name == "score" else name
        notes = [f"{h.missing} not settled"] if h.missing and name.startswith("T_a") else []
        notes += [n for n in [diverged.left_out(n_diverged)] if n]
        ax.set_title(title + (f" ({'; '.join(notes)})" if notes else ""), fontsize=9)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    return fig


def ranked_rows(summary: SweepSummary, names: list[str]) -> str:
    header = ["flight", *names, *(f"T_a.{a}" for a in AXES), "sum T_a", "max_swing_deg", "ok"]

    def rows(ranked: list[tuple[float, int, dict[str, Any]]]) -> list[list[Any]]:
        out = []
        for score, _, rec in ranked:
            gone = diverged.label(rec["diverged_at"])
            out.append(
                [
                    rec["flight"],
                    *(rec[n] for n in names),
                    *(rec[c] for c in T_A_COLUMNS),
                    score,
                    rec["max_swing_deg"] if gone is None else "diverged",
                    rec["ok"] if gone is None else gone,
                ]
            )
        return out

    return (
        "<h2>Best rows</h2>"
        + table_html(header, rows(summary.ranked.best))
        + "<h2>Worst rows</h2>"
        + table_html(header, rows(summary.ranked.worst))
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


def render_sweep_report(source: Source, info: Mapping[str, Any]) -> str:
    """The page of the sweep whose table is ``source`` (``sweep.parquet``, or that table in memory)."""
    names = [v["name"] for v in info["vary"]] + [r["name"] for r in info["random"]]
    summary = summarise(source, info)
    engine = info.get("engine", {})
    body = [
        f"<p>{summary.rows} of {info['flights']} flights"
        + (' <b class="bad">(partial: interrupted)</b>' if info.get("partial") else "")
        + f", engine {html.escape(str(engine.get('name')))}, {info.get('flights_per_s')} flights/s, "
        f"{info.get('simulated_s_per_wall_s')} simulated s per wall s, seed {info['seed']}.</p>",
        table_html(
            ["name", "values"],
            [[v["name"], _values_text(v["values"])] for v in info["vary"]]
            + [[r["name"], f"{r['dist']}, {info['samples']} samples per grid point"] for r in info["random"]],
        ),
        f"<p>Rows ok: {summary.ok} of {summary.rows}; diverged (the state left the "
        f"model; no metrics): {summary.diverged}.</p>",
    ]
    axes = numeric_names(source, info)
    if summary.heat:
        body.append("<h2>Heat maps</h2>")
        for key, label in HEAT_METRICS:
            body.append(
                figure_html(
                    heat_map(summary.heat[key], axes[0], axes[1], label),
                    f"heat map of {label}",
                    f"{label}: mean over the other names and samples at each ({axes[0]}, {axes[1]})",
                )
            )
    elif summary.curve:
        body.append("<h2>Adjusting time against " + html.escape(axes[0]) + "</h2>")
        body.append(
            figure_html(curve(axes[0], summary.curve), "T_a curves", "mean T_a per axis (unsettled omitted)")
        )
    if summary.hist:
        body.append("<h2>Distributions (Monte Carlo)</h2>")
        body.append(
            figure_html(
                distributions(summary.hist, summary.diverged),
                "metric histograms",
                "metric distributions over all rows",
            )
        )
    body.append(ranked_rows(summary, names))
    body.append(base_section(info))
    return page(f"Sweep: case {info['case']}, {info['controller']}", "".join(body))


def write_sweep_report(path: Path, source: Source, info: Mapping[str, Any]) -> Path:
    tmp = path.with_suffix(".html.tmp")
    tmp.write_text(render_sweep_report(source, info))
    tmp.replace(path)
    return path
