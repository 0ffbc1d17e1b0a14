"""Self-contained HTML pages for sweeps and tuning runs: inline styles, matplotlib figures as base64 PNG.

The pages load nothing from anywhere, so they open offline (as ``app.recording.report`` does for flights).
"""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Sequence
from typing import Any

import matplotlib

matplotlib.use("Agg")

from matplotlib.figure import Figure

DPI = 96
STYLE = (
    "body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}"
    "table{border-collapse:collapse;margin:0.5em 0 1.5em;font-size:0.9em}"
    "td,th{border:1px solid #ccc;padding:0.25em 0.6em;text-align:right}th{background:#f3f3f3}"
    "td.l,th.l{text-align:left}figure{margin:1em 0}figcaption{font-size:0.85em;color:#555}"
    ".bad{color:#b00020}.good{color:#176f2c}.note{color:#555;font-size:0.9em}"
)


def figure_html(fig: Figure, alt: str, caption: str) -> str:
    """``fig`` as an embedded PNG with a caption; the figure is closed."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return (
        f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def fmt(v: Any, digits: int = 4) -> str:
    """A table cell: numbers to ``digits`` significant digits, None/NaN as an en dash."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):  # counts and flight numbers: every digit (fly --from-sweep DIR --row N)
        return str(v)
    if isinstance(v, int | float):
        return f"{v:.{digits}g}"
    return html.escape(str(v))


def table_html(header: Sequence[str], rows: Sequence[Sequence[Any]], left: int = 1) -> str:
    """A table; the first ``left`` columns left-aligned (labels)."""
    head = "".join(
        f'<th class="{"l" if i < left else ""}">{html.escape(h)}</th>' for i, h in enumerate(header)
    )
    body = "".join(
        "<tr>"
        + "".join(
            f'<td class="{"l" if i < left else ""}">{c if isinstance(c, RawHtml) else fmt(c)}</td>'
            for i, c in enumerate(r)
        )
        + "</tr>"
        for r in rows
    )
    return f"<table><tr>{head}</tr>{body}</table>"


class RawHtml(str):
    """A cell that is already HTML (not escaped)."""


def page(title: str, body: str) -> str:
    return (
        f'<!doctype html><html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>'
        f"<style>{STYLE}</style></head><body><h1>{html.escape(title)}</h1>{body}</body></html>\n"
    )
