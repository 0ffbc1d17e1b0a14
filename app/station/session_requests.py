"""The dashboard session's operator port: what its mailbox carries, who posts it, and its constants.

Each message is one operator request (``OperatorRequests``, the public methods of
``app.station.sim_session.Session``, post them); the loop thread applies it at the start of its next tick.
Units: SI; times in s.
"""

from __future__ import annotations

import math
import queue
from collections.abc import Mapping
from dataclasses import dataclass

from app.station.views import FlightSummary
from core.scenarios import CASES, Scenario

Vec3 = tuple[float, float, float]

#: Simulation speeds offered to the operator: simulated seconds per wall second.
SPEEDS: dict[str, float] = {"real time": 1.0, "2x": 2.0, "as fast as possible": math.inf}


def _case4_kick() -> tuple[float, float]:
    d = CASES[4].disturbance
    if d is None:
        raise RuntimeError("case 4 has no disturbance")
    return d.dgamma_x, d.dgamma_y


#: The case-4 disturbance, applied on demand by "kick payload": swing-rate jump in rad/s.
KICK: tuple[float, float] = _case4_kick()
#: Plot and trail samples per simulated second.
SAMPLE_RATE = 50.0
#: Snapshots per wall second while flying.
SNAPSHOT_RATE = 60.0
#: Largest lag (s of wall time) the real-time pacer catches up on before it re-anchors and counts an overrun.
MAX_LAG = 0.25
#: Longest flight the operator may ask for, s.
MAX_DURATION = 3600.0
PHASES = ("ready", "flying", "finished")


@dataclass(frozen=True, slots=True)
class Prepare:
    scenario: Scenario
    controller: str


@dataclass(frozen=True, slots=True)
class Simple:
    what: str  # start, stop, reset, kick, revert_gains, default_gains, kill, confirm, land, live_only


@dataclass(frozen=True, slots=True)
class SetGains:
    changes: Mapping[str, float]
    source: str


@dataclass(frozen=True, slots=True)
class SetPlant:
    changes: Mapping[str, float]


@dataclass(frozen=True, slots=True)
class Inject:
    kind: str
    value: float


@dataclass(frozen=True, slots=True)
class SetSpeed:
    speed: str


@dataclass(frozen=True, slots=True)
class Saved:
    summary: FlightSummary


Message = Prepare | Simple | SetGains | SetPlant | SetSpeed | Inject | Saved


class OperatorRequests:
    """The session's operator port (``web.ports.Operator``): each call only posts a message into
    ``mailbox``, which the loop thread applies at the start of its next tick. Thread-safe."""

    def __init__(self, mailbox: queue.SimpleQueue[Message]) -> None:
        self._mailbox = mailbox

    def prepare(self, scenario: Scenario, controller: str) -> None:
        """Choose the next flight: scenario (start, target, plant, duration) and controller name."""
        self._mailbox.put(Prepare(scenario, controller))

    def start_flight(self) -> None:
        """Take off: fly the prepared scenario with the gains and plant in force."""
        self._mailbox.put(Simple("start"))

    def stop_flight(self) -> None:
        """End the flight in the air and save it."""
        self._mailbox.put(Simple("stop"))

    def reset(self) -> None:
        """End any flight (saved) and put the vehicle back at the prepared start."""
        self._mailbox.put(Simple("reset"))

    def kick(self) -> None:
        """Apply the case-4 swing-rate jump to the payload at the next tick."""
        self._mailbox.put(Simple("kick"))

    def set_gains(self, changes: Mapping[str, float], source: str = "dashboard") -> None:
        """Change some gains; checked against their safe ranges, applied at the next tick, recorded."""
        self._mailbox.put(SetGains(dict(changes), source))

    def revert_gains(self) -> None:
        """Back to the last good gains: those the current (or last) flight started with."""
        self._mailbox.put(Simple("revert_gains"))

    def default_gains(self) -> None:
        """Back to the paper's gains (``core.params.Gains`` defaults)."""
        self._mailbox.put(Simple("default_gains"))

    def set_plant(self, changes: Mapping[str, float]) -> None:
        """Change the simulated plant (payload mass, cable length, drag), live."""
        self._mailbox.put(SetPlant(dict(changes)))

    def set_speed(self, speed: str) -> None:
        """Simulation speed, one of ``SPEEDS``."""
        self._mailbox.put(SetSpeed(speed))

    def kill(self) -> None:
        """Operator kill of a supervised flight: zero thrust, latched until ``confirm()``."""
        self._mailbox.put(Simple("kill"))

    def confirm(self) -> None:
        """Operator confirmation: leave hold, land or kill once the conditions are clear."""
        self._mailbox.put(Simple("confirm"))

    def land(self) -> None:
        """Operator land of a supervised flight: hold where it is, then descend under position control."""
        self._mailbox.put(Simple("land"))

    def inject_fault(self, kind: str, value: float) -> None:
        """Inject a mocap fault into the flight in the air (``app.station.sim_port.SimPlantPort.inject``)."""
        self._mailbox.put(Inject(kind, float(value)))

    def arm(self) -> None:
        self._mailbox.put(Simple("live_only"))

    def disarm(self) -> None:
        self._mailbox.put(Simple("live_only"))
