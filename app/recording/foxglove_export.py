"""The Foxglove channels of a recorded flight (issue 26): a ``FlightLog`` as ``SceneFrame``s and messages.

``swingfree export LOG --format mcap`` (``app.recording.export``) writes, besides its JSON channels, the channels
that the live Foxglove server publishes, built by the same ``transports.foxglove_scene``:

- ``/swingfree/<vehicle>/scene`` (``foxglove.SceneUpdate``, protobuf): one message every ``SCENE_RATE`` Hz of
  flight time (every k-th tick, k = ``round(control_rate / SCENE_RATE)``);
- ``/tf`` (``foxglove.FrameTransforms``, protobuf): ``world`` to ``quad`` and ``payload`` at the same ticks;
- ``/swingfree/<vehicle>/state`` (JSON ``swingfree.State``): every k-th tick, at most ``STATE_RATE`` Hz;
- ``/swingfree/<vehicle>/events`` (``foxglove.Log``, protobuf): one per event of the metadata.

A frame is built from the log's columns (world frame z up, m, N): the quadrotor at ``x y z``; its attitude
from the ``q_w q_x q_y q_z`` columns where a log has them, else the attitude the commanded force ``f_x f_y
f_z`` implies (``core.attitude.attitude_from_force``, its direction only, at the yaw of the live settings);
the payload at ``core.model.payload_position(q, plant)`` with the metadata's plant; ``slack`` from the log's
``slack`` column (False without one); the target ``x_d y_d z_d``; the trail of the last ``TRAIL_S`` s at
``TRAIL_RATE`` Hz; the floor at the metadata scenario's ``ground_z``. The vehicle is the one given, else the
metadata's ``vehicle``, else ``quad1``. Log times are ``started_at + t`` in ns.
"""

from __future__ import annotations

import dataclasses
import heapq
import json
import math
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from mcap.writer import Writer

from app.errors import LogError
from app.recording.logfile import FlightLog
from core.attitude import AttitudeLimits, attitude_from_force
from core.metrics import compute_metrics
from core.model import payload_position
from core.params import PLANT_NAMES, PlantParams
from transports.foxglove_scene import (
    TF_TOPIC,
    SceneFrame,
    check_vehicle,
    events_topic,
    frame_transforms,
    log_message,
    scene_topic,
    scene_update,
    state_message,
    state_topic,
    topic_schemas,
)

SCENE_RATE = 50.0  # Hz of flight time: scene updates and frame transforms
STATE_RATE = 200.0  # Hz, at most: the state JSON
TRAIL_S = 2.0  # s of trail behind the quadrotor
TRAIL_RATE = 20.0  # Hz: the trail's points
DEFAULT_VEHICLE = "quad1"
#: A log's attitude columns (body FLU to world, ``[w, x, y, z]``), used when present.
ATTITUDE_COLUMNS = ("q_w", "q_x", "q_y", "q_z")
#: Columns that go into the state JSON as they are, where the log has them.
STATE_EXTRA_COLUMNS = ("cx_hat", "cy_hat", "cz_hat", "tension", "slack")
_DIRECTION_ONLY = AttitudeLimits(tilt_max=math.radians(88.9), thrust_min=0.0, thrust_max=1e12)
_STATE = ("x", "y", "z", "gamma_x", "gamma_y")
_RATES = ("dx", "dy", "dz", "dgamma_x", "dgamma_y")


def vehicle_of(log: FlightLog, vehicle: str | None = None) -> str:
    """The vehicle of the topics: ``vehicle``, else the metadata's, else ``quad1`` (``ParameterError`` if bad)."""
    name = vehicle or log.metadata.get("vehicle") or DEFAULT_VEHICLE
    return check_vehicle(str(name))


def plant_params(meta: Mapping[str, Any]) -> PlantParams:
    """The metadata's plant (its numeric ``PLANT_NAMES``), the defaults for the rest."""
    plant = meta.get("plant") or {}
    known = {k: float(v) for k, v in plant.items() if k in PLANT_NAMES and isinstance(v, int | float)}
    return dataclasses.replace(PlantParams(), **known)


def ground_z_of(meta: Mapping[str, Any]) -> float | None:
    """The scenario's floor height (m, world z) or None when the flight had no floor."""
    record = meta.get("scenario_record")
    z = record.get("ground_z") if isinstance(record, Mapping) else None
    if isinstance(z, int | float) and not isinstance(z, bool) and math.isfinite(z):
        return float(z)
    return None


def _yaw_of(meta: Mapping[str, Any]) -> float:
    live = meta.get("live")
    settings = live.get("settings") if isinstance(live, Mapping) else None
    yaw = settings.get("yaw") if isinstance(settings, Mapping) else None
    return float(yaw) if isinstance(yaw, int | float) and math.isfinite(yaw) else 0.0


def decimation(t: np.ndarray, rate: float, at_most: bool = False) -> int:
    """Every how many ticks a ``rate`` Hz stream takes one (``at_most``: never faster than ``rate``)."""
    if t.size < 2:
        return 1
    dt = float(np.median(np.diff(t)))
    if not (math.isfinite(dt) and dt > 0.0):
        return 1
    k = 1.0 / (rate * dt)
    return max(1, math.ceil(k - 1e-9) if at_most else round(k))


def _floats(log: FlightLog, names: tuple[str, ...]) -> list[list[float]]:
    return [log.frame[n].to_numpy(dtype=np.float64).tolist() for n in names]


def scene_frames(
    log: FlightLog, vehicle: str, base_ns: int, rate: float = SCENE_RATE
) -> Iterator[tuple[int, SceneFrame]]:
    """``(tick index, SceneFrame)`` every ``decimation(t, rate)`` ticks, from the first tick on."""
    frame, meta = log.frame, log.metadata
    n = len(frame)
    if n == 0:
        return
    t = frame["t"].to_numpy(dtype=np.float64)
    every = decimation(t, rate)
    trail_every = decimation(t, TRAIL_RATE)
    trail_n = max(1, round(TRAIL_S * TRAIL_RATE))
    params = plant_params(meta)
    ground_z = ground_z_of(meta)
    yaw = _yaw_of(meta)
    x, y, z, gx, gy = _floats(log, _STATE)
    xd, yd, zd = _floats(log, ("x_d", "y_d", "z_d"))
    fx, fy, fz = _floats(log, ("f_x", "f_y", "f_z"))
    att = _floats(log, ATTITUDE_COLUMNS) if all(c in frame for c in ATTITUDE_COLUMNS) else None
    slack = frame["slack"].to_numpy(dtype=bool).tolist() if "slack" in frame else [False] * n
    tl = t.tolist()
    for i in range(0, n, every):
        q = (x[i], y[i], z[i], gx[i], gy[i])
        force = (fx[i], fy[i], fz[i])
        if att is not None:
            attitude: tuple[float, float, float, float] | None = (att[0][i], att[1][i], att[2][i], att[3][i])
        else:
            sp = attitude_from_force(force, yaw, _DIRECTION_ONLY)
            attitude = sp.q if sp.valid and fz[i] > 0.0 else None
        p = payload_position(q, params) if all(math.isfinite(v) for v in q) else (math.nan,) * 3
        last = i - i % trail_every  # the trail's points lie on a fixed grid of ticks, then the present one
        first = max(0, last - (trail_n - 1) * trail_every)
        trail = [(x[j], y[j], z[j]) for j in range(first, last + 1, trail_every) if tl[j] >= tl[i] - TRAIL_S]
        if last != i:
            trail.append((x[i], y[i], z[i]))
        yield (
            i,
            SceneFrame(
                t_ns=base_ns + round(tl[i] * 1e9),
                vehicle=vehicle,
                quad=(x[i], y[i], z[i]),
                attitude=attitude,
                payload=(float(p[0]), float(p[1]), float(p[2])),
                slack=bool(slack[i]),
                target=(xd[i], yd[i], zd[i]),
                force=force,
                trail=tuple(trail),
                ground_z=ground_z,
            ),
        )


def state_messages(log: FlightLog, base_ns: int, rate: float = STATE_RATE) -> Iterator[tuple[int, dict]]:
    """``(log time ns, state_message)`` every ``decimation(t, rate, at_most=True)`` ticks."""
    frame = log.frame
    n = len(frame)
    if n == 0:
        return
    t = frame["t"].to_numpy(dtype=np.float64)
    every = decimation(t, rate, at_most=True)
    qs = _floats(log, _STATE)
    dqs = _floats(log, _RATES)
    target = _floats(log, ("x_d", "y_d", "z_d"))
    force = _floats(log, ("f_x", "f_y", "f_z"))
    (mp_hat,) = _floats(log, ("mp_hat",))
    modes = frame["mode"].astype(str).tolist()
    legs = frame["leg"].to_numpy(dtype=np.int64).tolist() if "leg" in frame else [0] * n
    extras: dict[str, list[Any]] = {}
    for c in STATE_EXTRA_COLUMNS:
        if c in frame:
            col = frame[c]
            extras[c] = col.to_numpy(dtype=bool if col.dtype == bool else np.float64).tolist()
    tl = t.tolist()
    for i in range(0, n, every):
        msg = state_message(
            tl[i],
            (qs[0][i], qs[1][i], qs[2][i], qs[3][i], qs[4][i]),
            (dqs[0][i], dqs[1][i], dqs[2][i], dqs[3][i], dqs[4][i]),
            (target[0][i], target[1][i], target[2][i]),
            (force[0][i], force[1][i], force[2][i]),
            mp_hat[i],
            modes[i],
            legs[i],
            **{k: v[i] for k, v in extras.items()},
        )
        yield base_ns + round(tl[i] * 1e9), msg


def sorted_events(meta: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The metadata's events with a numeric ``t`` (s), in time order."""
    events = [
        e for e in meta.get("events") or [] if isinstance(e, dict) and isinstance(e.get("t"), int | float)
    ]
    return sorted(events, key=lambda e: float(e["t"]))


def register_channels(writer: Writer, vehicle: str) -> dict[str, int]:
    """Register the Foxglove schemas and channels with ``writer``: topic -> channel id."""
    out: dict[str, int] = {}
    for ts in topic_schemas(vehicle):
        sid = writer.register_schema(ts.schema_name, ts.schema_encoding, ts.schema_data)
        out[ts.topic] = writer.register_channel(ts.topic, ts.message_encoding, sid)
    return out


def foxglove_messages(log: FlightLog, vehicle: str, base_ns: int) -> Iterator[tuple[int, str, bytes]]:
    """``(log time ns, topic, encoded message)`` of every Foxglove channel, in time order."""

    def scenes() -> Iterator[tuple[int, int, str, bytes]]:
        scene, tf = scene_topic(vehicle), TF_TOPIC
        for _, f in scene_frames(log, vehicle, base_ns):
            yield f.t_ns, 0, scene, scene_update(f).encode()
            yield f.t_ns, 1, tf, frame_transforms(f).encode()

    def states() -> Iterator[tuple[int, int, str, bytes]]:
        topic, encode = state_topic(vehicle), msgspec.json.Encoder().encode  # strict JSON: no NaN in a state
        for ns, msg in state_messages(log, base_ns):
            yield ns, 2, topic, encode(msg)

    def events() -> Iterator[tuple[int, int, str, bytes]]:
        topic = events_topic(vehicle)
        for e in sorted_events(log.metadata):
            ns = base_ns + round(float(e["t"]) * 1e9)
            details = e.get("details")
            data = log_message(ns, str(e.get("kind", "")), details if isinstance(details, dict) else {})
            yield ns, 3, topic, data.encode()

    for ns, _, topic, data in heapq.merge(scenes(), states(), events(), key=lambda m: (m[0], m[1])):
        yield ns, topic, data


def metrics_metadata(log: FlightLog) -> dict[str, str]:
    """The flight's metrics as an MCAP metadata record (each top-level key's value as JSON text):
    ``metrics.json`` of the flight folder, else computed as ``swingfree metrics LOG --json`` does."""
    path = Path(log.path).parent / "metrics.json"
    if path.exists():
        try:
            metrics = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise LogError(f"{path}: cannot read the metrics ({exc})") from exc
        if not isinstance(metrics, dict):
            raise LogError(f"{path}: the metrics are not a JSON object")
    else:
        meta = log.metadata
        metrics = compute_metrics(log.measured, t0=float(meta.get("t0", 0.0) or 0.0))
        metrics["controller"] = meta.get("controller")
        metrics["scenario"] = meta.get("scenario")
        if "true_m_p" in log.frame:
            metrics["true_m_p"] = float(log.frame["true_m_p"].iloc[-1])
    return {str(k): json.dumps(v) for k, v in metrics.items()}
