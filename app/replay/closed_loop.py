"""Counterfactual replay: re-fly a recorded flight on the simulator, as it was or with changes.

The flight is rebuilt from its log's ``swingfree`` metadata: the scenario (``scenario_record``: start,
target, plant, gains, disturbance, faults, wind, seeds ...; older logs: the individual keys), the controller
and, for supervised flights, the station's settings (``live.settings``). It is flown by the same code as
``swingfree fly`` (``fly_supervised`` under ``scenario.limits=vehicle``, else ``fly_sim``), so a simulated
flight re-flown without a change gives the same ticks and metrics.

A live flight (source ``zenoh`` or ``mavlink``) is re-flown on the simulator from its first recorded state
(positions, angles and rates of the first tick), to its recorded target, for its recorded length, at its
recorded tick rate, under the same supervision settings, on the plant ``swingfree identify`` fits to it
(``--plant identified``, the default for live flights), the logged plant (``logged``, the default for
simulated flights) or a ``[plant]`` TOML file.

The re-flown flight is a flight folder like any other (``flight.parquet``, ``metrics.json``,
``report.html``), with the metadata key ``replay_of`` (the original's folder name) and ``replay`` (what was
changed, the plant used, and ``t_offset``: the recorded time its ``t = 0`` corresponds to). Its report overlays the recorded flight, the re-flight with the recorded
gains (the model error) and, when something was changed, the re-flight with the changes.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import ConfigError, LogError
from app.recording.flight_result import FlightResult
from app.recording.library import flight_folder
from app.recording.logfile import FlightLog, read_log
from app.recording.recorder import FlightRecorder
from app.replay.identified import identified_plant, is_live
from app.replay.identified_lag import identify_with_lag
from app.replay.model_error import write_replay_report
from app.sim.headless import fly_sim
from app.station.settings import LiveSettings
from core.engine import CONTROLLERS
from core.identify_lag import LAG_NAME
from core.log_schema import TARGET_COLUMNS
from core.params import ParameterError, with_values
from core.scenario_record import ScenarioRecordError, scenario_from_record
from core.scenarios import Scenario, apply_overrides, validate

PLANT_SOURCES = ("identified", "logged")
STATE_Q = ("x", "y", "z", "gamma_x", "gamma_y")
STATE_DQ = ("dx", "dy", "dz", "dgamma_x", "dgamma_y")


def recorded_scenario(meta: Mapping[str, Any]) -> Scenario:
    """The scenario a log flew: its ``scenario_record``, or (older logs) the metadata's individual keys."""
    record = meta.get("scenario_record")
    if not isinstance(record, dict):
        record = {k: v for k, v in meta.items() if v is not None}
        record["name"] = str(meta.get("scenario", "replay"))
    try:
        return scenario_from_record(record)
    except (ScenarioRecordError, TypeError, ValueError) as exc:
        raise LogError(f"the log's scenario cannot be rebuilt: {exc}") from None


def recorded_settings(meta: Mapping[str, Any]) -> LiveSettings | None:
    """The station's settings of a supervised flight (metadata ``live.settings``), None if unsupervised."""
    live = meta.get("live")
    settings = live.get("settings") if isinstance(live, dict) else None
    if not isinstance(settings, dict):
        return None
    try:
        return LiveSettings.from_described(settings)
    except (ScenarioRecordError, TypeError, ValueError) as exc:
        raise LogError(f"the log's live settings cannot be rebuilt: {exc}") from None


def read_plant_file(path: Path) -> dict[str, object]:
    """The ``[plant]`` table of a TOML file (``swingfree identify``'s ``plant.toml``)."""
    try:
        with path.open("rb") as fh:
            table = tomllib.load(fh).get("plant")
    except FileNotFoundError:
        raise ConfigError(f"plant file {path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"plant file {path} is not valid TOML: {exc}") from None
    if not isinstance(table, dict) or not table:
        raise ConfigError(f"plant file {path} has no [plant] table")
    return dict(table)


def _live_start(log: FlightLog, sc: Scenario) -> Scenario:
    """``sc`` set up to fly the recorded live flight on the simulator: first state, target, length, rate."""
    frame = log.frame
    tracked = frame[frame["mode"].isin(("track", "degraded"))]
    first = tracked.iloc[0] if len(tracked) else frame.iloc[0]
    q0 = tuple(float(first[c]) for c in STATE_Q)
    dq0 = tuple(float(first[c]) for c in STATE_DQ)
    target = tuple(float(first[c]) for c in TARGET_COLUMNS)
    if not all(math.isfinite(v) for v in (*q0, *dq0, *target)):
        raise LogError(f"{log.path}: the first tracked tick has no finite state to start from")
    t = frame["t"].to_numpy(dtype=float)
    steps = np.diff(t)
    # Live loops tick on mocap and on the watchdog: the mean interval is the loop's rate.
    rate = steps.size / float(t[-1] - t[0]) if steps.size and t[-1] > t[0] else sc.control_rate
    rate = float(max(round(rate), 1))
    duration = float(t[-1] - float(first["t"]))
    # The plant is integrated at 1 kHz or faster, in whole steps per control tick.
    physics = rate * max(1, math.ceil(1000.0 / rate))
    return dataclasses.replace(
        sc,
        q0=q0,  # type: ignore[arg-type]
        dq0=dq0,  # type: ignore[arg-type]
        target=target,  # type: ignore[arg-type]
        duration=max(duration, 1.0 / rate),
        control_rate=rate,
        physics_rate=physics,
        disturbance=None,
        t0=0.0,
    )


def plant_for(log: FlightLog, sc: Scenario, plant_source: str | None) -> tuple[Scenario, dict[str, Any]]:
    """``sc`` on the plant ``plant_source`` asks for, and a description of it for the metadata."""
    source = plant_source or ("identified" if is_live(log.metadata) else "logged")
    if source == "logged":
        return sc, {"source": "logged"}
    if source == "identified":
        ident = identify_with_lag([log])
        values: dict[str, object] = dict(identified_plant(ident))
        described: dict[str, Any] = {"source": "identified", "identified": values}
        lag = ident.lag
        if lag is not None and lag.identifiable and lag.value is not None:
            # The vehicle's attitude lag, identified with the plant: the re-flight flies behind it too
            # (clipped to scenario.attitude_tau's valid range, [0, 5] s).
            tau = min(max(lag.value, 0.0), 5.0)
            described["identified"] = {**values, LAG_NAME: tau}
            sc = dataclasses.replace(sc, plant_model="attitude", attitude_tau=tau)
    else:
        path = Path(source)
        values = read_plant_file(path)
        described = {"source": "file", "file": str(path), "values": values}
    try:
        return dataclasses.replace(sc, plant=with_values(sc.plant, values)), described
    except ParameterError as exc:
        raise ConfigError(f"plant {source}: {exc}") from None


def replay_scenario(
    log: FlightLog, overrides: Mapping[str, object] | None, plant_source: str | None
) -> tuple[Scenario, dict[str, Any]]:
    """The scenario the re-flight flies: recorded, on the chosen plant, with ``overrides`` applied."""
    sc = recorded_scenario(log.metadata)
    if is_live(log.metadata):
        sc = _live_start(log, sc)
    sc, plant = plant_for(log, sc, plant_source)
    sc = apply_overrides(sc, dict(overrides or {}))
    validate(sc)
    return sc, plant


def live_offset(log: FlightLog) -> float:
    """Recorded time (s) of the tick a live re-flight starts from (its ``t = 0``); 0 for simulated flights."""
    if not is_live(log.metadata):
        return 0.0
    tracked = log.frame[log.frame["mode"].isin(("track", "degraded"))]
    return float(np.asarray((tracked if len(tracked) else log.frame)["t"])[0])


def fly_like_fly(
    sc: Scenario,
    controller: str,
    settings: LiveSettings | None,
    recorder: FlightRecorder,
    flight_seed: int = 0,
) -> FlightResult:
    """Fly ``sc`` exactly as ``swingfree fly`` does: supervised under vehicle limits, else the bare loop;
    ``flight_seed``: the recorded per-flight seed of the wind and the mocap noise (a sweep row's)."""
    if sc.limits == "vehicle":
        from app.station.sim_port import fly_supervised

        return fly_supervised(sc, controller, settings or LiveSettings(), recorder, seed=flight_seed)
    return fly_sim(sc, controller, recorder, flight_seed=flight_seed)


def recorded_flight_seed(metadata: Mapping[str, Any]) -> int:
    """The per-flight seed a log was flown with (``flight_seed``; 0 for older logs and flights of their own)."""
    value = metadata.get("flight_seed", 0)
    return value if isinstance(value, int) and not isinstance(value, bool) and value >= 0 else 0


def _reflight(
    log: FlightLog,
    sc: Scenario,
    controller: str,
    folder: Path,
    extra: Mapping[str, Any],
    report: bool,
) -> dict[str, Any]:
    """Fly ``sc`` into ``folder`` as a flight of its own (``replay_of`` the original); returns its metrics."""
    from app.recording.writing import write_flight

    settings = recorded_settings(log.metadata)
    started_at = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
    recorder = FlightRecorder(with_truth=True, journal=folder, metadata={"started_at": started_at})
    try:
        result = fly_like_fly(sc, controller, settings, recorder, recorded_flight_seed(log.metadata))
    except BaseException:
        recorder.abort()
        raise
    meta = dict(result.metadata)
    meta.update(started_at=started_at, replay_of=original_name(log), replay=dict(extra))
    return write_flight(folder, FlightResult(recorder=result.recorder, metadata=meta), controller, report)


def original_name(log: FlightLog) -> str:
    """The original's folder name (the log's file name for a log outside a flight folder)."""
    return log.path.parent.name if log.path.name == "flight.parquet" else log.path.name


def replay_flight(
    folder: str | Path,
    overrides: Mapping[str, object] | None = None,
    controller: str | None = None,
    plant_source: str | None = None,
    out: str | Path | None = None,
    *,
    into: str | Path | None = None,
    report: bool = True,
) -> Path:
    """Re-fly the flight in ``folder`` (a flight folder or its ``flight.parquet``); the new flight's folder.

    ``overrides``: dotted ``--set`` changes (``{"gains.k_px": 5.2}``); ``controller``: another law
    (default the recorded one); ``plant_source``: ``identified``, ``logged`` or a ``[plant]`` TOML path
    (default: identified for live flights, logged for simulated ones). The new flight goes into ``into``
    when given (``swingfree replay --out DIR``), else into a new folder of the flight library ``out``
    (default: the library the original lies in). When anything is changed, the re-flight with the recorded
    gains is written beside it (``recorded_gains/``) and all three are overlaid in ``report.html``.
    """
    log = read_log(folder)
    meta = log.metadata
    name = controller or str(meta.get("controller", "adaptive"))
    if name not in CONTROLLERS:
        raise ParameterError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
    changes = {str(k): v for k, v in (overrides or {}).items()}
    changed = bool(changes) or name != meta.get("controller")
    sc, plant = replay_scenario(log, changes, plant_source)
    if into is not None:
        target = Path(into)
    else:
        root = Path(out) if out is not None else log.path.parent.parent
        target = flight_folder(root, sc.name, name)
    extra = {"overrides": changes, "controller": name, "plant": plant, "t_offset": live_offset(log)}
    _reflight(log, sc, name, target, extra, report=False)
    flights = [log, read_log(target)]
    if changed:  # the model error needs the recorded gains and law on the same plant
        base_sc, _ = replay_scenario(log, {}, plant_source)
        base_name = str(meta.get("controller", "adaptive"))
        base = target / "recorded_gains"
        _reflight(log, base_sc, base_name, base, {**extra, "overrides": {}, "controller": base_name}, False)
        flights = [log, read_log(base), flights[1]]
    if report:
        write_replay_report(flights, target / "report.html")
    return target


def parse_overrides(assignments: Sequence[str]) -> dict[str, object]:
    """``--set KEY=VALUE`` assignments as dotted overrides."""
    from core.scenarios import parse_assignment

    return dict(parse_assignment(a) for a in assignments)
