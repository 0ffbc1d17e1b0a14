"""The attitude lag in ``swingfree identify``: which logs have one, the joint fit, and how it is reported.

``flight.parquet`` (``core.log_schema``) holds no attitude columns: the commanded attitude is the one the
logged commanded force ``f_x, f_y, f_z`` implies (``core.attitude.attitude_from_force``), and the actual one
is seen only through the motion it causes (eq 1 with the force ``T b3(t)``). A log *has an attitude* when
its vehicle turned the force into one: every live flight (``source`` zenoh or mavlink: a real quadrotor
always has an attitude loop), and simulated flights of ``plant_model = "attitude"`` (``core.plant_attitude``). The
lag ``attitude_tau`` (s) is then fitted with the plant (``core.identify.LagModel``); the logs of the point
plant, which applies the force at once, have no lag to fit and their output has no ``attitude_tau``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from app.errors import LogError
from app.recording.logfile import FlightLog
from app.replay.identified import identify_logs, is_live
from core.attitude import DEFAULT_TILT_MAX
from core.identify import Identification
from core.identify_lag import LAG_NAME, LagModel
from core.params import PlantParams


def plant_kind(meta: Mapping[str, Any]) -> str:
    """``attitude`` when the log's vehicle had an attitude to lag: a live flight (``source`` zenoh or mavlink;
    ``plant_model`` there only names the simulator's model, which did not fly), or a simulated flight of
    ``plant_model = "attitude"``; else ``point``."""
    if is_live(meta):  # a quadrotor always turns the force into an attitude
        return "attitude"
    return str(meta.get("plant_model") or "point")


def lag_model(logs: Sequence[FlightLog]) -> LagModel | None:
    """The attitude model of ``logs`` (None: the point plant, no attitude); ``LogError`` if they disagree.

    Limits as the simulated vehicle had them: tilt ``max_tilt_deg`` under ``limits = vehicle``, else 35 deg;
    thrust ``2 (m_q + m_p) g`` of the log's plant (``core.plant_attitude.default_limits``).
    """
    kinds = {plant_kind(log.metadata) for log in logs}
    if len(kinds) > 1:
        raise LogError("the logs mix plant models (point and attitude); fit one kind of vehicle at a time")
    if kinds != {"attitude"}:
        return None
    meta = logs[0].metadata
    plant = meta.get("plant") or {}
    base = PlantParams()
    m = float(plant.get("m_q", base.m_q)) + float(plant.get("m_p", base.m_p))
    tilt = DEFAULT_TILT_MAX
    if meta.get("limits") == "vehicle" and meta.get("max_tilt_deg") is not None:
        tilt = math.radians(float(meta["max_tilt_deg"]))
    return LagModel(tilt_max=tilt, thrust_max=2.0 * m * float(plant.get("g", base.g)))


def identify_with_lag(logs: Sequence[FlightLog]) -> Identification:
    """``app.replay.identified.identify_logs``, with the attitude lag fitted jointly when the logs have one."""
    return identify_logs(logs, lag=lag_model(logs))


def lag_json(ident: Identification) -> dict[str, Any]:
    """``{"attitude_tau": {"value", "ci", "identifiable"}}``, or nothing when the logs have no attitude."""
    e = ident.lag
    if e is None:
        return {}
    return {LAG_NAME: {"value": e.value, "ci": list(e.ci) if e.ci else None, "identifiable": e.identifiable}}


def lag_note(ident: Identification) -> str:
    """The table's line for the lag: its value and interval, why it is not identifiable, or why not fitted."""
    e = ident.lag
    if e is None:
        return "attitude lag: not fitted (the logs have no attitude: point plant, force applied at once)"
    if e.identifiable and e.value is not None and e.ci is not None:
        row = f"{LAG_NAME:<10} {e.value:>12.5g}  [{e.ci[0]:.5g}, {e.ci[1]:.5g}]"
        return row.ljust(53) + " s (scenario key)"
    return f"{LAG_NAME:<10} {'not identifiable':>12}  ({e.reason})"


def lag_toml(ident: Identification) -> str:
    """A ``[scenario]`` table with the identified lag and the plant model it belongs to (empty without one):
    ``attitude_tau`` is a scenario key, so ``--config plant.toml`` flies the attitude-lag plant with it."""
    e = ident.lag
    if e is None:
        return ""
    if not (e.identifiable and e.value is not None):
        return f"# not identifiable from these flights: {LAG_NAME}\n"
    return f'[scenario]\nplant_model = "attitude"\n{LAG_NAME} = {min(max(e.value, 0.0), 5.0)!r}\n'
