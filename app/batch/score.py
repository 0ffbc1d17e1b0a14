"""How good a flight is, as one number: the sum of its five adjusting times ``T_a`` (s).

An axis that did not settle counts as the flight's duration (s), and a flight that is not ``ok`` (not finite,
or outside the vehicle limits) counts every axis so. ``flight_score`` adds the cable's slack: a flight whose
cable is slack (``scenario.cable=hybrid``) or would be (rigid: negative tension) a fraction ``s`` of its ticks
adds ``5 s`` times its duration, as if every axis were unsettled for that share of the flight.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from core.metrics import AXES

T_A_COLUMNS: tuple[str, ...] = tuple(f"T_a.{a}" for a in AXES)


def t_a_with_penalty(columns: Mapping[str, ArrayLike], durations: ArrayLike) -> NDArray[np.float64]:
    """``(N, 5)`` adjusting times in s, unsettled axes (NaN) and flights that are not ok set to the duration."""
    dur = np.asarray(durations, dtype=float)
    t_a = np.column_stack([np.asarray(columns[c], dtype=float) for c in T_A_COLUMNS])
    ok = np.asarray(columns["ok"], dtype=bool)
    t_a = np.where(np.isfinite(t_a), t_a, dur[:, None])
    return np.where(ok[:, None], t_a, dur[:, None])


def t_a_total(columns: Mapping[str, ArrayLike], durations: ArrayLike) -> NDArray[np.float64]:
    """Per flight: the sum of the five ``T_a`` in s (see ``t_a_with_penalty``)."""
    return t_a_with_penalty(columns, durations).sum(axis=1)


def slack_penalty(columns: Mapping[str, ArrayLike], durations: ArrayLike) -> NDArray[np.float64]:
    """Per flight, in s: ``5 * slack_fraction * duration`` (zero for columns without ``slack_fraction``)."""
    dur = np.asarray(durations, dtype=float)
    if "slack_fraction" not in columns:
        return np.zeros(dur.shape)
    fraction = np.nan_to_num(np.asarray(columns["slack_fraction"], dtype=float), nan=1.0)
    return len(AXES) * fraction * dur


def flight_score(columns: Mapping[str, ArrayLike], durations: ArrayLike) -> NDArray[np.float64]:
    """Per flight, in s: ``t_a_total`` plus ``slack_penalty`` (what ``tune`` minimises)."""
    return t_a_total(columns, durations) + slack_penalty(columns, durations)
