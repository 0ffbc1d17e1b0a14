"""The paper's four experimental cases as data (docs/paper-notes.md section 4), and ``--set`` overrides on them."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from core.faults import Faults, Window, parse_amount, parse_window
from core.mission import FLOOR_MISSION
from core.model import Vec5
from core.params import GAIN_NAMES, PLANT_NAMES, Gains, ParameterError, PlantParams, with_values
from core.wind import Gust, parse_gusts, parse_mean, parse_turbulence

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Disturbance:
    """A step in the payload swing rates at ``t`` s: ``+dgamma_x, +dgamma_y`` in rad/s."""

    t: float
    dgamma_x: float
    dgamma_y: float


@dataclass(frozen=True, slots=True)
class Scenario:
    """One flight: start state, target, plant, gains, duration and optional disturbance.

    Positions in m (world frame, z up), angles in rad, times in s. ``t0`` is where the metrics start.
    """

    name: str
    q0: Vec5
    target: Vec3
    dq0: Vec5 = (0.0, 0.0, 0.0, 0.0, 0.0)
    duration: float = 30.0
    plant: PlantParams = PlantParams()
    gains: Gains = Gains()
    disturbance: Disturbance | None = None
    t0: float = 0.0
    barrier: str = "error"
    barrier_in_z: bool = True
    control_rate: float = 1000.0
    physics_rate: float = 1000.0
    plant_model: str = "point"
    attitude_tau: float = 0.05
    limits: str = "vehicle"
    max_tilt_deg: float = 35.0
    faults: Faults = Faults()
    # The richer plant (core.cable, core.wind): mean wind (m/s, world), Dryden turbulence (a level or sigma
    # in m/s), gusts, the wind's seed, the cable model and a window (T:D, s) in which the thrust is cut.
    wind: Vec3 = (0.0, 0.0, 0.0)
    turbulence: str | float = "none"
    gusts: tuple[Gust, ...] = ()
    seed: int = 0
    cable: str = "rigid"
    thrust_cut: Window | None = None
    # The floor (m, world z; None: no floor, the paper's cases) and where the payload lies on it at the start
    # ("x,y" in m, world; None: 0.7 l beside the quadrotor along +x when the hanging payload would be below
    # it; core.cable.floor_start). A floor flies the hybrid cable (core.cable.cable_model).
    ground_z: float | None = None
    payload_start: tuple[float, float] | None = None
    # A flight in legs and phases (core.mission.Mission); None: one step from q0 to target, as the paper flies.
    mission: Any = None
    notes: str = field(default="", compare=False)

    def initial_error(self) -> Vec3:
        """``e(0) = position(0) - target`` in m."""
        return (self.q0[0] - self.target[0], self.q0[1] - self.target[1], self.q0[2] - self.target[2])


#: ``point``: the paper's model with the force applied at once; ``attitude``: the force realised as
#: ``T b3`` through a first-order attitude lag ``attitude_tau`` s (``core.plant_attitude``).
PLANT_MODELS: tuple[str, ...] = ("point", "attitude")
#: ``paper``: the unlimited force of the paper's model; ``vehicle``: the force through the live command
#: path's limits (tilt at most ``max_tilt_deg``, set from ``[live] max_tilt_deg``; thrust at most the
#: maximum thrust of a vehicle hovering at half throttle, ``2 (m_q + m_p) g``).
LIMITS: tuple[str, ...] = ("paper", "vehicle")

START: Vec3 = (-0.5, 1.5, -1.6)
TARGET: Vec3 = (0.5, -1.0, -1.7)

CASES: dict[int, Scenario] = {
    1: Scenario(name="case1", q0=(*START, 0.0, 0.0), target=TARGET, notes="comparison with LQR (Table 1)"),
    2: Scenario(
        name="case2",
        q0=(*START, 0.0, 0.0),
        target=TARGET,
        plant=PlantParams(m_p=0.1789),
        notes="heavier payload, 0.1789 kg (Table 2)",
    ),
    3: Scenario(
        name="case3",
        q0=(*START, math.radians(22.1), math.radians(13.5)),
        target=TARGET,
        notes="initial swing 22.1, 13.5 deg (Table 3)",
    ),
    4: Scenario(
        name="case4",
        q0=(*START, 0.0, 0.0),
        target=TARGET,
        duration=40.0,
        disturbance=Disturbance(t=19.5, dgamma_x=1.723, dgamma_y=1.730),
        t0=19.5,
        notes="payload-rate jump at 19.5 s (Table 4)",
    ),
}

#: A vertical climb of 1 m whose thrust is cut for 0.3 s at 0.3 s, climbing at about 1 m/s: the quadrotor's
#: drag slows it more than the payload's slows the payload, the cable goes slack and snaps taut when the thrust
#: returns. On the paper's force model (no vehicle limits), so that ``fly`` computes it in the engine.
NAMED_CASES: dict[str, Scenario] = {
    "slack": Scenario(
        name="slack",
        q0=(TARGET[0], TARGET[1], TARGET[2] - 1.0, 0.0, 0.0),
        target=TARGET,
        duration=10.0,
        gains=Gains(eps_z=1.5),
        limits="paper",
        cable="hybrid",
        thrust_cut=(0.3, 0.3),
        notes="thrust cut for 0.3 s in a climb: the cable goes slack and snaps back",
    )
}
#: Floor to floor (``core.mission.FLOOR_MISSION``): the quadrotor on the floor 3.2 m below the origin under
#: case 1's start, the payload lying beside it; take off, case 1's leg, a 1 m step back along x, set down 1.5 m
#: from the start, land beside it. Flown until the mission ends (at most ``duration`` s).
NAMED_CASES["floor"] = Scenario(
    name="floor",
    q0=(START[0], START[1], -3.2, 0.0, 0.0),
    target=TARGET,
    duration=180.0,
    cable="hybrid",
    ground_z=-3.2,
    mission=FLOOR_MISSION,
    notes="floor to floor: take off with the payload on the floor, two legs, set down, land",
)
CABLE_MODELS: tuple[str, ...] = ("rigid", "hybrid")
#: Keys of the richer plant; ``wind_x/_y/_z`` set one component of ``wind`` (for sweeps).
RICHER_KEYS = ("wind", "wind_x", "wind_y", "wind_z", "turbulence", "seed", "gust", "cable", "thrust_cut")
#: Keys of the floor: its height (m, world z) and the payload's resting place ("x,y", m).
FLOOR_KEYS = ("ground_z", "payload_start")

#: Faults on the simulated plant's mocap (``core.faults``): windows ``T:D`` in s, noise in m, latency in s.
FAULT_KEYS = ("mocap_loss", "payload_loss", "mocap_noise", "mocap_latency")

SCENARIO_KEYS = (
    "duration",
    "t0",
    "control_rate",
    "physics_rate",
    "plant_model",
    "attitude_tau",
    "limits",
    "barrier",
    "barrier_in_z",
    "x0",
    "y0",
    "z0",
    "gamma_x0",
    "gamma_y0",
    "x_d",
    "y_d",
    "z_d",
    *FAULT_KEYS,
    *RICHER_KEYS,
    *FLOOR_KEYS,
)


def case(number: int | str) -> Scenario:
    """Case ``number`` (1-4, as a number or its digits) or a named case (``slack``); ``ParameterError`` else."""
    key = int(number) if isinstance(number, str) and number.strip().isdigit() else number
    if isinstance(key, int) and key in CASES:
        return CASES[key]
    if isinstance(key, str) and key.strip() in NAMED_CASES:
        return NAMED_CASES[key.strip()]
    raise ParameterError(f"unknown case {number} (known: 1, 2, 3, 4, {', '.join(NAMED_CASES)})")


def parse_assignment(text: str) -> tuple[str, str]:
    """Split ``KEY=VALUE`` from the command line."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ParameterError(f"--set expects KEY=VALUE, got {text!r}")
    return key.strip(), value.strip()


def _number(key: str, value: object) -> float:
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            raise ParameterError(f"{key} must be a number, got {value!r}") from None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{key} must be a number, got {value!r}")
    return float(value)


def apply_overrides(sc: Scenario, overrides: dict[str, object]) -> Scenario:
    """``sc`` with dotted overrides (``gains.k_px``, ``plant.m_p``, ``scenario.duration``, ...) applied.

    Angles in ``scenario.gamma_x0`` / ``gamma_y0`` are in degrees (as typed by people); everything else SI.
    Values may be strings (from ``--set``) or numbers (from a config file).
    """
    gains: dict[str, object] = {}
    plant: dict[str, object] = {}
    top: dict[str, object] = {}
    for key, raw in overrides.items():
        section, _, name = key.partition(".")
        if not name:
            section, name = (
                ("gains", key) if key in GAIN_NAMES else ("plant", key) if key in PLANT_NAMES else ("", key)
            )
        if section == "gains":
            if name not in GAIN_NAMES:
                raise ParameterError(f"unknown gain {name!r} in --set {key}")
            gains[name] = _number(key, raw)
        elif section == "plant":
            if name not in PLANT_NAMES:
                raise ParameterError(f"unknown plant parameter {name!r} in --set {key}")
            plant[name] = _number(key, raw)
        elif section == "scenario" and name in SCENARIO_KEYS:
            top[name] = raw
        else:
            raise ParameterError(
                f"unknown key {key!r} for --set (use gains.NAME, plant.NAME or scenario.NAME)"
            )
    sc = dataclasses.replace(sc, gains=with_values(sc.gains, gains), plant=with_values(sc.plant, plant))
    q0, target = list(sc.q0), list(sc.target)
    changes: dict[str, object] = {}
    faults = _faults(sc.faults, {k: v for k, v in top.items() if k in FAULT_KEYS})
    if faults != sc.faults:
        changes["faults"] = faults
    changes.update(_richer(sc, {k: v for k, v in top.items() if k in RICHER_KEYS}))
    changes.update(_floor({k: v for k, v in top.items() if k in FLOOR_KEYS}))
    for name, raw in top.items():
        if name in FAULT_KEYS or name in RICHER_KEYS or name in FLOOR_KEYS:
            continue
        if name == "barrier":
            if raw not in ("error", "literal"):
                raise ParameterError(f"scenario.barrier must be 'error' or 'literal', got {raw!r}")
            changes["barrier"] = raw
        elif name == "barrier_in_z":
            text = str(raw).lower()
            if text not in ("true", "false", "1", "0"):
                raise ParameterError(f"scenario.barrier_in_z must be true or false, got {raw!r}")
            changes["barrier_in_z"] = text in ("true", "1")
        elif name == "limits":
            if raw not in LIMITS:
                raise ParameterError(f"scenario.limits must be one of {', '.join(LIMITS)}, got {raw!r}")
            changes["limits"] = raw
        elif name == "plant_model":
            if raw not in PLANT_MODELS:
                raise ParameterError(
                    f"scenario.plant_model must be one of {', '.join(PLANT_MODELS)}, got {raw!r}"
                )
            changes["plant_model"] = raw
        else:
            v = _number(f"scenario.{name}", raw)
            if not math.isfinite(v):
                raise ParameterError(f"scenario.{name} must be finite, got {raw!r}")
            if name in ("x0", "y0", "z0"):
                q0["xyz".index(name[0])] = v
            elif name in ("gamma_x0", "gamma_y0"):
                q0[3 if name == "gamma_x0" else 4] = math.radians(v)
            elif name in ("x_d", "y_d", "z_d"):
                target["xyz".index(name[0])] = v
            elif name == "attitude_tau" and not 0.0 <= v <= 5.0:
                raise ParameterError(f"scenario.attitude_tau must lie in [0, 5] s, got {v:g}")
            elif name in ("duration", "control_rate", "physics_rate"):
                if v <= 0:
                    raise ParameterError(f"scenario.{name} must be positive, got {v:g}")
                changes[name] = v
            else:
                changes[name] = v
    return dataclasses.replace(sc, q0=tuple(q0), target=tuple(target), **changes)  # type: ignore[arg-type]


def _richer(sc: Scenario, raw: dict[str, object]) -> dict[str, object]:
    """The changes the richer plant's keys ask for (``wind`` first, then its components)."""
    changes: dict[str, object] = {}
    wind = list(parse_mean(str(raw["wind"]))) if "wind" in raw else list(sc.wind)
    for i, axis in enumerate("xyz"):
        if f"wind_{axis}" in raw:
            wind[i] = parse_mean(",".join(str(raw[f"wind_{axis}"]) if j == i else "0" for j in range(3)))[i]
    if tuple(wind) != sc.wind:
        changes["wind"] = tuple(wind)
    if "turbulence" in raw:
        changes["turbulence"] = parse_turbulence(raw["turbulence"])  # type: ignore[arg-type]
    if "gust" in raw:
        changes["gusts"] = parse_gusts(str(raw["gust"]))
    if "seed" in raw:
        seed = _number("scenario.seed", raw["seed"])
        if not (math.isfinite(seed) and seed == int(seed) and 0 <= seed < 2**32):
            raise ParameterError(f"scenario.seed must be an integer in [0, 2^32), got {raw['seed']!r}")
        changes["seed"] = int(seed)
    if "cable" in raw:
        if raw["cable"] not in CABLE_MODELS:
            raise ParameterError(
                f"scenario.cable must be one of {', '.join(CABLE_MODELS)}, got {raw['cable']!r}"
            )
        changes["cable"] = raw["cable"]
    if "thrust_cut" in raw:
        changes["thrust_cut"] = parse_window("scenario.thrust_cut", raw["thrust_cut"])
    return changes


def _floor(raw: dict[str, object]) -> dict[str, object]:
    """The changes the floor's keys ask for: ``ground_z`` (m) and ``payload_start`` (``"x,y"`` m; ``none``)."""
    changes: dict[str, object] = {}
    if "ground_z" in raw:
        value = raw["ground_z"]
        if isinstance(value, str) and value.strip().lower() in ("none", ""):
            changes["ground_z"] = None
        else:
            z = _number("scenario.ground_z", value)
            if not math.isfinite(z):
                raise ParameterError(f"scenario.ground_z must be finite, got {value!r}")
            changes["ground_z"] = z
    if "payload_start" in raw:
        value = raw["payload_start"]
        if value is None or (isinstance(value, str) and value.strip().lower() in ("none", "")):
            changes["payload_start"] = None
        else:
            parts = value.split(",") if isinstance(value, str) else value
            if not isinstance(parts, list | tuple) or len(parts) != 2:
                raise ParameterError(f"scenario.payload_start must be x,y (two numbers, m), got {value!r}")
            xy = tuple(
                _number("scenario.payload_start", v.strip() if isinstance(v, str) else v) for v in parts
            )
            if not all(math.isfinite(v) for v in xy):
                raise ParameterError(f"scenario.payload_start must be finite, got {value!r}")
            changes["payload_start"] = xy
    return changes


def _faults(faults: Faults, raw: dict[str, object]) -> Faults:
    values: dict[str, object] = {}
    for name, value in raw.items():
        key = f"scenario.{name}"
        if name in ("mocap_loss", "payload_loss"):
            values[name] = parse_window(key, value)
        else:
            values[name] = parse_amount(key, value, 1.0)
    return dataclasses.replace(faults, **values) if values else faults  # type: ignore[arg-type]


def validate(sc: Scenario) -> None:
    """Checks that make a flight meaningless if they fail: eq (17) ``eps > |e(0)|`` and a sane start."""
    e0 = sc.initial_error()
    eps = (sc.gains.eps_x, sc.gains.eps_y, sc.gains.eps_z)
    if sc.barrier == "error" and sc.mission is None:  # a mission's legs are checked by validate_mission
        for axis, e, bound in zip("xyz", e0, eps, strict=True):
            if bound <= abs(e):
                raise ParameterError(
                    f"eps_{axis}={bound:g} m must exceed |e_{axis}(0)|={abs(e):g} m (eq 17: start inside the barrier)"
                )
    if max(abs(sc.q0[3]), abs(sc.q0[4])) >= math.radians(89.0):
        raise ParameterError("initial swing angles must stay below 89 deg (the model is singular at 90 deg)")
    if sc.disturbance is not None and not 0.0 <= sc.disturbance.t <= sc.duration:
        raise ParameterError(
            f"disturbance at {sc.disturbance.t:g} s lies outside the flight (0-{sc.duration:g} s)"
        )
    if sc.physics_rate < sc.control_rate:
        raise ParameterError("scenario.physics_rate must be at least scenario.control_rate")
    _validate_floor(sc)


def _validate_floor(sc: Scenario) -> None:
    """The floor: the quadrotor does not start below it; a payload lying on it is within the cable's reach."""
    if sc.ground_z is None:
        if sc.payload_start is not None:
            raise ParameterError("scenario.payload_start needs a floor: set scenario.ground_z too")
        return
    ground, l = sc.ground_z, sc.plant.l
    if sc.q0[2] < ground:
        raise ParameterError(
            f"the quadrotor starts below the floor: z0={sc.q0[2]:g} m < scenario.ground_z={ground:g} m"
        )
    if sc.payload_start is not None:
        dx, dy = sc.payload_start[0] - sc.q0[0], sc.payload_start[1] - sc.q0[1]
        dz = sc.q0[2] - ground
        reach = math.sqrt(dx * dx + dy * dy + dz * dz)
        if reach > l * (1.0 + 1e-9):
            raise ParameterError(
                f"scenario.payload_start lies {reach:g} m from the quadrotor's start, beyond the cable's "
                f"length l={l:g} m"
            )
