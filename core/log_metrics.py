"""The metrics of a recorded log in one pass over its chunks, in memory bounded by the chunk (pure).

``core.metrics.compute_metrics`` needs the whole log in memory; a paced or live flight of hours has more
ticks than that should hold. The compiled accumulators of ``core.kernels.metrics`` (Welford's update, the
window restarting at every tick outside the band) give the same metrics to rounding, a chunk at a time:
``LogPass`` says what the pass counts, ``add_log_chunk`` adds a chunk of columns (arrays, in the order of
the log) and ``pass_metrics`` gives the ``metrics.json`` object. The caller reads the chunks (the time
column first, to know where the flight ends: the tail is its last ``TAIL_SECONDS``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from core.kernels import layout as lay
from core.kernels.flight import DEG
from core.kernels.metrics import N_ACCUMULATORS, add_rows, finish
from core.metrics import AXES, TAIL_SECONDS, THRESHOLDS, MetricsError

#: The columns a pass reads (docs/interfaces.md 3.1): the time, the five axes' signals, their targets.
PASS_COLUMNS: tuple[str, ...] = ("t", *AXES, "x_d", "y_d", "z_d")


@dataclass(frozen=True, slots=True)
class LogPass:
    """What one pass counts: the ticks at or after ``t0`` (s) and before ``until`` (s; ``metrics_until``,
    inf: every tick) of a flight whose last counted tick is at ``t_end`` (s), against the bands
    ``thresholds`` (m, deg; ``core.metrics.THRESHOLDS`` by default)."""

    t0: float
    t_end: float
    until: float = math.inf
    thresholds: Mapping[str, float] | None = None

    def bands(self) -> np.ndarray:
        """The bands in axis order (m, m, m, deg, deg)."""
        found = dict(THRESHOLDS if self.thresholds is None else self.thresholds)
        return np.array([float(found[a]) for a in AXES])


@dataclass(frozen=True, slots=True)
class PassState:
    """What the pass has seen besides the accumulators: the last tick's time (s; -inf before the first),
    the ticks counted, the last finite payload-mass estimate (kg; NaN: none yet)."""

    last_t: float = -math.inf
    rows: int = 0
    mp_hat_final: float = math.nan


def new_accumulators() -> np.ndarray:
    """Zeroed accumulators of the five axes (``core.kernels.metrics``), one row per axis."""
    return np.zeros((lay.N_AXES, N_ACCUMULATORS))


def add_log_chunk(
    acc: np.ndarray, columns: Mapping[str, np.ndarray], spec: LogPass, state: PassState
) -> PassState:
    """Add a chunk of the log (``columns``: ``PASS_COLUMNS``, and ``mp_hat`` if the log has it) to ``acc``
    in place; the pass's state after it. ``MetricsError`` when the time is not finite and increasing."""
    t_all = np.asarray(columns["t"], dtype=float)
    keep = t_all < spec.until
    t = t_all[keep]
    if t.size == 0:
        return state
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0) or not t[0] > state.last_t:
        raise MetricsError("time column t must be finite and strictly increasing")
    signals = np.empty((8, t.size))
    for k, name in enumerate(PASS_COLUMNS[1:]):
        signals[k] = np.asarray(columns[name], dtype=float)[keep]
    add_rows(acc, t, signals, spec.bands(), spec.t0, spec.t_end - TAIL_SECONDS, DEG)
    mp_final = state.mp_hat_final
    if "mp_hat" in columns:
        mp = np.asarray(columns["mp_hat"], dtype=float)[keep]
        finite = mp[np.isfinite(mp)]
        if finite.size:
            mp_final = float(finite[-1])
    return PassState(last_t=float(t[-1]), rows=state.rows + int(t.size), mp_hat_final=mp_final)


def accumulated_metrics(
    acc: np.ndarray, t0: float, t_end: float, thresholds: Mapping[str, float], mp_hat_final: float
) -> dict[str, Any]:
    """The ``metrics.json`` object (docs/interfaces.md 3.2, window ``steady``) of the accumulators ``acc``
    of the ticks from ``t0`` to ``t_end`` (s), as ``core.metrics.compute_metrics`` gives it from the whole
    log (to rounding). ``MetricsError`` when no tick follows ``t0``."""
    if not t_end >= t0:
        raise MetricsError(f"no samples at or after t0={t0:g} s (flight ends at {t_end:g} s)")
    out = np.full(lay.N_SUMMARY, math.nan)
    finish(acc.copy(), t0, t_end, out)
    axes: dict[str, Any] = {}
    for k, axis in enumerate(AXES):
        settled = not math.isnan(out[lay.R_T_A + k])
        entry: dict[str, Any] = {"T_a": float(out[lay.R_T_A + k]) if settled else None}
        for key, o in (("sigma_d", lay.R_SIGMA_D), ("M_r", lay.R_M_R), ("mean", lay.R_MEAN)):
            entry[key] = float(out[o + k]) if settled else None  # NaN signals stay NaN, as in numpy
        entry["tail"] = {
            "sigma_d": float(out[lay.R_TAIL_SIGMA_D + k]),
            "M_r": float(out[lay.R_TAIL_M_R + k]),
            "mean": float(out[lay.R_TAIL_MEAN + k]),
        }
        axes[axis] = entry
    return {
        "t0": float(t0),
        "window": "steady",
        "thresholds": dict(thresholds),
        "axes": axes,
        "mp_hat_final": mp_hat_final if math.isfinite(mp_hat_final) else None,
    }


def pass_metrics(acc: np.ndarray, spec: LogPass, state: PassState) -> dict[str, Any]:
    """The ``metrics.json`` object of a finished pass (``accumulated_metrics``); ``MetricsError`` when it
    counted no tick at or after ``t0``."""
    if state.rows == 0 or not state.last_t >= spec.t0:
        raise MetricsError(f"no samples at or after t0={spec.t0:g} s (flight ends at {state.last_t:g} s)")
    thresholds = dict(THRESHOLDS if spec.thresholds is None else spec.thresholds)
    return accumulated_metrics(acc, spec.t0, state.last_t, thresholds, state.mp_hat_final)
