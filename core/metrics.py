"""The paper's Sect. 5 metrics exactly as docs/interfaces.md 3.2 defines them: ``T_a``, ``sigma_d``, ``M_r``.

Positions in m, swing angles converted to degrees; times in s since the flight started.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.params import GAIN_NAMES

AXES: tuple[str, ...] = ("x", "y", "z", "gamma_x", "gamma_y")
#: Bands ``Theta``: m for x, y, z; degrees for the swing angles.
THRESHOLDS: dict[str, float] = {"x": 0.08, "y": 0.10, "z": 0.03, "gamma_x": 3.0, "gamma_y": 3.5}
TARGET_COLUMNS: dict[str, str | None] = {"x": "x_d", "y": "y_d", "z": "z_d", "gamma_x": None, "gamma_y": None}
SETTLE_MARGIN = 1.0
TAIL_SECONDS = 10.0


class MetricsError(ValueError):
    """The signals cannot give metrics (no samples, mismatched lengths, non-increasing time)."""


@dataclass(frozen=True, slots=True)
class AxisSettling:
    """``t_s`` (s) and ``T_a = t_s - t0`` (s), or ``None`` for both when the axis is not settled."""

    t_s: float | None
    T_a: float | None


def settling(t: NDArray[np.float64], dev: NDArray[np.float64], band: float, t0: float) -> AxisSettling:
    """Settling of one deviation signal ``dev`` sampled at ``t`` (both already restricted to ``t >= t0``)."""
    outside = np.flatnonzero(np.abs(dev) > band)
    if outside.size == 0:
        t_s = float(t[0])
        t_a = 0.0
    else:
        last = int(outside[-1])
        if last == t.size - 1:
            return AxisSettling(None, None)
        t_s = float(t[last + 1])
        t_a = t_s - t0
    if float(t[-1]) - t_s < SETTLE_MARGIN:
        return AxisSettling(None, None)
    return AxisSettling(t_s, t_a)


def _window_stats(signal: NDArray[np.float64], dev: NDArray[np.float64]) -> dict[str, float | None]:
    if signal.size == 0:
        return {"sigma_d": None, "M_r": None, "mean": None}
    return {
        "sigma_d": float(np.std(signal)),
        "M_r": float(np.max(np.abs(dev))),
        "mean": float(np.mean(signal)),
    }


def parse_window(window: str) -> float | None:
    """``"steady"`` -> None; ``"tail:S"`` -> S seconds (positive). ``MetricsError`` otherwise."""
    if window == "steady":
        return None
    kind, _, seconds = window.partition(":")
    try:
        s = float(seconds)
    except ValueError:
        s = math.nan
    if kind != "tail" or not math.isfinite(s) or s <= 0:
        raise MetricsError(f"window must be 'steady' or 'tail:S' with S > 0 seconds, got {window!r}")
    return s


class Columns(Protocol):
    """Log columns by name: a ``pandas.DataFrame`` or a mapping of arrays."""

    def __getitem__(self, name: str, /) -> ArrayLike: ...

    def __contains__(self, name: object, /) -> bool: ...


def compute_metrics(
    columns: Columns,
    t0: float = 0.0,
    window: str = "steady",
    thresholds: Mapping[str, float] | None = None,
) -> dict[str, Any]:
    """Metrics of docs/interfaces.md 3.2 from log columns ``t, x, y, z, gamma_x (rad), gamma_y (rad), x_d, y_d, z_d``.

    Returns the ``metrics.json`` object without ``controller``/``scenario`` (the caller knows those);
    includes ``mp_hat_final`` when an ``mp_hat`` column is present.
    """
    bands = dict(THRESHOLDS if thresholds is None else thresholds)
    tail_main = parse_window(window)
    t_all = np.asarray(columns["t"], dtype=float)
    if t_all.ndim != 1 or t_all.size == 0:
        raise MetricsError("the flight has no samples")
    if not np.all(np.isfinite(t_all)) or np.any(np.diff(t_all) <= 0):
        raise MetricsError("time column t must be finite and strictly increasing")
    keep = t_all >= t0
    if not np.any(keep):
        raise MetricsError(f"no samples at or after t0={t0:g} s (flight ends at {t_all[-1]:g} s)")
    t = t_all[keep]
    t_end = float(t[-1])
    in_tail = t >= t_end - TAIL_SECONDS
    in_main_tail = None if tail_main is None else t >= t_end - tail_main
    axes: dict[str, Any] = {}
    for axis in AXES:
        raw = np.asarray(columns[axis], dtype=float)
        if raw.shape != t_all.shape:
            raise MetricsError(f"column {axis} has {raw.size} samples, t has {t_all.size}")
        target_col = TARGET_COLUMNS[axis]
        if target_col is None:
            signal = np.degrees(raw[keep])
            target: NDArray[np.float64] | float = 0.0
        else:
            signal = raw[keep]
            target = np.asarray(columns[target_col], dtype=float)[keep]
        dev = signal - target
        st = settling(t, dev, bands[axis], t0)
        entry: dict[str, Any] = {"T_a": st.T_a}
        if in_main_tail is not None:
            entry.update(_window_stats(signal[in_main_tail], dev[in_main_tail]))
        elif st.t_s is None:
            entry.update({"sigma_d": None, "M_r": None, "mean": None})
        else:
            after = t >= st.t_s
            entry.update(_window_stats(signal[after], dev[after]))
        entry["tail"] = _window_stats(signal[in_tail], dev[in_tail])
        axes[axis] = entry
    result: dict[str, Any] = {"t0": float(t0), "window": window, "thresholds": bands, "axes": axes}
    if "mp_hat" in columns:
        mp = np.asarray(columns["mp_hat"], dtype=float)
        finite = mp[np.isfinite(mp)]
        result["mp_hat_final"] = float(finite[-1]) if finite.size else None
    return result


def leg_metrics(columns: Columns, thresholds: Mapping[str, float] | None = None) -> list[dict[str, Any]]:
    """The metrics of every leg of a mission's log (the ``leg`` column, 1-based; 0 outside legs): each leg a
    step response with ``T_a``, ``sigma_d`` and ``M_r`` counted from its start, against its own target.

    Each entry: ``leg``, ``t_start`` and ``t_end`` (s, flight time), ``target`` (m, the leg's last target),
    ``gains`` (the ``gain_*`` columns at its start, where the log has them) and ``axes`` (as in
    ``compute_metrics``). An empty list for a log without legs.
    """
    if "leg" not in columns:
        return []
    legs = np.asarray(columns["leg"], dtype=np.int64)
    t_all = np.asarray(columns["t"], dtype=float)
    out: list[dict[str, Any]] = []
    if legs.size == 0:
        return out
    # Runs of one leg number: a leg flown twice (it cannot be, legs only go forward) would be two entries.
    edges = np.flatnonzero(np.diff(legs) != 0) + 1
    starts = np.concatenate(([0], edges))
    ends = np.concatenate((edges, [legs.size]))
    for a, b in zip(starts, ends, strict=True):
        number = int(legs[a])
        if number <= 0 or b - a < 2:
            continue
        part = {name: np.asarray(columns[name])[a:b] for name in ("t", *AXES, *_TARGETS) if name in columns}
        entry: dict[str, Any] = {
            "leg": number,
            "t_start": float(t_all[a]),
            "t_end": float(t_all[b - 1]),
            "target": [float(np.asarray(columns[c])[b - 1]) for c in _TARGETS],
        }
        entry["gains"] = {
            name: float(np.asarray(columns[f"gain_{name}"])[a])
            for name in GAIN_NAMES
            if f"gain_{name}" in columns
        }
        try:
            m = compute_metrics(part, t0=float(t_all[a]), thresholds=thresholds)
        except MetricsError:
            continue
        entry["axes"] = m["axes"]
        out.append(entry)
    return out


_TARGETS = ("x_d", "y_d", "z_d")
