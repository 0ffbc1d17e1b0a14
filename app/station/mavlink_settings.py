"""The ``[mavlink]`` settings of the MAVLink vehicle port, and the ``[live]`` settings a flight through it
uses.

Settings: the ``[mavlink]`` table of the config file, overridden by ``--set mavlink.KEY=VALUE``
(``MavlinkSettings``); the thrust normalisation is ``[live] hover_thrust`` (PX4 ``MPC_THR_HOVER``,
ArduPilot ``MOT_THST_HOVER``), the tilt limit ``[live] max_tilt_deg`` (35 deg unless set there).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from app.errors import ConfigError
from app.station.settings import LiveSettings, live_settings_from_config

#: ``station``: the station's own landing (a mission's set-down and landing), then disarm; the others are
#: asked of the autopilot when the flight ends.
ON_END = ("station", "land", "hold", "disarm", "none")


@dataclass(frozen=True, slots=True)
class MavlinkSettings:
    """The ``[mavlink]`` table (and ``--set mavlink.KEY=VALUE``).

    ``autopilot``: ``auto`` (from the heartbeat), ``px4`` or ``ardupilot``; ``signing_key``: key file, signing
    on when given; ``arm``: the ground station switches to OFFBOARD/GUIDED_NOGPS and arms by itself (else it
    waits for the pilot to); ``on_end``: how the flight ends (``station``, the default: the station lands
    the vehicle itself, a mission with its set-down and landing, then disarms it; or what to ask of the
    autopilot: ``land``, ``hold``, ``disarm``, ``none``); ``wait_s``: how long to wait for the heartbeat and for armed+offboard;
    ``thrust_model``: ``linear`` or ``quadratic`` normalisation around the hover thrust;
    ``command_rate_hz`` / ``min_rate_hz``: the most and the fewest ``SET_ATTITUDE_TARGET`` per s;
    ``mocap_rate_hz``: the most mocap messages forwarded per s; ``forward_mocap``: forward zenoh mocap.
    """

    autopilot: str = "auto"
    signing_key: str | None = None
    source_system: int = 255
    target_system: int | None = None
    arm: bool = False
    on_end: str = "station"
    wait_s: float = 30.0
    thrust_model: str = "linear"
    command_rate_hz: float = 100.0
    min_rate_hz: float = 50.0
    mocap_rate_hz: float = 50.0
    forward_mocap: bool = True

    @staticmethod
    def from_table(table: Mapping[str, Any]) -> MavlinkSettings:
        """Settings from ``{key: value}`` (TOML values or ``--set`` strings); ``ConfigError`` on bad input."""
        if not isinstance(table, Mapping):
            raise ConfigError("[mavlink] in the config file must be a table")
        kinds = {f.name: f.type for f in dataclasses.fields(MavlinkSettings)}
        out: dict[str, Any] = {}
        for key, raw in table.items():
            if key not in kinds:
                raise ConfigError(f"unknown key {key!r} in [mavlink] (known: {', '.join(kinds)})")
            out[key] = _convert(key, raw)
        s = MavlinkSettings(**out)
        if s.autopilot not in ("auto", "px4", "ardupilot"):
            raise ConfigError("[mavlink] autopilot must be auto, px4 or ardupilot")
        if s.on_end not in ON_END:
            raise ConfigError(f"[mavlink] on_end must be one of {', '.join(ON_END)}")
        if s.thrust_model not in ("linear", "quadratic"):
            raise ConfigError("[mavlink] thrust_model must be linear or quadratic")
        if s.min_rate_hz < 2.0 or s.command_rate_hz < s.min_rate_hz:
            raise ConfigError("[mavlink] needs 2 <= min_rate_hz <= command_rate_hz")
        if not 0 < s.source_system < 256 or (s.target_system is not None and not 0 < s.target_system < 256):
            raise ConfigError("[mavlink] system ids lie in 1-255")
        return s

    def describe(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


_BOOL = {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}
_INT_KEYS = ("source_system", "target_system")
_FLOAT_KEYS = ("wait_s", "command_rate_hz", "min_rate_hz", "mocap_rate_hz")
_BOOL_KEYS = ("arm", "forward_mocap")


def _convert(key: str, raw: object) -> Any:
    if key in _BOOL_KEYS:
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, str) and raw.lower() in _BOOL:
            return _BOOL[raw.lower()]
        raise ConfigError(f"[mavlink] {key} must be true or false, got {raw!r}")
    if key in _INT_KEYS or key in _FLOAT_KEYS:
        try:
            v = float(raw) if isinstance(raw, str | int | float) and not isinstance(raw, bool) else math.nan
        except ValueError:
            v = math.nan
        if not math.isfinite(v) or v <= 0:
            raise ConfigError(f"[mavlink] {key} must be a positive number, got {raw!r}")
        if key in _INT_KEYS:
            if v != int(v):
                raise ConfigError(f"[mavlink] {key} must be an integer, got {raw!r}")
            return int(v)
        return v
    if not isinstance(raw, str):
        raise ConfigError(f"[mavlink] {key} must be a string, got {raw!r}")
    return raw


def split_mavlink_assignments(assignments: list[str]) -> tuple[list[str], dict[str, str]]:
    """``--set`` items without the ``mavlink.*`` ones, and those as ``{key: value}``."""
    rest: list[str] = []
    mav: dict[str, str] = {}
    for text in assignments:
        key, sep, value = text.partition("=")
        if key.strip().startswith("mavlink.") and sep:
            mav[key.strip()[len("mavlink.") :]] = value.strip()
        else:
            rest.append(text)
    return rest, mav


def settings_from(config: Mapping[str, Any], overrides: Mapping[str, str]) -> MavlinkSettings:
    """``[mavlink]`` of ``config`` with the ``--set mavlink.*`` overrides applied."""
    table = config.get("mavlink", {})
    if not isinstance(table, Mapping):
        raise ConfigError("[mavlink] in the config file must be a table")
    return MavlinkSettings.from_table({**table, **overrides})


def live_settings_for_mavlink(config: Mapping[str, Any], settings: MavlinkSettings) -> LiveSettings:
    """``[live]`` settings with the watchdog fast enough for ``min_rate_hz``, a 35 deg default tilt, and
    ``[live] on_end`` from ``mavlink.on_end`` (``station``: the station lands; else the autopilot does)."""
    live = live_settings_from_config(config)
    table = config.get("live", {})
    changes: dict[str, Any] = {"watchdog_s": min(live.watchdog_s, 1.0 / settings.min_rate_hz)}
    if "max_tilt_deg" not in table:
        changes["supervision"] = dataclasses.replace(live.supervision, max_tilt_rad=math.radians(35.0))
    if "on_end" not in table:  # the autopilot ends the flight unless the station lands it itself
        changes["on_end"] = "land" if settings.on_end == "station" else "none"
    return dataclasses.replace(live, **changes)
