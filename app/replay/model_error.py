"""How far a re-flight is from the recorded flight: the model error, in numbers, and the replay's report."""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.recording.logfile import FlightLog
from core.log_schema import FORCE_COLUMNS
from core.metrics import AXES, compute_metrics

POSITION = ("x", "y", "z")
SWING = ("gamma_x", "gamma_y")


def _on_grid(reference: FlightLog, other: FlightLog, column: str) -> tuple[np.ndarray, np.ndarray]:
    """``column`` of both flights at the reference's times inside the other's span (linear interpolation).

    A re-flight's ``t`` is shifted by its ``replay.t_offset`` (a live flight is re-flown from a later tick).
    """
    t_ref = reference.frame["t"].to_numpy(dtype=float)
    replay = other.metadata.get("replay")
    offset = float(replay.get("t_offset", 0.0) or 0.0) if isinstance(replay, dict) else 0.0
    t_oth = other.frame["t"].to_numpy(dtype=float) + offset
    inside = (t_ref >= t_oth[0] - 1e-12) & (t_ref <= t_oth[-1] + 1e-12)
    ref = reference.frame[column].to_numpy(dtype=float)[inside]
    oth = np.interp(t_ref[inside], t_oth, other.frame[column].to_numpy(dtype=float))
    return ref, oth


def model_error(recorded: FlightLog, reflown: FlightLog) -> dict[str, Any]:
    """Differences of ``reflown`` from ``recorded`` on the recorded ticks (where both have data).

    ``rms_position_m`` per axis and ``rms_position_norm_m`` (the RMS distance of the quadrotors, m);
    ``max_position_m`` the largest distance; ``rms_swing_deg`` per angle; ``rms_force_N`` per axis; and
    ``metrics`` the difference of each metric of docs/interfaces.md 3.2 (re-flown minus recorded; None
    where either did not settle).
    """
    pos = [_on_grid(recorded, reflown, c) for c in POSITION]
    d = np.column_stack([b - a for a, b in pos])
    finite = np.isfinite(d).all(axis=1)
    d = d[finite]
    out: dict[str, Any] = {"ticks": int(d.shape[0])}
    out["rms_position_m"] = {c: _rms(d[:, i]) for i, c in enumerate(POSITION)}
    dist = np.sqrt(np.sum(d * d, axis=1)) if d.size else np.zeros(0)
    out["rms_position_norm_m"] = _rms(dist)
    out["max_position_m"] = float(dist.max()) if dist.size else None
    out["rms_swing_deg"] = {}
    for c in SWING:
        a, b = _on_grid(recorded, reflown, c)
        out["rms_swing_deg"][c] = _rms(np.degrees(b - a))
    out["rms_force_N"] = {}
    for c in FORCE_COLUMNS:
        a, b = _on_grid(recorded, reflown, c)
        out["rms_force_N"][c] = _rms(b - a)
    out["metrics"] = metric_differences(recorded, reflown)
    return out


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if x.size else None


def flight_metrics(log: FlightLog) -> dict[str, Any]:
    thresholds = log.metadata.get("thresholds")
    return compute_metrics(
        log.frame,
        t0=float(log.metadata.get("t0", 0.0) or 0.0),
        thresholds=thresholds if isinstance(thresholds, dict) else None,
    )


def metric_differences(recorded: FlightLog, reflown: FlightLog) -> dict[str, dict[str, float | None]]:
    """``{axis: {T_a, sigma_d, M_r}}``: re-flown minus recorded (None where either is None)."""
    a, b = flight_metrics(recorded), flight_metrics(reflown)
    out: dict[str, dict[str, float | None]] = {}
    for axis in AXES:
        row: dict[str, float | None] = {}
        for key in ("T_a", "sigma_d", "M_r"):
            va, vb = a["axes"][axis].get(key), b["axes"][axis].get(key)
            row[key] = None if va is None or vb is None else float(vb) - float(va)
        out[axis] = row
    return out


def _cell(v: float | None, digits: int = 4) -> str:
    if v is None or not math.isfinite(v):
        return "&ndash;"
    return f"{v:.{digits}g}"


def model_error_html(recorded: FlightLog, reflown: Sequence[tuple[str, FlightLog]]) -> str:
    """A table of each re-flight's difference from the recorded flight."""
    rows = []
    for label, log in reflown:
        e = model_error(recorded, log)
        rp, rs, rf = e["rms_position_m"], e["rms_swing_deg"], e["rms_force_N"]
        cells = [
            html.escape(label),
            *(_cell(rp[c]) for c in POSITION),
            _cell(e["rms_position_norm_m"]),
            _cell(e["max_position_m"]),
            *(_cell(rs[c]) for c in SWING),
            *(_cell(rf[c]) for c in FORCE_COLUMNS),
        ]
        rows.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    head = (
        "<tr><th>re-flight</th><th>x (m)</th><th>y (m)</th><th>z (m)</th><th>|p| (m)</th>"
        "<th>max |p| (m)</th><th>γ<sub>x</sub> (deg)</th><th>γ<sub>y</sub> (deg)</th>"
        "<th>f<sub>x</sub> (N)</th><th>f<sub>y</sub> (N)</th><th>f<sub>z</sub> (N)</th></tr>"
    )
    return (
        "<h2>Model error: re-flown against recorded</h2>"
        "<p>RMS differences on the recorded ticks (positions and |p| the quadrotor's; max |p| the largest "
        "distance). The re-flight with the recorded gains measures how far the simulator is from what was "
        "flown; with new gains, how far they change it.</p>"
        f"<table>{head}{''.join(rows)}</table>"
    )


def write_replay_report(flights: Sequence[FlightLog], out: Path) -> Path:
    """The comparison report of [recorded, re-flown ...] with the model-error table after the metrics."""
    from app.recording.report import render_report

    page = render_report(list(flights))
    labels = ["re-flown, recorded gains", *(["re-flown, new gains"] if len(flights) > 2 else [])]
    table = model_error_html(flights[0], list(zip(labels, flights[1:], strict=True)))
    marker = "<h2>Figures</h2>"
    page = (
        page.replace(marker, table + marker, 1)
        if marker in page
        else page.replace("</body>", table + "</body>")
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(out)
    return out
