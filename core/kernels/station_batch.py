"""One flight of either kind, and many over the cores: ``fly_flight`` (``core.engine.run_flight``,
``core.compiled_flight``) and ``fly_batch_supervised`` (``core.engine.run_batch``)."""

from __future__ import annotations

import numpy as np

from core.kernels.flight import fly
from core.kernels.flight_state import N_FLIGHT_STATE, flight_wind, new_flight_state, new_station_state
from core.kernels.jit import kernel, parallel_kernel, prange
from core.kernels.layout import N_RECORD
from core.kernels.lockstep import fly_lanes, lockstep_jobs
from core.kernels.station_flight import fly_supervised
from core.kernels.supervision import V_ON


@kernel
def start_state(setup: np.ndarray, gains: np.ndarray, sup: np.ndarray, mission: np.ndarray) -> np.ndarray:
    """The loop state (``core.kernels.flight_state``) at the start of the flight ``fly_flight`` flies."""
    if sup[V_ON] != 0.0:
        return new_station_state(setup, gains, sup, mission)
    return new_flight_state(setup, N_FLIGHT_STATE)


@kernel
def fly_flight(
    setup: np.ndarray,
    plant: np.ndarray,
    gains: np.ndarray,
    lqr_gain: np.ndarray,
    sup: np.ndarray,
    bands: np.ndarray,
    series: np.ndarray,
    state: np.ndarray,
    summary: np.ndarray,
    record: np.ndarray,
    mission: np.ndarray,
    mission_out: np.ndarray,
) -> int:
    """``fly_supervised`` where the supervision record ``sup`` is on, the plain
    ``core.kernels.flight.fly`` elsewhere, from ``state`` (``start_state``) until ``record`` is full or the
    flight ends; the rows written."""
    if sup[V_ON] != 0.0:
        return fly_supervised(
            setup, plant, gains, lqr_gain, sup, bands, series, state, summary, record, mission, mission_out
        )
    return fly(setup, plant, gains, lqr_gain, bands, series, state, summary, record)


@parallel_kernel
def fly_batch_supervised(
    setup: np.ndarray,
    plant: np.ndarray,
    gains: np.ndarray,
    lqr_gain: np.ndarray,
    sup: np.ndarray,
    bands: np.ndarray,
    summary: np.ndarray,
    mission: np.ndarray,
    mission_out: np.ndarray,
) -> None:
    """Every row over the cores (``prange``), flown whole: the flights sweeps fly in groups side by side
    (``core.kernels.lockstep``), the others one by one by ``fly_flight``; ``mission`` and ``mission_out`` a
    row per flight (zero columns: no missions). Rows are independent (the noise is counter-based, the wind
    seeded per flight) and a group flies each of its flights as ``fly_flight`` does, so a flight's result
    does not depend on its batch or the thread count."""
    nothing = np.empty((0, N_RECORD))
    groups, alone = lockstep_jobs(setup, sup, mission)
    n_groups = groups.shape[0]
    for job in prange(n_groups + alone.shape[0]):
        if job < n_groups:
            fly_lanes(setup, plant, gains, lqr_gain, sup, bands, summary, groups[job])
            continue
        j = alone[job - n_groups]
        state = start_state(setup[j], gains[j], sup[j], mission[j])
        fly_flight(
            setup[j], plant[j], gains[j], lqr_gain[j], sup[j], bands, flight_wind(setup[j]), state, summary[j],
            nothing, mission[j], mission_out[j],
        )  # fmt: skip
