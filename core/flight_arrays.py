"""What the compiled engine (``core.engine``) returns: a batch's summary rows and one flight's every tick.
Units: SI (m, rad, s, N; world frame, z up)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.params import Gains

Array = NDArray[np.float64]


@dataclass(frozen=True)
class BatchSummary:
    """One row per flight: ``columns[name]`` is an array of length N for every name of ``core.engine.SUMMARY_COLUMNS``
    (float64, ``ok`` bool)."""

    columns: Mapping[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.columns["ok"])


@dataclass(frozen=True)
class FlightArrays:
    """Every control tick of one flight (N ticks at ``t = i / control_rate``).

    ``t`` (s); ``q`` (N, 5): x, y, z (m), gamma_x, gamma_y (rad); ``dq`` (N, 5) their rates; ``target``
    (N, 3) in m; ``force`` (N, 3) the force applied (N, world, z up); ``estimates`` (N, 4): ``mp_hat`` (kg),
    ``cx_hat, cy_hat, cz_hat`` (N s/m) in force at each tick (NaN for the LQR); ``tilt`` (N,) of the
    commanded thrust direction (rad); ``at_limit`` (N,) bool; ``mode`` the mode of every tick; ``gains`` the
    gains in force throughout; ``summary`` the summary row of the flight (``core.engine.summary_row``); ``tension`` (N,)
    the cable tension (N) and ``slack`` (N,) bool whether the cable is (hybrid) or would be (rigid) slack.
    A supervised flight (mocap faults): ``q``, ``dq`` are the station's estimate the controller used (what
    its log records), ``t`` counts from the first accepted mocap frame, ``modes`` is the mode of every tick
    and ``true_q``, ``true_dq`` the plant's true state (None for a plain flight, whose ``q`` is the truth);
    ``sanitized_ticks`` how many ticks the station replaced a non-finite law force by the hold force.
    A mission: ``leg`` (N,) the leg flown at every tick (1-based, 0: none; None without a mission), and
    ``mission`` its outcome (``core.mission_record``: the ``mission.*`` values without the prefix, and
    ``legs``, each leg's metrics); the flight ends as ``fly_station``'s, at most ``duration`` s."""

    t: Array
    q: Array
    dq: Array
    target: Array
    force: Array
    estimates: Array
    tilt: Array
    at_limit: NDArray[np.bool_]
    mode: str
    gains: Gains
    summary: dict[str, float | bool | None]
    tension: Array
    slack: NDArray[np.bool_]
    modes: tuple[str, ...] | None = None
    true_q: Array | None = None
    true_dq: Array | None = None
    sanitized_ticks: int = 0
    leg: NDArray[np.int64] | None = None
    mission: dict[str, object] | None = None
