"""The paper's sufficient gain conditions (``core.conditions``), evaluated live for the gains in force.

Evaluating them searches ``M_c`` over a grid of swing angles (about 0.1 s of CPU), so it runs on its own
worker thread, at most once per ``DEBOUNCE`` s, and only when the gains, the plant or the start changed.
The table shows each inequality with both sides and pass/fail, and says that the conditions are sufficient,
not necessary.
"""

from __future__ import annotations

import html
import math
import threading
from typing import Any

import viser

from core.conditions import SUFFICIENT_NOT_NECESSARY, GainConditions, evaluate
from core.params import Gains, PlantParams

DEBOUNCE = 0.3
PASS_COLOR = "#46a758"
FAIL_COLOR = "#e5484d"

Request = tuple[Gains, PlantParams, tuple[float, float, float]]


def _num(v: float) -> str:
    if not math.isfinite(v):
        return "undefined" if math.isnan(v) else ("∞" if v > 0 else "-∞")
    if v != 0.0 and (abs(v) >= 1e4 or abs(v) < 1e-3):
        return f"{v:.3g}"
    return f"{v:.4g}"


def conditions_html(c: GainConditions) -> str:
    """The inequalities as a compact table; the reading of each is in the row's tooltip."""
    n_pass = sum(1 for i in c.inequalities if i.passed)
    rows = []
    for i in c.inequalities:
        mark = (
            f'<span style="color:{PASS_COLOR};font-weight:600">pass</span>'
            if i.passed
            else f'<span style="color:{FAIL_COLOR};font-weight:600">fail</span>'
        )
        tip = html.escape(f"eq ({i.equation}): {i.text}. {i.note}", quote=True)
        rows.append(
            f'<tr title="{tip}"><td style="white-space:nowrap">{html.escape(i.name)}</td>'
            f'<td style="text-align:right;font-variant-numeric:tabular-nums">{_num(i.lhs)}</td>'
            f'<td style="text-align:center">{html.escape(i.relation)}</td>'
            f'<td style="text-align:right;font-variant-numeric:tabular-nums">{_num(i.rhs)}</td>'
            f'<td style="text-align:right">{mark}</td></tr>'
        )
    summary_color = PASS_COLOR if c.all_passed else "#f5a524"
    return (
        '<div class="sf-conditions">'
        f'<div style="margin-bottom:4px"><b style="color:{summary_color}">{n_pass} of {len(c.inequalities)} hold</b>'
        f' <span style="color:#a1a1aa">(hover a row for the inequality and its reading)</span></div>'
        f'<div style="color:#a1a1aa;margin-bottom:6px">{html.escape(SUFFICIENT_NOT_NECESSARY).replace("`", "")}</div>'
        '<table class="sf-table"><thead><tr><th style="text-align:left">condition</th><th>left</th><th></th>'
        f"<th>right</th><th></th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
        f'<div style="color:#71717a;margin-top:4px">payload-mass prior: {html.escape(c.prior.source)}</div>'
        "</div>"
    )


class ConditionsView:
    """An HTML element showing the conditions, refreshed by a worker thread."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.server = server
        self.element = server.gui.add_html(
            '<div class="sf-conditions" style="color:#a1a1aa">evaluating...</div>'
        )
        self.summaries: list[viser.GuiHtmlHandle] = []
        self._lock = threading.Lock()
        self._wanted: Request | None = None
        self._shown: Request | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gain-conditions", daemon=True)
        self._thread.start()

    def add_summary(self) -> viser.GuiHtmlHandle:
        """A one-line summary (how many hold), in the current GUI container, kept up to date."""
        handle = self.server.gui.add_html("")
        self.summaries.append(handle)
        return handle

    def request(
        self, gains: Gains, plant: PlantParams | None, initial_error: tuple[float, float, float]
    ) -> None:
        """Ask for the table for these values (cheap; the worker does the work)."""
        req: Request = (gains, plant if plant is not None else PlantParams(), initial_error)
        with self._lock:
            if req == self._wanted:
                return
            self._wanted = req
        self._wake.set()

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait()
            self._wake.clear()
            if self._stop.wait(DEBOUNCE):
                return
            with self._lock:
                req = self._wanted
            if req is None or req == self._shown:
                continue
            table, summary = self._render(req)
            self.element.content = table
            for handle in self.summaries:
                handle.content = summary
            self._shown = req

    @staticmethod
    def _render(req: Request) -> tuple[str, str]:
        gains, plant, e0 = req
        try:
            c = evaluate(gains, plant, initial_error=e0)
        except Exception as exc:  # shown, not raised: a bad value must not kill the worker
            detail: Any = html.escape(f"{type(exc).__name__}: {exc}")
            text = f'<div class="sf-conditions" style="color:{FAIL_COLOR}">conditions not evaluated: {detail}</div>'
            return text, text
        return conditions_html(c), summary_html(c)


def summary_html(c: GainConditions) -> str:
    """How many of the paper's conditions hold, and which fail, in one short block."""
    n_pass = sum(1 for i in c.inequalities if i.passed)
    color = PASS_COLOR if c.all_passed else "#f5a524"
    failed = ", ".join(html.escape(i.name) for i in c.failed)
    return (
        f'<div class="sf-note" data-testid="conditions-summary"><b style="color:{color}">Paper gain conditions: '
        f"{n_pass} of {len(c.inequalities)} hold</b> (sufficient, not necessary; the table is in the "
        f"<i>Gain conditions</i> tab on the right).{f' Failing: {failed}.' if failed else ''}</div>"
    )
