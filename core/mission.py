"""A flight in legs and phases: the mission file (TOML) as frozen values, its checks, and the built-in floor mission.

A mission is a list of legs, each a step response of the paper's law (``target`` in m, world frame, z up;
``hold_s`` s; optionally ``gains`` changed at the leg's start, and ``speed_mps``: the target moves there at
that speed in m/s instead of stepping), with an optional ``takeoff`` (the vehicle starts on the floor, lifts
the payload off it and settles at ``hover``, m) and an optional ``setdown`` (the payload is put down at
``point`` = x, y in m, the vehicle moves off it and lands). The phases themselves are ``core.phases``.

File form::

    [takeoff]              # optional: start on the floor
    hover = [-0.5, 1.5, -1.6]
    at_s = 1.0             # flight time (s) at which a headless flight takes off

    [[leg]]
    target = [0.5, -1.0, -1.7]
    hold_s = 20.0
    gains = { k_dgx = 1.2 }   # optional
    speed_mps = 0.3           # optional

    [setdown]              # optional: put the payload down at (x, y), then land
    point = [1.0, 1.5]

Every error is a one-line ``ParameterError`` naming the leg and the key.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass

from core.params import GAIN_NAMES, Gains, ParameterError, with_values

Vec3 = tuple[float, float, float]

CONTROLLER_NAMES = ("adaptive", "lqr")


@dataclass(frozen=True, slots=True)
class Leg:
    """One step response: the target (m, world), how long it is held (s), the gains changed at its start
    (name, value pairs in the units of ``core.params.Gains``), the law (None: the flight's), and the
    speed (m/s) at which the target moves from the previous one (None: a step)."""

    target: Vec3
    hold_s: float
    gains: tuple[tuple[str, float], ...] = ()
    controller: str | None = None
    speed_mps: float | None = None


@dataclass(frozen=True, slots=True)
class Takeoff:
    """From the floor: ``hover`` (m, world) is where the lift ends and the first leg starts; a headless
    flight takes off at flight time ``at_s`` (s); the dashboard's operator takes off with *Take off*."""

    hover: Vec3
    at_s: float = 1.0


@dataclass(frozen=True, slots=True)
class Setdown:
    """The payload is set down at ``point`` (x, y in m, world) on the floor, then the vehicle lands."""

    point: tuple[float, float]


@dataclass(frozen=True, slots=True)
class Mission:
    """Legs flown in order, with an optional take-off before them and set-down after them."""

    name: str
    legs: tuple[Leg, ...]
    takeoff: Takeoff | None = None
    setdown: Setdown | None = None

    @property
    def floor_to_floor(self) -> bool:
        return self.takeoff is not None


#: The built-in floor-to-floor mission (``--case floor``): take off from the floor with the payload lying
#: beside the vehicle, case 1's leg, a 1 m step back along x, set the payload down 1.5 m from where the
#: vehicle started, land beside it.
FLOOR_MISSION = Mission(
    name="floor",
    takeoff=Takeoff(hover=(-0.5, 1.5, -1.6), at_s=1.0),
    legs=(Leg(target=(0.5, -1.0, -1.7), hold_s=20.0), Leg(target=(-0.5, -1.0, -1.7), hold_s=15.0)),
    setdown=Setdown(point=(1.0, 1.5)),
)


def floor_start_mission(
    name: str, start: Vec3, target: Vec3, hold_s: float, stood: tuple[float, float]
) -> Mission:
    """The mission of a one-step flight (``start`` to ``target``, m, held ``hold_s`` s) whose vehicle is found
    on the floor where it ``stood`` (x, y in m): take off, lift the payload, settle at ``start``, hold the
    target, set the payload down where the vehicle stood, land beside it."""
    return Mission(
        name=f"{name} from the floor",
        legs=(Leg(target=target, hold_s=hold_s),),
        takeoff=Takeoff(hover=start, at_s=1.0),
        setdown=Setdown(point=stood),
    )


_TOP_KEYS = ("leg", "takeoff", "setdown", "name")
_LEG_KEYS = ("target", "hold_s", "gains", "controller", "speed_mps")


def _finite(where: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"{where} must be a finite number, got {value!r}")
    return float(value)


def _point(where: str, value: object, n: int) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) != n:
        raise ParameterError(f"{where} must be a list of {n} numbers (m), got {value!r}")
    return tuple(_finite(f"{where}[{i}]", v) for i, v in enumerate(value))


def _leg(i: int, table: object) -> Leg:
    where = f"leg {i + 1}"
    if not isinstance(table, Mapping):
        raise ParameterError(f"{where} must be a table ([[leg]])")
    unknown = [k for k in table if k not in _LEG_KEYS]
    if unknown:
        raise ParameterError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(_LEG_KEYS)})")
    if "target" not in table or "hold_s" not in table:
        raise ParameterError(f"{where} needs target = [x, y, z] (m) and hold_s (s)")
    target = _point(f"{where} target", table["target"], 3)
    hold = _finite(f"{where} hold_s", table["hold_s"])
    if hold <= 0.0:
        raise ParameterError(f"{where} hold_s must be positive, got {hold:g}")
    gains = table.get("gains", {})
    if not isinstance(gains, Mapping):
        raise ParameterError(f"{where} gains must be a table of gain = value")
    changes: list[tuple[str, float]] = []
    for name, value in gains.items():
        if name not in GAIN_NAMES:
            raise ParameterError(f"{where}: unknown gain {name!r}")
        changes.append((str(name), _finite(f"{where} gains.{name}", value)))
    controller = table.get("controller")
    if controller is not None and controller not in CONTROLLER_NAMES:
        raise ParameterError(f"{where} controller must be one of {', '.join(CONTROLLER_NAMES)}")
    speed = table.get("speed_mps")
    if speed is not None:
        speed = _finite(f"{where} speed_mps", speed)
        if not 0.0 < speed <= 2.0:
            raise ParameterError(f"{where} speed_mps must lie in (0, 2] m/s, got {speed:g}")
    return Leg(target, hold, tuple(changes), controller, speed)  # type: ignore[arg-type]


def mission_from_table(table: Mapping[str, object], name: str = "mission") -> Mission:
    """A ``Mission`` from a parsed TOML table; ``ParameterError`` (one line) on anything malformed."""
    unknown = [k for k in table if k not in _TOP_KEYS]
    if unknown:
        raise ParameterError(f"mission: unknown key {unknown[0]!r} (known: {', '.join(_TOP_KEYS)})")
    legs_raw = table.get("leg")
    if not isinstance(legs_raw, list) or not legs_raw:
        raise ParameterError("mission: needs at least one [[leg]] with target and hold_s")
    legs = tuple(_leg(i, t) for i, t in enumerate(legs_raw))
    takeoff = None
    if "takeoff" in table:
        t = table["takeoff"]
        if not isinstance(t, Mapping) or "hover" not in t:
            raise ParameterError("mission: [takeoff] needs hover = [x, y, z] (m)")
        bad = [k for k in t if k not in ("hover", "at_s")]
        if bad:
            raise ParameterError(f"mission: [takeoff] unknown key {bad[0]!r} (known: hover, at_s)")
        at = _finite("takeoff at_s", t.get("at_s", 1.0))
        if at < 0.0:
            raise ParameterError(f"takeoff at_s must not be negative, got {at:g}")
        takeoff = Takeoff(_point("takeoff hover", t["hover"], 3), at)  # type: ignore[arg-type]
    setdown = None
    if "setdown" in table:
        s = table["setdown"]
        if not isinstance(s, Mapping) or "point" not in s:
            raise ParameterError("mission: [setdown] needs point = [x, y] (m)")
        bad = [k for k in s if k != "point"]
        if bad:
            raise ParameterError(f"mission: [setdown] unknown key {bad[0]!r} (known: point)")
        setdown = Setdown(_point("setdown point", s["point"], 2))  # type: ignore[arg-type]
    label = table.get("name", name)
    return Mission(str(label), legs, takeoff, setdown)


def parse_mission(text: str, name: str = "mission") -> Mission:
    """A ``Mission`` from the text of a mission file."""
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"mission file is not valid TOML: {exc}") from None
    return mission_from_table(table, name)


def leg_gains(gains: Gains, leg: Leg) -> Gains:
    """``gains`` with the leg's changes applied (validated as a slider's)."""
    return with_values(gains, dict(leg.gains)) if leg.gains else gains


def validate_mission(
    mission: Mission,
    gains: Gains,
    barrier: str,
    ground_z: float | None,
    cable_length: float,
    geofence: tuple[Vec3, Vec3],
    start: Vec3,
) -> None:
    """Checks that make a mission unflyable: a leg (or the hover) below the floor with its payload, outside
    the geofence, a step beyond the law's barrier (eq 17: ``|e(0)| < eps`` at every leg's start), a take-off
    without a floor, a set-down without a take-off's floor. ``start`` (m) is where the first leg starts
    when there is no take-off."""
    lo, hi = geofence
    if mission.takeoff is not None and ground_z is None:
        raise ParameterError("mission: a [takeoff] needs a floor (scenario.ground_z)")
    if mission.setdown is not None and ground_z is None:
        raise ParameterError("mission: a [setdown] needs a floor (scenario.ground_z)")

    def check_point(where: str, p: Vec3) -> None:
        if any(not lo[i] <= p[i] <= hi[i] for i in range(3)):
            raise ParameterError(
                f"mission: {where} ({p[0]:g}, {p[1]:g}, {p[2]:g}) m lies outside the geofence"
            )
        if ground_z is not None and p[2] - cable_length < ground_z + 0.1:
            raise ParameterError(
                f"mission: {where} at z = {p[2]:g} m hangs the payload below the floor "
                f"(z >= {ground_z + cable_length + 0.1:g} m with l = {cable_length:g} m)"
            )

    previous = mission.takeoff.hover if mission.takeoff is not None else start
    if mission.takeoff is not None:
        check_point("takeoff hover", mission.takeoff.hover)
    g = gains
    for i, leg in enumerate(mission.legs):
        check_point(f"leg {i + 1} target", leg.target)
        g = leg_gains(g, leg)
        if barrier == "error" and leg.speed_mps is None:
            eps = (g.eps_x, g.eps_y, g.eps_z)
            for k, axis in enumerate("xyz"):
                step = abs(leg.target[k] - previous[k])
                if step >= eps[k]:
                    raise ParameterError(
                        f"mission: leg {i + 1} steps {step:g} m in {axis}, not inside eps_{axis} = {eps[k]:g} m "
                        f"(eq 17); give it speed_mps or a larger gains.eps_{axis}"
                    )
        previous = leg.target
    if mission.setdown is not None:
        sx, sy = mission.setdown.point
        if not (lo[0] <= sx <= hi[0] and lo[1] <= sy <= hi[1]):
            raise ParameterError(f"mission: setdown point ({sx:g}, {sy:g}) m lies outside the geofence")


def describe_mission(mission: Mission) -> dict[str, object]:
    """A JSON-friendly description (for the flight's metadata)."""
    return {
        "name": mission.name,
        "takeoff": None
        if mission.takeoff is None
        else {"hover": list(mission.takeoff.hover), "at_s": mission.takeoff.at_s},
        "legs": [
            {
                "target": list(leg.target),
                "hold_s": leg.hold_s,
                "gains": dict(leg.gains),
                "controller": leg.controller,
                "speed_mps": leg.speed_mps,
            }
            for leg in mission.legs
        ],
        "setdown": None if mission.setdown is None else {"point": list(mission.setdown.point)},
    }
