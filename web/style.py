"""Look of the dashboard: the page CSS injected once, and number formatting shared by the panels."""

from __future__ import annotations

import math

#: Brand colour (RGB) of buttons and sliders.
BRAND = (56, 132, 255)

PAGE_CSS = """
<style>
/* Wider number boxes beside the sliders (viser draws them 3rem wide). */
.mantine-Slider-root + .mantine-NumberInput-root { width: 4.6rem !important; }
.sf-table { width: 100%; border-collapse: collapse; font-size: 11.5px; font-variant-numeric: tabular-nums; }
.sf-table th { color: #a1a1aa; font-weight: 500; padding: 2px 4px; border-bottom: 1px solid #3f3f46; text-align: right; }
.sf-table td { padding: 2px 4px; border-bottom: 1px solid #27272a; text-align: right; }
.sf-table td:first-child, .sf-table th:first-child { text-align: left; }
.sf-table tr:hover td { background: rgba(255,255,255,0.03); }
.sf-conditions { font-size: 11.5px; line-height: 1.35; }
.sf-status { font-size: 12px; line-height: 1.5; font-variant-numeric: tabular-nums; }
.sf-status .k { color: #a1a1aa; }
.sf-pill { display: inline-block; padding: 0 8px; border-radius: 9px; font-weight: 700; font-size: 11px;
           letter-spacing: 0.04em; margin-right: 6px; }
.sf-msg { font-size: 11.5px; color: #d4d4d8; padding: 4px 6px; border-left: 3px solid #3884ff;
          background: rgba(56,132,255,0.08); margin: 4px 0 6px 0; overflow-wrap: anywhere; }
.sf-msg.bad { border-left-color: #e5484d; background: rgba(229,72,77,0.10); }
.sf-note { font-size: 11px; color: #a1a1aa; line-height: 1.35; }
</style>
"""


def num(v: float | None, digits: int = 3) -> str:
    """``v`` with ``digits`` decimals; a dash for None or NaN."""
    if v is None or not math.isfinite(v):
        return "&ndash;"
    return f"{v:.{digits}f}"
