"""After each flight: the metrics table (paper Table 1 layout) beside the previous flight's, and downloads.

Metrics are the ``metrics.json`` object of docs/interfaces.md 3.2: ``T_a`` in s, ``sigma_d`` and ``M_r`` in m for
x, y, z and in degrees for the swing angles. The log, metrics and report (when the recorder wrote one) are
sent from the flight folder to the browser that asks, through viser's file download. Downloads are open to
viewers too (operator mode, ``web.operator_gate``): they only read a saved flight.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

import viser

from core.metrics import AXES
from web.ports import FlightSummaryView, SessionView
from web.style import num

AXIS_LABELS = {
    "x": "x (m)",
    "y": "y (m)",
    "z": "z (m)",
    "gamma_x": "&gamma;<sub>x</sub> (deg)",
    "gamma_y": "&gamma;<sub>y</sub> (deg)",
}
FILES = (
    ("Download log (flight.parquet)", "flight.parquet", viser.Icon.DATABASE),
    ("Download report (report.html)", "report.html", viser.Icon.REPORT),
    ("Download metrics (metrics.json)", "metrics.json", viser.Icon.JSON),
)


def _cell(entry: dict[str, Any] | None, key: str) -> str:
    if entry is None:
        return '<td style="color:#52525b">&ndash;</td>'
    v = entry.get(key)
    if v is None:
        return '<td title="not settled: the signal leaves its band in the last second" style="color:#f5a524">n.s.</td>'
    return f"<td>{num(float(v), 3 if key == 'T_a' else 4)}</td>"


def metrics_html(last: FlightSummaryView | None, previous: FlightSummaryView | None) -> str:
    """Both flights' metrics side by side; an explanatory line before the first flight."""
    if last is None or last.metrics is None:
        return (
            '<div class="sf-note" data-testid="metrics-empty">The metrics of each flight appear here when it '
            "ends (Stop, or its duration), beside those of the flight before.</div>"
        )
    m_now = last.metrics
    m_prev = previous.metrics if previous is not None else None
    head_now = html.escape(last.label)
    head_prev = html.escape(previous.label) if previous is not None else "previous"
    rows = []
    for axis in AXES:
        now = m_now["axes"].get(axis)
        prev = m_prev["axes"].get(axis) if m_prev is not None else None
        cells = "".join(_cell(now, k) + _cell(prev, k) for k in ("T_a", "sigma_d", "M_r"))
        rows.append(f'<tr data-axis="{axis}"><td>{AXIS_LABELS[axis]}</td>{cells}</tr>')
    mass = ""
    mp_now = m_now.get("mp_hat_final")
    if mp_now is not None or (m_prev and m_prev.get("mp_hat_final") is not None):
        mp_prev = m_prev.get("mp_hat_final") if m_prev else None
        truth = m_now.get("true_m_p")
        mass = (
            f'<div class="sf-note" style="margin-top:4px">final m&#770;<sub>p</sub>: {num(mp_now, 4)} kg'
            f" (previous {num(mp_prev, 4)} kg; true {num(truth, 4)} kg)</div>"
        )
    window = html.escape(str(m_now.get("window", "steady")))
    t0 = m_now.get("t0", 0.0)
    return (
        '<div data-testid="metrics">'
        '<table class="sf-table" data-testid="metrics-table"><thead>'
        '<tr><th></th><th colspan="2">T<sub>a</sub> (s)</th><th colspan="2">&sigma;<sub>d</sub></th>'
        '<th colspan="2">M<sub>r</sub></th></tr>'
        f"<tr><th></th>{''.join(f'<th>{a}</th>' for a in ('this', 'prev') * 3)}</tr>"
        f"</thead><tbody>{''.join(rows)}</tbody></table>"
        f'<div class="sf-note" style="margin-top:4px">this = {head_now}; prev = {head_prev}. Window {window}, '
        f"from t<sub>0</sub> = {num(float(t0), 1)} s; n.s. = not settled. Bands &Theta; = 0.08, 0.10, 0.03 m, 3, "
        "3.5 deg.</div>"
        f"{mass}</div>"
    )


class ReviewPanel:
    """Metrics table and download buttons for the last saved flight."""

    def __init__(self, server: viser.ViserServer) -> None:
        gui = server.gui
        self.table = gui.add_html(metrics_html(None, None))
        self.folder = gui.add_html("")
        self.buttons: dict[str, viser.GuiButtonHandle] = {}
        self._folder: Path | None = None
        self._shown: tuple[int, int] | None = None
        for label, name, icon in FILES:
            button = gui.add_button(label, icon=icon, disabled=True, color="gray")
            button.on_click(self._download(name))
            self.buttons[name] = button

    def _download(self, name: str) -> Any:
        def on_click(event: viser.GuiEvent[Any]) -> None:
            folder = self._folder
            if event.client is None or folder is None:
                return
            path = folder / name
            if not path.is_file():
                event.client.add_notification("Not available", f"{path} does not exist", color="red")
                return
            event.client.send_file_download(f"{folder.name}_{name}", path.read_bytes())

        return on_click

    def render(self, v: SessionView) -> None:
        key = (v.last.flight if v.last else 0, v.previous.flight if v.previous else 0)
        if key != self._shown:
            self._shown = key
            self.table.content = metrics_html(v.last, v.previous)
            self._folder = v.last.folder if v.last is not None else None
            self.folder.content = (
                f'<div class="sf-note" data-testid="flight-folder">folder: {html.escape(str(self._folder))}</div>'
                if self._folder is not None
                else ""
            )
        for name, button in self.buttons.items():
            # The recorder may write report.html after the metrics; look again until it is there.
            button.disabled = self._folder is None or not (self._folder / name).is_file()
