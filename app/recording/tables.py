"""Plain-text tables of the metrics, laid out like the paper's Table 1."""

from __future__ import annotations

from typing import Any

from core.metrics import AXES

_ROWS = (
    ("T_a", "T_a (s)"),
    ("sigma_d", "sigma_d (m, deg)"),
    ("M_r", "M_r (m, deg)"),
    ("mean", "mean (m, deg)"),
)


def _cell(v: Any, digits: int = 4) -> str:
    if v is None:
        return "not settled"
    return f"{v:.{digits}f}"


def metrics_table(m: dict[str, Any], title: str) -> str:
    """The metrics object of docs/interfaces.md 3.2 as an aligned text table (steady window, then last 10 s)."""
    width = 12
    lines = [title, f"{'':<22}" + "".join(f"{a:>{width}}" for a in AXES)]
    for key, label in _ROWS:
        lines.append(f"{label:<22}" + "".join(f"{_cell(m['axes'][a][key]):>{width}}" for a in AXES))
    for key, _label in _ROWS[1:3]:
        lines.append(
            f"{'last 10 s ' + key:<22}"
            + "".join(f"{_cell(m['axes'][a]['tail'][key]):>{width}}" for a in AXES)
        )
    mp = m.get("mp_hat_final")
    if mp is not None:
        truth = m.get("true_m_p")
        extra = f" (true {truth:.4f} kg)" if truth is not None else ""
        lines.append(f"final mass estimate m_p_hat = {mp:.4f} kg{extra}")
    return "\n".join(lines)
