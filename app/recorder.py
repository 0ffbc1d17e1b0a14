"""Flight recorder: one row per control tick (INTERFACES.md 3.1), written to ``flight.parquet``."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from core.controllers.base import ControlOutput, Measurement
from core.log_schema import GAIN_COLUMNS, METADATA_KEY, NUMERIC_COLUMNS, TRUE_COLUMNS
from core.params import Gains, as_dict


class FlightRecorder:
    """Collects control ticks in memory; ``frame()`` gives the log as a DataFrame.

    Appending is cheap (a tuple per tick); gains are flattened only when the ``Gains`` value changes.
    """

    def __init__(self, with_truth: bool) -> None:
        self.with_truth = with_truth
        self._rows: list[tuple[float, ...]] = []
        self._modes: list[str] = []
        self._gains: Gains | None = None
        self._gain_values: tuple[float, ...] = ()
        self.events: list[dict[str, Any]] = []

    def __len__(self) -> int:
        return len(self._rows)

    def append(
        self,
        t: float,
        meas: Measurement,
        target: Sequence[float],
        out: ControlOutput,
        mode: str,
        gains: Gains,
        truth: Measurement | None = None,
        true_m_p: float = math.nan,
    ) -> None:
        """Record one tick: time in s, the measurement the controller used, its output and the gains in force."""
        if gains is not self._gains:
            self._gains = gains
            self._gain_values = tuple(as_dict(gains).values())
        est = out.estimates
        row = (
            t,
            *meas.q,
            *meas.dq,
            *target,
            *out.force,
            est.m_p_hat,
            est.c_x_hat,
            est.c_y_hat,
            est.c_z_hat,
            *self._gain_values,
        )
        if self.with_truth:
            tr = truth if truth is not None else meas
            row = (*row, *tr.q, *tr.dq, true_m_p)
        self._rows.append(row)
        self._modes.append(mode)

    def event(self, t: float, kind: str, details: dict[str, Any] | None = None) -> None:
        """Record an event (disturbance, gain change, mode change, operator action) at ``t`` s."""
        self.events.append(
            {"t": float(t), "kind": kind, "details": json.dumps(details or {}, sort_keys=True)}
        )

    def frame(self) -> pd.DataFrame:
        """The recorded ticks as a DataFrame with the columns of INTERFACES.md 3.1."""
        names = list(NUMERIC_COLUMNS) + (list(TRUE_COLUMNS) if self.with_truth else [])
        data = np.array(self._rows, dtype=float).reshape(len(self._rows), len(names))
        df = pd.DataFrame(data, columns=names)
        df.insert(len(NUMERIC_COLUMNS), "mode", pd.Series(self._modes, dtype="string"))
        return df


def write_log(path: Path, df: pd.DataFrame, metadata: dict[str, Any], events: list[dict[str, Any]]) -> None:
    """Write ``df`` as Parquet with the ``swingfree`` metadata object (events embedded in it)."""
    meta = dict(metadata)
    meta["events"] = events
    table = pa.Table.from_pandas(df, preserve_index=False)
    existing = table.schema.metadata or {}
    table = table.replace_schema_metadata({**existing, METADATA_KEY.encode(): json.dumps(meta).encode()})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    tmp.replace(path)


__all__ = ["GAIN_COLUMNS", "FlightRecorder", "write_log"]
