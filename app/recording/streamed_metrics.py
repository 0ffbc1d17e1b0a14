"""The metrics of a saved log too long to read whole: one pass over its row groups (``core.log_metrics``).

A paced or live flight of hours keeps flat memory in the air (its journal); this keeps it flat when the
flight is done too. Two passes read a row group at a time: the time column first (where the counted
flight ends, since the tail is its last 10 s), then the columns the metrics read. Equal to
``core.metrics.compute_metrics`` of the whole log to rounding (tests/test_long_flight.py). A mission's
legs are still measured from their columns read whole (``core.metrics.leg_metrics``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from app.recording.logfile import iter_row_groups, metrics_until, read_log, read_metadata
from core.log_metrics import PASS_COLUMNS, LogPass, PassState, add_log_chunk, new_accumulators, pass_metrics
from core.log_schema import GAIN_COLUMNS, TARGET_COLUMNS
from core.metrics import leg_metrics


def streamed_log_metrics(path: Path, metadata: Mapping[str, Any]) -> dict[str, Any]:
    """The ``metrics.json`` object of the log at ``path`` flown as ``metadata`` says (its controller and
    scenario), read a row group at a time; ``MetricsError`` when no tick follows ``t0``, ``LogError`` when
    the file is unreadable."""
    meta = read_metadata(path)
    raw = meta.get("thresholds")
    thresholds = {k: float(v) for k, v in raw.items()} if isinstance(raw, dict) else None
    found = metrics_until(meta)
    until = math.inf if found is None else found
    t_end = -math.inf
    legs = False
    true_m_p: float | None = None
    for group in iter_row_groups(path, ("t", "leg", "true_m_p")):
        t = group["t"]
        counted = t[t < until]
        if counted.size:
            t_end = float(counted[-1])
        if "leg" in group and bool(np.any(group["leg"] > 0)):
            legs = True
        if "true_m_p" in group and group["true_m_p"].size:
            true_m_p = float(group["true_m_p"][-1])
    spec = LogPass(t0=float(meta.get("t0", 0.0) or 0.0), t_end=t_end, until=until, thresholds=thresholds)
    acc, state = new_accumulators(), PassState()
    for group in iter_row_groups(path, (*PASS_COLUMNS, "mp_hat")):
        state = add_log_chunk(acc, group, spec, state)
    metrics = pass_metrics(acc, spec, state)
    metrics["controller"] = metadata.get("controller")
    metrics["scenario"] = metadata.get("scenario")
    if true_m_p is not None:
        metrics["true_m_p"] = true_m_p
    if legs:
        log = read_log(path, columns=("t", "leg", *PASS_COLUMNS[1:], *TARGET_COLUMNS, *GAIN_COLUMNS))
        metrics["legs"] = leg_metrics(log.frame, thresholds)
    return metrics
