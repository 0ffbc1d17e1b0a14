"""How good a flight is, as one number: the sum of its five adjusting times ``T_a`` (s).

An axis that did not settle counts as the flight's duration (s), and a flight that is not ``ok`` (not finite,
or outside the vehicle limits) counts every axis so. ``flight_score`` adds the cable's slack: a flight whose
cable is slack (``scenario.cable=hybrid``) or would be (rigid: negative tension) a fraction ``s`` of its ticks
adds ``5 s`` times its duration, as if every axis were unsettled for that share of the flight.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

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


def mission_score(columns: Mapping[str, ArrayLike], holds: Sequence[float]) -> NDArray[np.float64]:
    """Per flight of a mission with legs held ``holds`` (s), in s: the sum over its legs of every axis's
    ``T_a`` (x, y, z, ``gamma_x``, ``gamma_y``, from the leg's start; unsettled: the leg's ``hold_s``): the
    position's too, so that a law too slow to swing the payload does not win; plus
    ``mission_penalty(holds)`` for a flight in
    which a failsafe acted (the lift's, the set-down's or any other), that did not finish the mission or
    is not ``ok``."""
    ok = np.asarray(columns["ok"], dtype=bool)
    total = np.zeros(ok.shape)
    for k, hold in enumerate(holds, start=1):
        for axis in AXES:
            t_a = np.asarray(columns[f"leg{k}.T_a.{axis}"], dtype=float)
            total += np.where(np.isfinite(t_a), t_a, hold)
    failed = np.nan_to_num(np.asarray(columns["mission.failsafes"], dtype=float), nan=1.0) > 0.0
    done = np.asarray(columns["mission.done"], dtype=bool)
    bad = failed | ~done | ~ok
    return total + np.where(bad, mission_penalty(holds), 0.0)


def mission_penalty(holds: Sequence[float]) -> float:
    """What a failed mission flight adds (s): twice the worst score its legs can have."""
    return 2.0 * len(AXES) * float(sum(holds))
