"""Recorded flights to ``core.identify`` segments, the fit, its table, its JSON and its ``plant.toml``."""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from app.errors import LogError
from app.recording.logfile import FlightLog
from core.identify import (
    AXIS_NAMES,
    AXIS_UNITS,
    FIT_NAMES,
    FlightSegment,
    Identification,
    IdentificationError,
    identify,
    uniform_segment,
)
from core.identify_lag import LagModel
from core.log_schema import FORCE_COLUMNS
from core.params import PlantParams, field_meta

#: Modes in which the commanded force is the force the vehicle flew (idle and kill: on the ground or falling).
FLOWN_MODES = ("track", "degraded", "hold", "land")
POSITION_COLUMNS = ("x", "y", "z", "gamma_x", "gamma_y")
#: Events after which the swing rates jump (the law's force does not explain them): the fit splits there.
JUMP_EVENTS = ("disturbance", "kick")
GAP_S = 0.05


#: Flight sources that flew a vehicle, not the simulator.
LIVE_SOURCES = ("zenoh", "mavlink")


def is_live(meta: Mapping[str, Any]) -> bool:
    """Whether a log's metadata (``source``) says a vehicle flew it, not the simulator."""
    return meta.get("source") in LIVE_SOURCES


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` index ranges where ``mask`` is true."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def log_segments(log: FlightLog) -> list[FlightSegment]:
    """The stretches of ``log`` the model should explain: flown modes, split at kicks and at gaps.

    A gap is a step longer than five times the median sample interval and than 50 ms (a mocap dropout).
    """
    frame = log.frame
    t = frame["t"].to_numpy(dtype=float)
    q = frame[list(POSITION_COLUMNS)].to_numpy(dtype=float)
    f = frame[list(FORCE_COLUMNS)].to_numpy(dtype=float)
    ok = frame["mode"].isin(FLOWN_MODES).to_numpy() & np.isfinite(q).all(axis=1) & np.isfinite(f).all(axis=1)
    ok &= np.isfinite(t)
    cuts = np.zeros(len(t), dtype=bool)  # a segment starts at a cut
    steps = np.diff(t)
    if steps.size:
        h = float(np.median(steps))
        cuts[1:] |= steps > max(5.0 * h, GAP_S)
    for event in log.metadata.get("events") or []:
        if isinstance(event, dict) and event.get("kind") in JUMP_EVENTS:
            i = int(np.searchsorted(t, float(event.get("t", math.nan)) - 1e-9))
            if 0 <= i < len(t):
                cuts[i] = True
    segments = []
    for a, b in _runs(ok):
        starts = [a, *(int(i) for i in np.flatnonzero(cuts[a + 1 : b]) + a + 1), b]
        for s, e in itertools.pairwise(starts):
            if e - s > 1:
                segments.append(uniform_segment(t[s:e], q[s:e], f[s:e]))
    return segments


def identify_logs(logs: Sequence[FlightLog], lag: LagModel | None = None) -> Identification:
    """Fit the plant to ``logs`` together; ``m_q``, ``g`` and the starting ``l`` from the first log's plant;
    with ``lag`` (the logs' attitude model, ``app.replay.identified_lag.lag_model``) the attitude lag too."""
    plants = [log.metadata.get("plant") or {} for log in logs]
    base = PlantParams()
    m_q = float(plants[0].get("m_q", base.m_q))
    g = float(plants[0].get("g", base.g))
    for log, plant in zip(logs, plants, strict=True):
        if float(plant.get("m_q", base.m_q)) != m_q or float(plant.get("g", base.g)) != g:
            raise LogError(f"{log.path}: m_q or g differs from the first log's; fit one vehicle at a time")
    segments = [s for log in logs for s in log_segments(log)]
    if not segments:
        raise LogError("no flown samples in the logs (every tick idle or killed)")
    try:
        nominal = {name: float(plants[0].get(name, getattr(base, name))) for name in FIT_NAMES}
        return identify(segments, m_q=m_q, g=g, nominal=nominal, lag=lag)
    except IdentificationError as exc:
        raise LogError(str(exc)) from None


def identification_json(ident: Identification) -> dict[str, Any]:
    """``{"m_p": {"value": V, "ci": [LO, HI], "identifiable": true}, ...}`` (null when not identifiable)."""
    return {
        e.name: {
            "value": e.value,
            "ci": list(e.ci) if e.ci is not None else None,
            "identifiable": e.identifiable,
        }
        for e in ident.estimates
    }


def identified_plant(ident: Identification) -> dict[str, float]:
    """The identifiable parameters as ``{name: value}``, each clipped into its admissible range."""
    out: dict[str, float] = {}
    for e in ident.estimates:
        if e.identifiable and e.value is not None:
            meta = field_meta(PlantParams, e.name)
            if meta["min_open"] and e.value <= meta["min"]:
                continue  # a mass of zero or less cannot be flown; the interval said it was identifiable
            out[e.name] = min(max(e.value, meta["min"]), meta["max"])
    return out


def plant_toml(ident: Identification, sources: Sequence[str]) -> str:
    """A ``[plant]`` table of the identifiable parameters, loadable with ``--config``."""
    lines = [f"# identified by swingfree identify from {', '.join(sources)}", "[plant]"]
    for name, value in identified_plant(ident).items():
        lines.append(f"{name} = {value!r}")
    skipped = [e.name for e in ident.estimates if not e.identifiable]
    if skipped:
        lines.append(f"# not identifiable from these flights: {', '.join(skipped)}")
    return "\n".join(lines) + "\n"


def identification_table(ident: Identification, attitude_note: str) -> str:
    """Parameters with their 95 % intervals, then the residual RMS per axis."""
    rows = [f"{'parameter':<10} {'value':>12}  {'95 % interval':<28} unit"]
    for e in ident.estimates:
        unit = field_meta(PlantParams, e.name)["unit"]
        if e.identifiable and e.value is not None and e.ci is not None:
            rows.append(
                f"{e.name:<10} {e.value:>12.5g}  [{e.ci[0]:.5g}, {e.ci[1]:.5g}]".ljust(53) + f" {unit}"
            )
        else:
            rows.append(f"{e.name:<10} {'not identifiable':>12}  ({e.reason})")
    rows.append(attitude_note)
    rows.append("")
    rows.append(
        f"residual RMS per axis ({ident.samples} samples at {ident.sample_rate:.0f} Hz, "
        f"Savitzky-Golay window {ident.window} samples):"
    )
    for axis, unit in zip(AXIS_NAMES, AXIS_UNITS, strict=True):
        rows.append(f"  {axis:<8} {ident.residual_rms[axis]:.4g} {unit}")
    return "\n".join(rows)


__all__ = [
    "FIT_NAMES",
    "identification_json",
    "identification_table",
    "identified_plant",
    "identify_logs",
    "log_segments",
    "plant_toml",
]
