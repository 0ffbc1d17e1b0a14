"""A recorded flight and its log metadata (docs/interfaces.md 3.1): what every flight hands to the writer."""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass
from typing import Any

from app.recording.recorder import FlightRecorder
from core.log_schema import LOG_VERSION
from core.metrics import THRESHOLDS
from core.params import as_dict
from core.scenario_record import scenario_record
from core.scenarios import Scenario


@dataclass(frozen=True, slots=True)
class FlightResult:
    """A flight's recorder (its ticks and events) and the ``swingfree`` metadata of its log."""

    recorder: FlightRecorder
    metadata: dict[str, Any]


def flight_metadata(
    sc: Scenario, controller: str, source: str, started_at: str | None = None, flight_seed: int = 0
) -> dict[str, Any]:
    """The ``swingfree`` Parquet metadata object of docs/interfaces.md 3.1 (``flight_seed``: a sweep row's
    per-flight seed of the wind and the mocap noise, 0 for a flight of its own; ``replay`` re-flies it)."""
    return {
        "version": LOG_VERSION,
        "controller": controller,
        "scenario": sc.name,
        "plant": as_dict(sc.plant),
        "gains": as_dict(sc.gains),
        "thresholds": dict(THRESHOLDS),
        "t0": sc.t0,
        "source": source,
        "started_at": started_at or dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "target": list(sc.target),
        "q0": list(sc.q0),
        "barrier": sc.barrier,
        "barrier_in_z": sc.barrier_in_z,
        "control_rate": sc.control_rate,
        "physics_rate": sc.physics_rate,
        "plant_model": sc.plant_model,
        "attitude_tau": sc.attitude_tau if sc.plant_model == "attitude" else None,
        "limits": sc.limits,
        "max_tilt_deg": sc.max_tilt_deg if sc.limits == "vehicle" else None,
        "duration": sc.duration,
        # Every field of the scenario (faults, wind, seeds, dq0 ...): what `swingfree replay` re-flies.
        "scenario_record": scenario_record(sc),
        "flight_seed": int(flight_seed),
        "disturbance": None
        if sc.disturbance is None
        else {
            "t": sc.disturbance.t,
            "dgamma_x": sc.disturbance.dgamma_x,
            "dgamma_y": sc.disturbance.dgamma_y,
        },
    }
