"""Live-mode supervision settings: the ``[live]`` table of the config file, for every flight the station flies.

The failsafe thresholds (``core.safety``), the command limits (``core.command``), the estimator and the gate
(``core.estimation``), the closed-loop hold and land of ``core.loop``; read once per flight, frozen.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.errors import ConfigError
from core.engine import Supervision
from core.estimation import EstimatorConfig, GateConfig
from core.gain_guard import GuardConfig, check_leg_gains
from core.loop import LoopConfig
from core.mission import validate_mission
from core.params import ParameterError
from core.safety import SafetyConfig
from core.scenario_record import dataclass_from_record
from core.scenarios import Scenario, apply_overrides

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class LiveSettings:
    """Live-mode settings: the ``[live]`` table of the config file (keys as the field names of these settings
    and of their ``supervision``, except the degree-valued ``swing_limit_deg``, ``max_tilt_deg``, ``yaw_deg``,
    ``lift_swing_deg`` and the ``state_rate_hz``).

    ``watchdog_s``: longest time between two commands (s); ``state_period_s``: shortest time between two
    ``state`` messages (s); ``realtime_priority``: 1-99 runs ``fly`` under the Linux real-time scheduler
    (``SCHED_FIFO``) at that priority, so a busy machine cannot delay a command by tens of ms (0, the default:
    the normal scheduler). ``on_end``: what a live flight does at its end (``land``: the station's own
    set-down and landing, then ``ground``; ``hold``: go on holding the last target; ``none``: stop
    commanding). ``floor_known``: ``[live] ground_z`` was given. ``gain_guard``, ``gain_watch_s`` (s),
    ``gain_step_m`` (m), ``gain_belief``: how a gain change is predicted and watched (``core.gain_guard``).
    ``supervision`` (``core.engine.Supervision``): how the station supervises every flight, as the compiled
    engine flies it too: the failsafes, the estimator and the gate, the command limits, ``wait_for_mocap_s``
    (s, how long ``fly`` waits for the first sample), the closed-loop land's ``ground_z`` (m, world z up; the
    paper's cases fly at z = -1.6 to -1.7 m: set it to your floor) and ``land_speed`` (m/s, the fastest
    descent, and a mission's set-down and landing), a mission's ``climb_mps`` (m/s) and ``lift_swing_rad``
    (rad, the swing a lift waits for before it carries the payload).
    """

    watchdog_s: float = 0.04
    state_period_s: float = 0.02
    realtime_priority: int = 0
    on_end: str = "land"
    floor_known: bool = False
    gain_guard: bool = True
    gain_watch_s: float = 4.0
    gain_step_m: float = 1.0
    gain_belief: tuple[tuple[str, object], ...] = ()
    supervision: Supervision = field(default_factory=Supervision)

    @staticmethod
    def from_table(table: Mapping[str, Any]) -> LiveSettings:
        """Settings from a ``[live]`` config table; ``ConfigError`` (one line) on an unknown key or bad value."""
        if not isinstance(table, Mapping):
            raise ConfigError("[live] in the config file must be a table")
        top: dict[str, Any] = {}  # the top-level keys: the station's own and the supervision's
        safety: dict[str, Any] = {}
        est: dict[str, Any] = {}
        gate: dict[str, Any] = {}
        for key, value in table.items():
            if key in _POSITIVE_TOP:
                top[key] = _positive(key, value)
            elif key == "hover_thrust":
                v = _positive(key, value)
                if v >= 1.0:
                    raise ConfigError("[live] hover_thrust must lie in (0, 1)")
                top[key] = v
            elif key == "land_fraction":
                v = _positive(key, value)
                if v >= 1.0:
                    raise ConfigError(
                        "[live] land_fraction must lie in (0, 1): the land thrust is below hover"
                    )
                top[key] = v
            elif key == "max_tilt_deg":
                v = _positive(key, value)
                if v >= 80.0:
                    raise ConfigError("[live] max_tilt_deg must be below 80")
                top["max_tilt_rad"] = math.radians(v)
            elif key == "realtime_priority":
                if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 99:
                    raise ConfigError("[live] realtime_priority must be an integer in [0, 99]")
                top[key] = value
            elif key == "ground_z":
                top[key] = _finite(key, value)
                top["floor_known"] = True
            elif key in ("land_speed", "climb_mps"):  # m/s
                v = _positive(key, value)
                if v > 2.0:
                    raise ConfigError(f"[live] {key} must be at most 2 m/s")
                top[key] = v
            elif key == "lift_swing_deg":
                v = _positive(key, value)
                if v >= 30.0:
                    raise ConfigError("[live] lift_swing_deg must be below 30")
                top["lift_swing_rad"] = math.radians(v)
            elif key == "on_end":
                if value not in ("land", "hold", "none"):
                    raise ConfigError("[live] on_end must be 'land', 'hold' or 'none'")
                top[key] = value
            elif key == "gain_guard":
                if not isinstance(value, bool):
                    raise ConfigError("[live] gain_guard must be true or false")
                top[key] = value
            elif key == "gain_watch_s":
                v = _finite(key, value)
                if not 0.0 <= v <= 60.0:
                    raise ConfigError("[live] gain_watch_s must lie in [0, 60] s")
                top[key] = v
            elif key == "gain_step_m":
                v = _positive(key, value)
                if v > 5.0:
                    raise ConfigError("[live] gain_step_m must be at most 5 m")
                top[key] = v
            elif key == "gain_belief":
                top[key] = belief_overrides(value)
            elif key == "yaw_deg":
                top["yaw"] = math.radians(_finite(key, value))
            elif key == "state_rate_hz":
                top["state_period_s"] = 1.0 / _positive(key, value)
            elif key in _SAFETY_SECONDS:
                safety[key] = _positive(key, value)
            elif key == "swing_limit_deg":
                v = _positive(key, value)
                if v >= 89.0:
                    raise ConfigError("[live] swing_limit_deg must be below 89")
                safety["swing_limit_rad"] = math.radians(v)
                safety["swing_clear_rad"] = math.radians(max(v - 5.0, 0.5 * v))
            elif key in ("geofence_min", "geofence_max"):
                safety[key] = _vec3(key, value)
            elif key == "resume":
                if value not in ("auto", "confirm"):
                    raise ConfigError("[live] resume must be 'auto' or 'confirm'")
                safety[key] = value
            elif key in ("mocap_noise_m", "pos_accel_psd", "swing_accel_psd"):
                est["pos_noise_m" if key == "mocap_noise_m" else key] = _positive(key, value)
            elif key == "max_jump_m":
                gate[key] = _positive(key, value)
            else:
                raise ConfigError(f"unknown key {key!r} in [live] (known: {', '.join(_LIVE_KEYS)})")
        s = SafetyConfig(**safety)
        if s.stale_land_s <= s.stale_hold_s:
            raise ConfigError("[live] stale_land_s must exceed stale_hold_s")
        if any(lo >= hi for lo, hi in zip(s.geofence_min, s.geofence_max, strict=True)):
            raise ConfigError("[live] geofence_min must lie below geofence_max on every axis")
        sup = {key: top.pop(key) for key in _SUPERVISION_KEYS & top.keys()}
        supervision = Supervision(safety=s, estimator=EstimatorConfig(**est), gate=GateConfig(**gate), **sup)
        return LiveSettings(supervision=supervision, **top)

    def loop_config(self, sc: Scenario) -> LoopConfig:
        """The supervision of ``core.loop`` for scenario ``sc`` (its plant is what the controller knows)."""
        return self.supervision.loop_config(sc)

    def guard_config(self) -> GuardConfig:
        """How the gain guard predicts a change under these settings (``core.gain_guard``)."""
        return GuardConfig(step_m=self.gain_step_m, watch_s=self.gain_watch_s, supervision=self.supervision)

    def describe(self) -> dict[str, Any]:
        """A JSON-friendly description for the flight metadata (``live.settings``): one flat object, the
        supervision's fields beside the station's own (``from_described`` reads it back)."""
        own = dataclasses.asdict(self)
        supervision = own.pop("supervision")
        return _plain(own | supervision)

    @staticmethod
    def from_described(record: Mapping[str, Any], where: str = "live.settings") -> LiveSettings:
        """The settings ``describe`` wrote (fields it lacks keep their defaults); ``ScenarioRecordError``,
        ``TypeError`` or ``ValueError`` when a value does not fit."""
        own = dataclass_from_record(LiveSettings, dict(record), where)
        return dataclasses.replace(own, supervision=dataclass_from_record(Supervision, dict(record), where))


#: The ``[live]`` settings that are the supervision's (the rest are the station's own).
_SUPERVISION_KEYS = frozenset(f.name for f in dataclasses.fields(Supervision))
_POSITIVE_TOP = ("watchdog_s", "state_period_s", "wait_for_mocap_s")
_SAFETY_SECONDS = (
    "stale_hold_s",
    "stale_land_s",
    "payload_stale_s",
    "violation_land_s",
    "resume_after_s",
    "link_land_s",
)
_LIVE_KEYS = (
    *_POSITIVE_TOP,
    "state_rate_hz",
    "realtime_priority",
    "hover_thrust",
    "max_tilt_deg",
    "land_fraction",
    "yaw_deg",
    "ground_z",
    "land_speed",
    "climb_mps",
    "lift_swing_deg",
    "on_end",
    "gain_guard",
    "gain_watch_s",
    "gain_step_m",
    "gain_belief",
    *_SAFETY_SECONDS,
    "swing_limit_deg",
    "geofence_min",
    "geofence_max",
    "resume",
    "mocap_noise_m",
    "pos_accel_psd",
    "swing_accel_psd",
    "max_jump_m",
)


def _finite(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"[live] {key} must be a finite number, got {value!r}")
    return float(value)


def _positive(key: str, value: object) -> float:
    v = _finite(key, value)
    if v <= 0.0:
        raise ConfigError(f"[live] {key} must be positive, got {v:g}")
    return v


def _vec3(key: str, value: object) -> Vec3:
    if not isinstance(value, list) or len(value) != 3:
        raise ConfigError(f"[live] {key} must be a list of 3 numbers (m)")
    x, y, z = (_finite(key, v) for v in value)
    return (x, y, z)


def _plain(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def live_table(config: Mapping[str, Any]) -> dict[str, object]:
    """The ``[live]`` table of a loaded config file, checked (``ConfigError``, one line, if it is bad): what
    a sweep or a tune records and hands to its flights with mocap faults."""
    table = dict(config.get("live", {}) or {})
    LiveSettings.from_table(table)
    return table


def belief_overrides(value: object) -> tuple[tuple[str, object], ...]:
    """The ``[plant]`` and ``[scenario]`` tables of the TOML file ``value`` names, as dotted overrides;
    ``ConfigError`` (one line) when it cannot be read or holds neither."""
    if not isinstance(value, str) or not value:
        raise ConfigError("[live] gain_belief must name a file (swingfree identify's plant.toml)")
    try:
        doc = tomllib.loads(Path(value).read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"[live] gain_belief {value}: {exc}") from None
    out: list[tuple[str, object]] = []
    for section in ("plant", "scenario"):
        table = doc.get(section, {})
        if not isinstance(table, dict):
            raise ConfigError(f"[live] gain_belief {value}: [{section}] must be a table")
        out += [(f"{section}.{k}", v) for k, v in table.items()]
    if not out:
        raise ConfigError(f"[live] gain_belief {value}: no [plant] or [scenario] table")
    try:
        apply_overrides(
            Scenario(name="belief", q0=(0.0, 0.0, -1.0, 0.0, 0.0), target=(0.0, 0.0, -1.0)), dict(out)
        )
    except ParameterError as exc:
        raise ConfigError(f"[live] gain_belief {value}: {exc}") from None
    return tuple(out)


def live_settings_from_config(config: Mapping[str, Any]) -> LiveSettings:
    """The ``[live]`` table of a loaded config file as ``LiveSettings``."""
    return LiveSettings.from_table(config.get("live", {}))


def check_mission(sc: Scenario, settings: LiveSettings, guard: bool = False) -> None:
    """``core.mission.validate_mission`` for the mission of ``sc`` under these settings' geofence and floor
    (the scenario's ``ground_z``, or live, ``[live] ground_z``); ``ParameterError`` (one line) when it
    cannot be flown. ``guard`` (a flight about to fly, under ``[live] gain_guard``): each leg that changes
    gains is predicted by the gain guard too (``core.gain_guard.check_leg_gains``), and refused likewise."""
    if sc.mission is None:
        return
    m = sc.mission
    floor_needed = m.takeoff is not None or m.setdown is not None
    sup = settings.supervision
    ground_z = sc.ground_z if sc.ground_z is not None else (sup.ground_z if floor_needed else None)
    s = sup.safety
    validate_mission(
        sc.mission, sc.gains, sc.barrier, ground_z, sc.plant.l, (s.geofence_min, s.geofence_max), sc.q0[:3]
    )
    if guard and settings.gain_guard:
        belief = apply_overrides(sc, dict(settings.gain_belief)) if settings.gain_belief else sc
        check_leg_gains(belief, settings.guard_config())
