"""The Gains tab's preview of a change: what the station's guard (``core.gain_guard``) predicts, before *Apply*.

A preview (``core.gain_sets.GainPreview``) shows the predicted standard step of the current and the proposed
gains side by side: a small plot of the position error (x, y; m) and the swing (gamma_x, gamma_y; deg)
against time (s), the proposed gains solid and the current dashed; a table of the adjusting time ``T_a`` per
axis (s), the largest swing and tilt (deg) and the damping margin of the linearised closed loop (the least
damping ratio, the slowest decay rate in 1/s); and, when the guard would refuse the change, its reason. The
last decision (``core.gain_sets.GainDecision``: applied, refused, reverted, confirmed) is shown below it.

The plot is an inline SVG in the HTML element (no chart component): it costs one HTML update per preview,
keeps its size whether a preview is shown or not (so a slider being dragged does not move), and leaves the
live plots the only uPlot charts on the page.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence

import viser

from core.gain_guard import GainPrediction, Response
from core.gain_sets import GainDecision, GainPreview
from web.style import num

X_COLOR, Y_COLOR = "#e5484d", "#46a758"  # as the live plots (web.plots)
GX_COLOR, GY_COLOR = "#f76b15", "#12a594"
TEXT, GRID = "#a1a1aa", "rgba(255,255,255,0.10)"
WIDTH, HEIGHT = 400.0, 78.0
LEFT, RIGHT, TOP, BOTTOM = 34.0, 6.0, 6.0, 14.0
#: At most this many points per plotted line (the guard samples its traces at 20 Hz).
MAX_POINTS = 160
#: Once a prediction was shown, the block keeps about its height (px), so that the sliders below it stay
#: where they are while one is dragged.
MIN_HEIGHT_PX = 395
AXES = ("x", "y", "z")


def changes_text(changes: Mapping[str, float]) -> str:
    """``k_py=10, k_dy=2.5`` (plain text)."""
    return ", ".join(f"{k}={float(v):g}" for k, v in changes.items()) or "no change"


def _decimate(values: Sequence[float], every: int) -> list[float]:
    out = list(values[::every])
    if values and (len(values) - 1) % every:
        out.append(values[-1])
    return out


def _limit(
    series: Sequence[Sequence[float]], reference: Sequence[Sequence[float]], floor: float, cap: float
) -> float:
    """The plot's half-range: the largest value shown, at most ``cap`` and at most 3 times the largest value
    of ``reference`` (the current gains, so that a diverging proposal does not flatten them), at least
    ``floor``."""

    def peak(lines: Sequence[Sequence[float]]) -> float:
        finite = [abs(v) for line in lines for v in line if math.isfinite(v)]
        return max(finite, default=0.0)

    ref = peak(reference)
    top = peak(series)
    if ref > 0.0:
        top = min(top, 3.0 * ref)
    return max(min(top, cap), floor)


def _polyline(
    t: Sequence[float], v: Sequence[float], t_max: float, half: float, color: str, dashed: bool
) -> str:
    w, h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    pts = []
    for ti, vi in zip(t, v, strict=False):
        y = max(-half, min(half, vi)) if math.isfinite(vi) else 0.0
        pts.append(f"{LEFT + w * ti / t_max:.1f},{TOP + h * (0.5 - 0.5 * y / half):.1f}")
    dash = ' stroke-dasharray="4 3" stroke-opacity="0.65"' if dashed else ""
    return f'<polyline fill="none" stroke="{color}" stroke-width="1.3"{dash} points="{" ".join(pts)}"/>'


def chart_svg(
    title: str,
    t: tuple[Sequence[float], Sequence[float]],
    lines: Sequence[tuple[str, Sequence[float], Sequence[float]]],
    unit: str,
    floor: float,
    cap: float,
) -> str:
    """One small chart: ``lines`` are (colour, current values, proposed values) over the times ``t``
    (current, proposed) in s; the y range is symmetric about zero."""
    t_max = max([*t[0], *t[1], 1e-6])
    half = _limit([p for _, _, p in lines] + [c for _, c, _ in lines], [c for _, c, _ in lines], floor, cap)
    clipped = any(abs(v) > half for _, c, p in lines for v in (*c, *p) if math.isfinite(v))
    every = max(1, math.ceil(max(len(t[0]), len(t[1]), 1) / MAX_POINTS))
    tc, tp = _decimate(t[0], every), _decimate(t[1], every)
    body = []
    for color, cur, prop in lines:
        body.append(_polyline(tc, _decimate(cur, every), t_max, half, color, dashed=True))
        body.append(_polyline(tp, _decimate(prop, every), t_max, half, color, dashed=False))
    mid = TOP + 0.5 * (HEIGHT - TOP - BOTTOM)
    bottom = HEIGHT - BOTTOM
    grid = (
        f'<line x1="{LEFT}" x2="{WIDTH - RIGHT}" y1="{mid:.1f}" y2="{mid:.1f}" stroke="{GRID}"/>'
        f'<line x1="{LEFT}" x2="{LEFT}" y1="{TOP}" y2="{bottom}" stroke="{GRID}"/>'
        f'<text x="{LEFT - 3}" y="{TOP + 7}" text-anchor="end">{half:.3g}</text>'
        f'<text x="{LEFT - 3}" y="{bottom}" text-anchor="end">{-half:.3g}</text>'
        f'<text x="{LEFT - 3}" y="{mid + 3:.1f}" text-anchor="end">0</text>'
        f'<text x="{LEFT + 4}" y="{TOP + 7}">{html.escape(title)} ({html.escape(unit)}){", clipped" if clipped else ""}</text>'
        f'<text x="{WIDTH - RIGHT}" y="{HEIGHT - 2}" text-anchor="end">{t_max:.0f} s</text>'
        f'<text x="{LEFT}" y="{HEIGHT - 2}">0</text>'
    )
    return (
        f'<svg viewBox="0 0 {WIDTH:.0f} {HEIGHT:.0f}" width="100%" style="display:block" '
        f'font-size="8.5" fill="{TEXT}" font-family="sans-serif">{grid}{"".join(body)}</svg>'
    )


def step_plot(prediction: GainPrediction) -> str:
    """The predicted step of the current (dashed) and the proposed (solid) gains: error and swing."""
    cur, new = prediction.step[0].trace, prediction.step[1].trace
    error = chart_svg(
        "position error",
        (cur.t, new.t),
        [(X_COLOR, [e[0] for e in cur.e], [e[0] for e in new.e]),
         (Y_COLOR, [e[1] for e in cur.e], [e[1] for e in new.e])],
        "m", 0.05, 10.0,
    )  # fmt: skip
    swing = chart_svg(
        "swing",
        (cur.t, new.t),
        [(GX_COLOR, [math.degrees(g[0]) for g in cur.gamma], [math.degrees(g[0]) for g in new.gamma]),
         (GY_COLOR, [math.degrees(g[1]) for g in cur.gamma], [math.degrees(g[1]) for g in new.gamma])],
        "deg", 1.0, 90.0,
    )  # fmt: skip
    legend = (
        f'<div class="sf-note">predicted step: <span style="color:{X_COLOR}">x</span> '
        f'<span style="color:{Y_COLOR}">y</span> <span style="color:{GX_COLOR}">gamma_x</span> '
        f'<span style="color:{GY_COLOR}">gamma_y</span>; proposed solid, current dashed</div>'
    )
    return f'<div data-testid="gain-preview-plot">{error}{swing}{legend}</div>'


def _ta(r: Response, axis: str) -> float | None:
    v = r.t_a.get(axis)
    return None if v is None else float(v)


def _cell(v: float | None, digits: int, unit_none: str = "not settled") -> str:
    if v is None:
        return f'<span title="{unit_none}">&ndash;</span>'
    return num(v, digits)


def _row(
    metric: str, label: str, cur: float | None, new: float | None, digits: int, bad: bool = False
) -> str:
    style = ' style="color:#e5484d;font-weight:600"' if bad else ""
    data = " ".join(
        f'data-{k}="{"" if v is None or not math.isfinite(v) else f"{v:.6g}"}"'
        for k, v in (("current", cur), ("proposed", new))
    )
    return (
        f'<tr data-testid="preview-row" data-metric="{metric}" {data}><td>{label}</td>'
        f"<td>{_cell(cur, digits)}</td><td{style}>{_cell(new, digits)}</td></tr>"
    )


def prediction_table(p: GainPrediction) -> str:
    """T_a per axis, the largest swing and tilt of the step, the damping margin; current beside proposed."""
    cur, new = p.step
    mc, mn = p.margin
    rows = [_row(f"T_a.{a}", f"step T_a {a} (s)", _ta(cur, a), _ta(new, a), 2) for a in AXES]
    rows.append(_row("max_swing_deg", "step max swing (deg)", cur.max_swing_deg, new.max_swing_deg, 1,
                     bad=not new.ok))  # fmt: skip
    rows.append(_row("max_tilt_deg", "step max tilt (deg)", cur.max_tilt_deg, new.max_tilt_deg, 1))
    if p.remaining is not None:
        rc, rn = p.remaining
        rows.append(_row("remaining_swing_deg", "rest of flight max swing (deg)", rc.max_swing_deg,
                         rn.max_swing_deg, 1, bad=not rn.ok or rn.failsafe is not None))  # fmt: skip
    rows.append(_row("min_damping", "least damping ratio", mc.min_damping, mn.min_damping, 3,
                     bad=mn.min_damping <= 0.0))  # fmt: skip
    rows.append(_row("slowest_decay", "slowest decay (1/s)", mc.slowest_decay, mn.slowest_decay, 4,
                     bad=not mn.stable))  # fmt: skip
    failsafes = [(w, r.failsafe) for w, r in (("step", new), *((("rest of flight", p.remaining[1]),)
                 if p.remaining is not None else ())) if r.failsafe]  # fmt: skip
    note = "".join(
        f'<div class="sf-note" style="color:#e5484d">{w}: {html.escape(str(f))}</div>' for w, f in failsafes
    )
    return (
        '<table class="sf-table" data-testid="gain-preview-table"><thead><tr><th>predicted</th>'
        f"<th>current</th><th>proposed</th></tr></thead><tbody>{''.join(rows)}</tbody></table>{note}"
    )


def verdict_html(p: GainPrediction) -> str:
    if p.refused is not None:
        return (
            f'<div class="sf-msg bad" data-testid="gain-refusal">The guard refuses it: '
            f"{html.escape(p.refused)}</div>"
        )
    return '<div class="sf-msg" data-testid="gain-verdict">The guard accepts it: press Apply.</div>'


def idle_html() -> str:
    return (
        '<div class="sf-note" data-testid="gain-preview" data-state="idle">Move a gain (slider or number box): '
        "the station's guard predicts the change with the compiled engine and the linearised closed loop, "
        "and its predicted step, T_a, swing, tilt and damping margin show here beside the current gains' "
        "before you press <b>Apply</b>. A change that diverges, trips a failsafe or has an unstable "
        "eigenvalue is refused; an applied one is watched for a few seconds and reverted if it departs "
        "from its prediction.</div>"
    )


def preview_html(
    preview: GainPreview | None,
    pending: Mapping[str, float],
    decision: GainDecision | None = None,
    reserve: bool = False,
) -> str:
    """The preview block: the prediction for ``pending`` (the values moved, not applied) once ``preview``
    answers for them; with nothing pending, the prediction the last ``decision`` was judged on. ``reserve``:
    keep the height of a shown prediction (``MIN_HEIGHT_PX``)."""
    inner = _preview_inner(preview, pending, decision)
    if not reserve:
        return inner
    return f'<div style="min-height:{MIN_HEIGHT_PX}px">{inner}</div>'


def _preview_inner(
    preview: GainPreview | None, pending: Mapping[str, float], decision: GainDecision | None
) -> str:
    if pending:
        wanted = dict(pending)
        asked = html.escape(changes_text(wanted))
        predicting = f"Predicting {asked}&hellip;"
        fresh = preview is not None and dict(preview.changes) == wanted
        if preview is not None and preview.error and fresh:
            body = f'<div class="sf-msg bad" data-testid="gain-refusal">{html.escape(preview.error)}</div>'
            return _block("error", f"Preview of {asked}", body)
        if preview is None or preview.prediction is None:
            return _block("computing", predicting, "")
        p = preview.prediction
        if not fresh:  # the answer to an earlier value of the drag, until the latest one's arrives
            shown = html.escape(changes_text(preview.changes))
            return _block("computing", f"{predicting} (showing {shown})", _prediction(p))
        latency = (
            f" (predicted in {1e3 * preview.latency_s:.0f} ms)" if math.isfinite(preview.latency_s) else ""
        )
        state = "refused" if p.refused is not None else "accepted"
        return _block(state, f"Preview of {asked}{latency}", _prediction(p))
    if decision is not None and decision.prediction is not None:
        p = decision.prediction
        state = "refused" if p.refused is not None else "accepted"
        title = html.escape(f"Last change: {changes_text(decision.changes)} ({decision.outcome})")
        return _block(state, title, _prediction(p))
    return idle_html()


def _prediction(p: GainPrediction) -> str:
    return f"{step_plot(p)}{prediction_table(p)}{verdict_html(p)}"


def _block(state: str, title_html: str, body: str) -> str:
    return (
        f'<div class="sf-conditions" data-testid="gain-preview" data-state="{state}">'
        f'<div style="font-weight:600;margin-bottom:2px">{title_html}</div>{body}</div>'
    )


def decision_text(d: GainDecision) -> str:
    """The last decision in one line (plain text), as the status bar shows it."""
    what = changes_text(d.changes)
    t = f" at {d.t:.1f} s" if math.isfinite(d.t) else ""
    if d.outcome == "refused":
        return f"refused: gains {what} ({d.source}){t}: {d.reason}"
    if d.outcome == "reverted":
        return f"could not keep gains {what} ({d.source}): reverted{t}: {d.reason}"
    if d.outcome == "confirmed":
        return f"gains {what} ({d.source}) confirmed: they flew their watch as predicted"
    return f"gains {what} applied ({d.source}){t}; watching them"


def decision_html(d: GainDecision | None) -> str:
    if d is None:
        return '<div class="sf-note" data-testid="gain-decision" data-outcome="">No gain change yet.</div>'
    bad = d.outcome in ("refused", "reverted")
    return (
        f'<div class="sf-msg{" bad" if bad else ""}" data-testid="gain-decision" data-outcome="{d.outcome}" '
        f'data-seq="{d.seq}">{html.escape(decision_text(d))}</div>'
    )


class GainPreviewView:
    """The preview block and the last decision, two HTML elements in the current GUI container (``order``:
    where, as viser orders its elements)."""

    def __init__(self, server: viser.ViserServer, order: float | None = None) -> None:
        self.preview = server.gui.add_html(preview_html(None, {}), order=order)
        self.decision = server.gui.add_html(
            decision_html(None), order=None if order is None else order + 0.01
        )
        self._key: tuple[object, ...] | None = None
        self._reserve = False  # a prediction was shown: keep its height from now on

    def render(
        self, preview: GainPreview | None, pending: Mapping[str, float], decision: GainDecision | None
    ) -> None:
        key = (
            None if preview is None else (preview.seq, preview.prediction is None),
            tuple(pending.items()),
            None if decision is None else (decision.seq, decision.outcome),
        )
        if key == self._key:
            return
        self._key = key
        content = preview_html(preview, pending, decision, self._reserve)
        if not self._reserve and 'data-testid="gain-preview-plot"' in content:
            self._reserve = True
            content = preview_html(preview, pending, decision, reserve=True)
        self.preview.content = content
        self.decision.content = decision_html(decision)
