"""Export a flight log to CSV or to MCAP: JSON channels and the Foxglove scene (Foxglove plays it back in 3D).

MCAP layout; log times are ``started_at + t`` in ns (flight time on the wall clock of the flight's start):

``/swingfree/tick`` (JSON, ``swingfree.Tick``)
    one message per control tick: ``t`` (s), the state ``x y z`` (m), ``gamma_x gamma_y`` (rad), their rates,
    the target, the force (N, world frame), the estimates (null for the LQR), ``mode`` and, for simulated
    flights, the ``true_*`` columns. Gains are not repeated here.
``/swingfree/gains`` (JSON)
    the gains in force: one message at the start and one at each change (``{"t": s, "gains": {...}}``).
``/swingfree/events`` (JSON)
    the event table: ``{"t": s, "kind": str, "details": {...}}``.
``/swingfree/flight`` (JSON)
    one message at the start with the log's ``swingfree`` metadata object (also an MCAP metadata record).
``/swingfree/<vehicle>/scene``, ``/tf``, ``/swingfree/<vehicle>/state``, ``/swingfree/<vehicle>/events``
    the channels of the live Foxglove server, built by the same ``transports.foxglove_scene``
    (``app.recording.foxglove_export``): ``foxglove.SceneUpdate`` at 50 Hz of flight time (quadrotor, cable,
    payload, target, trail, force arrow, floor; frame ``world``, z up, m), ``foxglove.FrameTransforms``
    ``world`` to ``quad`` and ``payload`` at the same ticks, the state JSON (errors, swing in deg, forces,
    estimates, mode, leg) at most 200 Hz, the events as ``foxglove.Log``. The vehicle: ``--vehicle``, else
    the metadata's, else ``quad1``.

MCAP metadata records: ``swingfree`` (the log's metadata) and ``metrics`` (``metrics.json`` of the flight
folder, else the metrics computed as ``swingfree metrics`` does), each key's value as JSON text.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
from mcap.writer import CompressionType, Writer

from app.recording.foxglove_export import (
    foxglove_messages,
    metrics_metadata,
    register_channels,
    sorted_events,
    vehicle_of,
)
from app.recording.logfile import FlightLog
from core.log_schema import GAIN_COLUMNS
from core.params import GAIN_NAMES

FORMATS = ("csv", "mcap")

_NUMBER_OR_NULL = {"type": ["number", "null"]}
#: The ticks' JSON (floats, None and strings only): msgspec, ~15x faster than ``json.dumps``.
_TICK_JSON = msgspec.json.Encoder().encode


def export_csv(log: FlightLog, out: Path) -> Path:
    """Every column of the log, one row per tick, with a header line; metadata stays in the Parquet file."""
    table = pa.Table.from_pandas(log.frame, preserve_index=False)
    tmp = out.with_name(out.name + ".tmp")
    pacsv.write_csv(table.replace_schema_metadata(None), tmp)
    tmp.replace(out)
    return out


def _start_ns(meta: dict[str, Any]) -> int:
    """``started_at`` as ns since the Unix epoch (0 when the log has none)."""
    text = meta.get("started_at")
    if isinstance(text, str):
        try:
            stamp = dt.datetime.fromisoformat(text)
        except ValueError:
            return 0
        if stamp.tzinfo is None:
            stamp = stamp.replace(tzinfo=dt.UTC)
        return round(stamp.timestamp() * 1e9)
    return 0


def _column_lists(log: FlightLog, names: list[str]) -> list[list[Any]]:
    """Python lists of the columns, NaN and infinities as None (strict JSON)."""
    out: list[list[Any]] = []
    for name in names:
        col = log.frame[name]
        if col.dtype.kind == "f":
            values = col.to_numpy(dtype=np.float64)
            if np.isfinite(values).all():
                out.append(values.tolist())
            else:
                obj = values.astype(object)
                obj[~np.isfinite(values)] = None
                out.append(obj.tolist())
        else:
            out.append([None if v is None else str(v) for v in col.tolist()])
    return out


def _tick_schema(names: list[str]) -> dict[str, Any]:
    props: dict[str, Any] = {n: dict(_NUMBER_OR_NULL) for n in names}
    props["mode"] = {"type": "string"}
    return {"title": "swingfree.Tick", "type": "object", "properties": props}


def _json(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False, default=str).encode()


def _clean(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def export_mcap(log: FlightLog, out: Path, vehicle: str | None = None) -> Path:
    """Write ``log`` as MCAP with the channels of the module docstring (topics of ``vehicle``: ``vehicle_of``)."""
    frame = log.frame
    vehicle = vehicle_of(log, vehicle)
    meta = _clean(dict(log.metadata))
    metrics = metrics_metadata(log)
    base_ns = _start_ns(meta)
    tick_names = [c for c in frame.columns if c not in GAIN_COLUMNS and c != "mode"]
    columns = _column_lists(log, tick_names)
    t = frame["t"].to_numpy(dtype=np.float64)
    modes = frame["mode"].astype(str).tolist()
    stamps = (base_ns + np.round(t * 1e9)).astype(np.int64).tolist()
    tmp = out.with_name(out.name + ".tmp")
    with tmp.open("wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library="swingfree")
        sid_tick = w.register_schema("swingfree.Tick", "jsonschema", _json(_tick_schema(tick_names)))
        sid_gains = w.register_schema(
            "swingfree.Gains",
            "jsonschema",
            _json(
                {
                    "title": "swingfree.Gains",
                    "type": "object",
                    "properties": {
                        "t": {"type": "number"},
                        "gains": {
                            "type": "object",
                            "properties": {g: {"type": "number"} for g in GAIN_NAMES},
                        },
                    },
                }
            ),
        )
        sid_event = w.register_schema(
            "swingfree.Event",
            "jsonschema",
            _json(
                {
                    "title": "swingfree.Event",
                    "type": "object",
                    "properties": {
                        "t": {"type": "number"},
                        "kind": {"type": "string"},
                        "details": {"type": "object"},
                    },
                }
            ),
        )
        sid_flight = w.register_schema(
            "swingfree.Flight", "jsonschema", _json({"title": "swingfree.Flight", "type": "object"})
        )
        ch_tick = w.register_channel("/swingfree/tick", "json", sid_tick)
        ch_gains = w.register_channel("/swingfree/gains", "json", sid_gains)
        ch_event = w.register_channel("/swingfree/events", "json", sid_event)
        ch_flight = w.register_channel("/swingfree/flight", "json", sid_flight)
        fox_channels = register_channels(w, vehicle)
        w.add_metadata("swingfree", {k: json.dumps(v, default=str) for k, v in meta.items()})
        w.add_metadata("metrics", metrics)
        w.add_message(ch_flight, log_time=stamps[0], data=_json(meta), publish_time=stamps[0], sequence=0)

        # Gains: at the start and whenever a value changes.
        gain_cols = [c for c in GAIN_COLUMNS if c in frame]
        gains = frame[gain_cols].to_numpy(dtype=np.float64) if gain_cols else np.zeros((len(frame), 0))
        changes = [0] if len(frame) else []
        if gain_cols and len(frame) > 1:
            diff = np.any(gains[1:] != gains[:-1], axis=1)
            changes += (np.flatnonzero(diff) + 1).tolist()
        for seq, i in enumerate(changes):
            msg = {
                "t": float(t[i]),
                "gains": {c.removeprefix("gain_"): float(gains[i, k]) for k, c in enumerate(gain_cols)},
            }
            w.add_message(ch_gains, log_time=stamps[i], data=_json(msg), publish_time=stamps[i], sequence=seq)

        events = sorted_events(meta)
        events_ns = [base_ns + round(float(e["t"]) * 1e9) for e in events]
        fox = foxglove_messages(log, vehicle, base_ns)
        fox_next = next(fox, None)
        fox_seq = dict.fromkeys(fox_channels, 0)

        def write_foxglove(until_ns: float) -> None:
            """The Foxglove messages up to ``until_ns``, interleaved with the ticks in log time."""
            nonlocal fox_next
            while fox_next is not None and fox_next[0] <= until_ns:
                f_ns, topic, data = fox_next
                ch, seq = fox_channels[topic], fox_seq[topic]
                w.add_message(ch, log_time=f_ns, data=data, publish_time=f_ns, sequence=seq)
                fox_seq[topic] = seq + 1
                fox_next = next(fox, None)

        k_event = 0
        for i in range(len(frame)):
            ns = stamps[i]
            while k_event < len(events) and events_ns[k_event] <= ns:
                e = events[k_event]
                w.add_message(
                    ch_event,
                    log_time=events_ns[k_event],
                    data=_json(e),
                    publish_time=events_ns[k_event],
                    sequence=k_event,
                )
                k_event += 1
            msg = {name: col[i] for name, col in zip(tick_names, columns, strict=True)}
            msg["mode"] = modes[i]
            w.add_message(ch_tick, log_time=ns, data=_TICK_JSON(msg), publish_time=ns, sequence=i)
            write_foxglove(ns)
        for j in range(k_event, len(events)):
            e = events[j]
            w.add_message(
                ch_event, log_time=events_ns[j], data=_json(e), publish_time=events_ns[j], sequence=j
            )
        write_foxglove(math.inf)
        w.finish()
    tmp.replace(out)
    return out


def export(log: FlightLog, fmt: str, out: Path, vehicle: str | None = None) -> Path:
    """Export ``log`` as ``fmt`` (``csv`` or ``mcap``; the MCAP's topics of ``vehicle``) into ``out``."""
    if fmt == "csv":
        return export_csv(log, out)
    if fmt == "mcap":
        return export_mcap(log, out, vehicle)
    raise ValueError(f"unknown export format {fmt!r} (known: {', '.join(FORMATS)})")
