"""Live plots (uPlot, through viser's ``add_uplot``): the last 20 s of flight, updated as samples arrive.

Four charts: position error per axis with the ``Theta`` bands of the metrics (docs/interfaces.md 3.2), swing
angles in degrees with their bands, the commanded force, and the payload-mass estimate against the true mass.
Times are flight time in s; errors in m; forces in N (world frame); masses in kg.

Every update sends the whole window, so the window is kept small: at most ``MAX_POINTS`` points per series
(every other sample when the loop samples faster, counted from the start of the flight so the picked points
do not shift from one update to the next, plus always the newest), and the ``Theta`` bands are drawn as grid
lines of extra, label-less axes rather than as data series.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import viser
import viser.uplot as vu

from core.metrics import THRESHOLDS
from web.ports import SampleView

WINDOW = 20.0
MAX_POINTS = 520
X_COLOR, Y_COLOR, Z_COLOR = "#e5484d", "#46a758", "#3e8bff"
GX_COLOR, GY_COLOR = "#f76b15", "#12a594"
MASS_COLOR, TRUE_COLOR = "#f5a524", "#a1a1aa"
AXIS_TEXT = "#a1a1aa"
GRID = "rgba(255,255,255,0.06)"
N_COLUMNS = 11


def rgba(hex_color: str, alpha: float) -> str:
    r, g, b = (int(hex_color[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{alpha})"


@dataclass(frozen=True, slots=True)
class PlotArrays:
    """The plotted window as columns: ``t`` (s), errors (m), swing (deg), forces (N), masses (kg)."""

    t: np.ndarray
    e_x: np.ndarray
    e_y: np.ndarray
    e_z: np.ndarray
    g_x: np.ndarray
    g_y: np.ndarray
    f_x: np.ndarray
    f_y: np.ndarray
    f_z: np.ndarray
    mp_hat: np.ndarray
    true_m_p: np.ndarray


class PlotHistory:
    """The samples of the current flight over the last ``window`` s of flight time."""

    def __init__(self, window: float = WINDOW, max_points: int = MAX_POINTS) -> None:
        self.window = window
        self.max_points = max_points
        self.flight = -1
        self._rows: deque[tuple[float, ...]] = deque()
        self._index: deque[int] = deque()
        self._count = 0

    def add(self, samples: Sequence[SampleView], flight: int) -> bool:
        """Append ``samples`` of ``flight`` (a new flight clears the history); True if anything changed."""
        changed = False
        if flight != self.flight:
            self.flight = flight
            self._rows.clear()
            self._index.clear()
            self._count = 0
            changed = True
        for s in samples:
            if s.flight != flight:
                continue
            self._rows.append(
                (
                    s.t,
                    s.x - s.x_d,
                    s.y - s.y_d,
                    s.z - s.z_d,
                    math.degrees(s.gamma_x),
                    math.degrees(s.gamma_y),
                    s.f_x,
                    s.f_y,
                    s.f_z,
                    s.mp_hat,
                    s.true_m_p,
                )
            )
            self._index.append(self._count)
            self._count += 1
            changed = True
        rows = self._rows
        if rows:
            t_end = rows[-1][0]
            while rows and rows[0][0] < t_end - self.window:
                rows.popleft()
                self._index.popleft()
        return changed

    def __len__(self) -> int:
        return len(self._rows)

    def arrays(self) -> PlotArrays:
        """The window as arrays (at least two rows, at most about ``max_points``).

        Early in a flight the window is shorter than ``window``: it grows from the first sample (nothing is
        made up before the start). Never NaN in the first row: uPlot ranges an axis from the first non-null
        value, and NaN there leaves the axis without a range for good.
        """
        data = np.asarray(self._rows, dtype=np.float64).reshape(-1, N_COLUMNS)
        if len(data) == 0:
            data = np.zeros((2, N_COLUMNS))
            data[:, 0] = (-self.window, 0.0)
        elif len(data) == 1:
            data = np.vstack((data, data))
        else:
            stride = math.ceil(len(data) / self.max_points)
            if stride > 1:
                index = np.fromiter(self._index, dtype=np.int64, count=len(self._index))
                keep = index % stride == 0
                keep[-1] = True
                data = data[keep]
        return PlotArrays(*(np.ascontiguousarray(c) for c in data.T))


def _series(
    label: str, color: str, width: float = 1.6, dash: tuple[float, ...] | None = None, scale: str = "y"
) -> vu.Series:
    s: vu.Series = {
        "label": label,
        "stroke": color,
        "width": width,
        "points": {"show": False},
        "scale": scale,
    }
    if dash is not None:
        s["dash"] = dash
    return s


def _band_axis(band: float, color: str) -> vu.Axis:
    """An axis without labels whose only grid lines are at ``-band`` and ``+band``: a Theta band."""
    return {
        "scale": "y",
        "side": 3,
        "size": 0,
        "gap": 0,
        "stroke": "rgba(0,0,0,0)",
        "splits": (-band, band),
        "grid": {"show": True, "stroke": rgba(color, 0.75), "width": 1.0, "dash": (5.0, 4.0)},
        "ticks": {"show": False},
    }


def _axes(
    y_label: str, bands: Sequence[tuple[float, str]] = (), right: str | None = None
) -> tuple[vu.Axis, ...]:
    axes: list[vu.Axis] = [
        {"stroke": AXIS_TEXT, "grid": {"stroke": GRID, "width": 1.0}, "ticks": {"show": False}, "size": 26},
        {
            "stroke": AXIS_TEXT,
            "grid": {"stroke": GRID, "width": 1.0},
            "ticks": {"show": False},
            "label": y_label,
            "labelSize": 14,
            "size": 46,
        },
    ]
    axes += [_band_axis(b, c) for b, c in bands]
    if right is not None:
        axes.append(
            {
                "scale": "fz",
                "side": 1,
                "stroke": Z_COLOR,
                "grid": {"show": False},
                "ticks": {"show": False},
                "label": right,
                "labelSize": 14,
                "size": 42,
            }
        )
    return tuple(axes)


def legend_html(items: Sequence[tuple[str, str, bool]]) -> str:
    """A one-line legend: ``(label, css colour, dashed)`` per item."""
    parts = []
    for label, color, dashed in items:
        style = "dashed" if dashed else "solid"
        mark = (
            f'<span style="display:inline-block;width:14px;height:0;border-top:2px {style} {color};'
            'vertical-align:middle;margin-right:4px"></span>'
        )
        parts.append(f'<span style="margin-right:10px;white-space:nowrap">{mark}{label}</span>')
    return f'<div style="font-size:11px;color:{AXIS_TEXT};padding:0 4px 2px 4px">{"".join(parts)}</div>'


class LivePlots:
    """The four uPlot charts and their legends, in the current GUI container."""

    def __init__(self, server: viser.ViserServer, height: int = 150) -> None:
        gui = server.gui
        th = THRESHOLDS
        self.history = PlotHistory()
        t = self.history.arrays().t
        z = np.zeros_like(t)  # not NaN: see PlotHistory.arrays
        common = {"scales": {"x": {"time": False}}, "legend": {"show": False}, "height": height}

        gui.add_html(
            legend_html(
                [
                    ("e<sub>x</sub>", X_COLOR, False),
                    ("e<sub>y</sub>", Y_COLOR, False),
                    ("e<sub>z</sub>", Z_COLOR, False),
                    ("&plusmn;&Theta; = 0.08, 0.10, 0.03 m", AXIS_TEXT, True),
                ]
            )
        )
        self.error = gui.add_uplot(
            (t, z, z, z),
            ({"label": "t (s)"}, _series("e_x", X_COLOR), _series("e_y", Y_COLOR), _series("e_z", Z_COLOR)),
            title="Position error e = p - p_d (m)",
            axes=_axes("m", ((th["x"], X_COLOR), (th["y"], Y_COLOR), (th["z"], Z_COLOR))),
            **common,  # type: ignore[arg-type]
        )
        gui.add_html(
            legend_html(
                [
                    ("&gamma;<sub>x</sub>", GX_COLOR, False),
                    ("&gamma;<sub>y</sub>", GY_COLOR, False),
                    ("&plusmn;&Theta; = 3, 3.5&deg;", AXIS_TEXT, True),
                ]
            )
        )
        self.swing = gui.add_uplot(
            (t, z, z),
            ({"label": "t (s)"}, _series("gamma_x", GX_COLOR), _series("gamma_y", GY_COLOR)),
            title="Swing angles (deg)",
            axes=_axes("deg", ((th["gamma_x"], GX_COLOR), (th["gamma_y"], GY_COLOR))),
            **common,  # type: ignore[arg-type]
        )
        gui.add_html(
            legend_html(
                [
                    ("f<sub>x</sub>", X_COLOR, False),
                    ("f<sub>y</sub>", Y_COLOR, False),
                    ("f<sub>z</sub> (right axis)", Z_COLOR, False),
                ]
            )
        )
        self.force = gui.add_uplot(
            (t, z, z, z),
            (
                {"label": "t (s)"},
                _series("f_x", X_COLOR),
                _series("f_y", Y_COLOR),
                _series("f_z", Z_COLOR, scale="fz"),
            ),
            title="Commanded force (N, world frame)",
            scales={"x": {"time": False}, "fz": {"auto": True}},
            axes=_axes("N", right="N"),
            legend={"show": False},
            height=height,
        )
        self._legend = (True, True)
        self.mass_legend = gui.add_html(mass_legend(True, True))
        self.mass = gui.add_uplot(
            (t, z, z),
            (
                {"label": "t (s)"},
                _series("mp_hat", MASS_COLOR),
                _series("true m_p", TRUE_COLOR, dash=(6.0, 4.0)),
            ),
            title="Payload mass (kg)",
            axes=_axes("kg"),
            **common,  # type: ignore[arg-type]
        )
        self.updates = 0

    def render(self, samples: Sequence[SampleView], flight: int) -> bool:
        """Push the window to the browsers if new samples arrived; True if it did."""
        if not self.history.add(samples, flight):
            return False
        a = self.history.arrays()
        self.error.data = (a.t, a.e_x, a.e_y, a.e_z)
        self.swing.data = (a.t, a.g_x, a.g_y)
        self.force.data = (a.t, a.f_x, a.f_y, a.f_z)
        estimate = bool(np.isfinite(a.mp_hat).any())
        truth = bool(np.isfinite(a.true_m_p).any())  # unknown on a live vehicle
        mp_hat = a.mp_hat if estimate else no_estimate(a.true_m_p)
        self.mass.data = (a.t, mp_hat, a.true_m_p if truth else no_estimate(mp_hat))
        if (estimate, truth) != self._legend:
            self._legend = (estimate, truth)
            self.mass_legend.content = mass_legend(estimate, truth)
        self.updates += 1
        return True


def no_estimate(reference: np.ndarray) -> np.ndarray:
    """The estimate series of a law without one (LQR): NaN, except a first value taken from ``reference``
    (already on the chart), so uPlot can still range the axis. A lone point between NaNs draws nothing."""
    out = np.full_like(reference, np.nan)
    out[0] = reference[0]
    return out


def mass_legend(estimate: bool, truth: bool = True) -> str:
    """Legend of the mass chart; says so when the controller has no estimate or the true mass is unknown."""
    label = "m&#770;<sub>p</sub> estimate" if estimate else "no estimate (LQR)"
    true_label = "true m<sub>p</sub>" if truth else "true m<sub>p</sub> unknown (live)"
    return legend_html([(label, MASS_COLOR, False), (true_label, TRUE_COLOR, True)])
