"""Many supervised flights over the cores: ``fly_batch_supervised`` (``core.engine.run_batch``)."""

from __future__ import annotations

import numpy as np

from core.kernels.flight import fly
from core.kernels.jit import parallel_kernel, prange
from core.kernels.layout import N_RECORD
from core.kernels.station_flight import fly_supervised
from core.kernels.supervision import V_ON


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
    """Every row over the cores (``prange``): ``fly_supervised`` where the supervision record is on, the plain
    ``core.kernels.flight.fly`` elsewhere; ``mission`` and ``mission_out`` a row per flight (zero columns:
    no missions). Rows are independent (the noise is counter-based, the wind seeded per flight), so a
    flight's result does not depend on its batch or the thread count."""
    nothing = np.empty((0, N_RECORD))
    for j in prange(setup.shape[0]):
        if sup[j, V_ON] != 0.0:
            fly_supervised(
                setup[j], plant[j], gains[j], lqr_gain[j], sup[j], bands, summary[j], nothing, mission[j],
                mission_out[j],
            )  # fmt: skip
        else:
            fly(setup[j], plant[j], gains[j], lqr_gain[j], bands, summary[j], nothing)
