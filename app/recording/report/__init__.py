"""The post-flight report: one self-contained HTML file in the manner of the paper's Figs. 3-5 and Table 1.

Figures are rendered with matplotlib's Agg backend and embedded as base64 PNG, styles are inline, and the page
loads nothing from anywhere, so it opens offline from a file or a USB stick. Long logs are decimated for
plotting (min/max per bucket, so peaks and band crossings stay visible); metrics always use every sample.

With several logs the curves are overlaid (one colour per flight, as the paper's blue/red) and the metrics
tables are side by side, the better value of each (metric, axis) cell marked.
"""

from __future__ import annotations

import datetime as dt
import html
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import numpy as np
from numpy.typing import NDArray

from app.recording.logfile import FlightLog, read_log
from app.recording.report.figures import (
    AXIS_LABELS,
    Flight,
    decimate_minmax,
    estimates_figure,
    figure_html,
    forces_figure,
    paths_figure,
    plant_value,
    prepare,
    time_axes_figure,
)
from app.recording.report.tables import (
    SCENARIO_KEYS,
    events_table,
    kv_table,
    legs_section,
    metrics_table,
    param_value,
    scenario_unit,
    scenario_value,
    unit_of,
    verdict_section,
)
from core.metrics import AXES
from core.params import GAIN_NAMES, PLANT_NAMES, Gains, PlantParams

Array = NDArray[np.float64]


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


def render_report(logs: Sequence[FlightLog], metrics: Sequence[dict[str, Any] | None] | None = None) -> str:
    """The report of ``logs`` as one self-contained HTML document (``metrics``: as ``prepare`` takes them)."""
    flights = prepare(logs, metrics)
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
        if f.log.stride > 1:
            parts.append(
                f"<p class='banner'>{html.escape(f.label)}: a long flight ({f.log.rows} ticks): the figures draw "
                f"every {f.log.stride}th tick; the metrics count every tick.</p>"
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
    parts.append(legs_section(flights))
    mass_rows = []
    for f in flights:
        mp = f.metrics.get("mp_hat_final")
        if mp is not None:
            truth = f.metrics.get("true_m_p", plant_value(f, "m_p"))
            mass_rows.append(f"{html.escape(f.label)}: final m̂_p = {mp:.4f} kg (true {truth:.4f} kg)")
    if mass_rows:
        parts.append("<p>" + "<br>".join(mass_rows) + "</p>")
    parts.append("<h2>Figures</h2>")
    parts.append(
        figure_html(
            time_axes_figure(
                flights, ("x", "y", "z"), "Quadrotor position against the target (paper Fig. 3)"
            ),
            "positions",
            "Positions x, y, z with the target (dashed), the band Θ shaded around it and the adjusting time "
            "T<sub>a</sub> marked (dash-dot). Dotted lines: events.",
        )
    )
    parts.append(
        figure_html(
            time_axes_figure(flights, ("gamma_x", "gamma_y"), "Payload swing angles (paper Fig. 3)"),
            "swing angles",
            "Swing angles γ<sub>x</sub>, γ<sub>y</sub> in degrees with the band Θ and T<sub>a</sub>.",
        )
    )
    parts.append(figure_html(forces_figure(flights), "control forces", "Commanded force f, world frame."))
    est = estimates_figure(flights)
    if est is not None:
        parts.append(
            figure_html(est, "mass estimate", "Payload mass estimate against the true mass (dashed).")
        )
    else:
        parts.append("<p>No adaptive estimates in these flights (the LQR estimates nothing).</p>")
    parts.append(
        figure_html(
            paths_figure(flights),
            "paths",
            "Top and side views of the quadrotor and payload paths; the payload from "
            "<code>core.model.payload_position</code> with the log's cable length.",
        )
    )
    parts.append("<h2>Flight</h2>")
    parts.append(kv_table("Scenario", SCENARIO_KEYS, flights, scenario_value, scenario_unit))
    parts.append(kv_table("Plant", PLANT_NAMES, flights, param_value("plant"), unit_of(PlantParams)))
    parts.append(kv_table("Gains (at the start)", GAIN_NAMES, flights, param_value("gains"), unit_of(Gains)))
    parts.append(events_table(flights))
    parts.append(verdict_section(flights))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(
    logs: Sequence[FlightLog | str | Path],
    out: Path,
    metrics: Sequence[dict[str, Any] | None] | None = None,
) -> Path:
    """Render the report of ``logs`` (logs or paths) into ``out`` (written atomically). ``metrics``: each
    log's metrics when known (``metrics.json``), as a decimated log needs; else computed from the log."""
    loaded = [log if isinstance(log, FlightLog) else read_log(log) for log in logs]
    page = render_report(loaded, metrics)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    return out


__all__ = ["Flight", "decimate_minmax", "render_report", "write_report"]
