"""The dashboard session's operator port: what its mailbox carries, who posts it, and its constants.

Each message is one operator request (``OperatorRequests``, the public methods of
``app.station.sim_session.Session``, post them); the loop thread applies it at the start of its next tick.
Units: SI; times in s.
"""

from __future__ import annotations

import dataclasses
import math
import queue
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from app.station.operator_legs import AXES, check_operator_legs, go_to_legs, step_test_legs
from app.station.station import Station
from app.station.views import FlightSummary, LegWatch
from core.loop import LoopState
from core.mission import Leg, Mission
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
#: *Go to*: the speed (m/s) at which the target moves to the chosen point (a climb speed: any distance).
GO_TO_SPEED = 0.5
#: A dashboard's mission takes off on the operator's *Take off*, not at ``takeoff.at_s``: this late (s).
NEVER_S = 1e9


def operator_takeoff(sc: Scenario) -> Scenario:
    """``sc`` with its mission's take-off left to the operator (*Take off*): ``at_s`` moved past any flight."""
    m = sc.mission
    if m is None or m.takeoff is None or m.takeoff.at_s >= NEVER_S:
        return sc
    mission = dataclasses.replace(m, takeoff=dataclasses.replace(m.takeoff, at_s=NEVER_S))
    return dataclasses.replace(sc, mission=mission)


def takeoff_refusal(loop: LoopState) -> str | None:
    """Why *Take off* cannot be flown now (None: it can): a mission on the floor, in ``ground``."""
    if loop.phases is None or loop.mode != "ground":
        return f"take off is for a mission on the floor (mode ground), not in {loop.mode}"
    return None


def setdown_refusal(loop: LoopState) -> str | None:
    """Why *Set down and land* cannot be flown now (None: it can): while tracking legs."""
    if loop.config is None:
        return "this flight has no supervision (scenario.limits=paper)"
    if loop.mode not in ("track", "degraded"):
        return f"set down and land while tracking, not in {loop.mode}"
    return None


def check_step(axis: str, step_m: float, hold_s: float) -> str | None:
    """Why a *Step test* request is malformed (None: well formed)."""
    if axis not in AXES:
        return f"unknown axis {axis!r} (x, y or z)"
    if not math.isfinite(step_m) or step_m == 0.0 or abs(step_m) > 2.0:
        return f"the step must be nonzero and at most 2 m, got {step_m:g}"
    if not math.isfinite(hold_s) or not 0.5 <= hold_s <= 120.0:
        return f"the hold must lie in [0.5, 120] s, got {hold_s:g}"
    return None


@dataclass(frozen=True, slots=True)
class Prepare:
    scenario: Scenario
    controller: str


@dataclass(frozen=True, slots=True)
class Simple:
    what: str  # start, stop, reset, kick, revert_gains, default_gains, kill, confirm, land, takeoff, setdown,
    # live_only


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


@dataclass(frozen=True, slots=True)
class GoTo:
    target: Vec3


@dataclass(frozen=True, slots=True)
class StepTest:
    axis: str
    step_m: float
    hold_s: float


@dataclass(frozen=True, slots=True)
class LoadMission:
    mission: Mission


Message = Prepare | Simple | SetGains | SetPlant | SetSpeed | Inject | Saved | GoTo | StepTest | LoadMission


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

    def takeoff(self) -> None:
        """*Take off*: a mission on the floor leaves ``ground`` now."""
        self._mailbox.put(Simple("takeoff"))

    def setdown(self) -> None:
        """*Set down and land*: the legs end; the payload is set down, the vehicle moves off it and lands."""
        self._mailbox.put(Simple("setdown"))

    def go_to(self, target: Vec3) -> None:
        """*Go to* ``target`` (m, world) at ``GO_TO_SPEED``, held there until the next request."""
        self._mailbox.put(GoTo((float(target[0]), float(target[1]), float(target[2]))))

    def step_test(self, axis: str, step_m: float, hold_s: float) -> None:
        """*Step test*: the target steps ``step_m`` (m) along ``axis``, held ``hold_s`` (s), then back."""
        self._mailbox.put(StepTest(axis, float(step_m), float(hold_s)))

    def load_mission(self, mission: Mission) -> None:
        """Fly ``mission`` in the next flight (on the ground only)."""
        self._mailbox.put(LoadMission(mission))

    def inject_fault(self, kind: str, value: float) -> None:
        """Inject a mocap fault into the flight in the air (``app.station.sim_port.SimPlantPort.inject``)."""
        self._mailbox.put(Inject(kind, float(value)))

    def arm(self) -> None:
        self._mailbox.put(Simple("live_only"))

    def disarm(self) -> None:
        self._mailbox.put(Simple("live_only"))


class StationLegRequests:
    """*Take off*, *Set down and land*, *Go to* and *Step test* for an operator port over a running
    ``Station`` (``app.station.live_station.LiveStation``): each checked against the loop's latest state (the
    notice says why not) and posted to the loop, which checks the legs again when it takes them."""

    loop: Station

    def _notify(self, text: str) -> None:
        raise NotImplementedError

    def takeoff(self) -> None:
        """*Take off*: a mission on the floor leaves ``ground``."""
        why = takeoff_refusal(self.loop.loop_state)
        if why is not None:
            self._notify(f"refused: {why}")
            return
        self.loop.takeoff()
        self._notify("operator take off")

    def setdown(self) -> None:
        """*Set down and land*: the legs end, the payload is set down below the vehicle, then it lands."""
        why = setdown_refusal(self.loop.loop_state)
        if why is not None:
            self._notify(f"refused: {why}")
            return
        self.loop.setdown()
        self._notify("operator set down and land")

    def go_to(self, target: Vec3) -> None:
        self._fly_legs(go_to_legs(target, GO_TO_SPEED), "go to ({:.2f}, {:.2f}, {:.2f}) m".format(*target))

    def step_test(self, axis: str, step_m: float, hold_s: float) -> None:
        why = check_step(axis, step_m, hold_s)
        if why is not None:
            self._notify(f"refused: {why}")
            return
        legs = step_test_legs(self.loop.loop_state.target, axis, step_m, hold_s)
        self._fly_legs(legs, f"step test {step_m:+g} m in {axis}, held {hold_s:g} s, and back")

    def _fly_legs(self, legs: tuple[Leg, ...], said: str) -> None:
        loop = self.loop.loop_state
        why = check_operator_legs(legs, loop, self.loop.scenario, loop.target)
        if why is not None:
            self._notify(f"refused: {why}")
            return
        self.loop.fly_legs(legs)
        self._notify(said)


def mission_fields(
    loop: LoopState | None, sc: Scenario, ground_z: float | None, watch: LegWatch | None, t: float
) -> dict[str, Any]:
    """The ``Snapshot`` fields of a flight's mission at flight time ``t`` (s): the floor ``ground_z`` (m), the
    mission's name, the targets of the legs in force (the operator's, or ``sc``'s mission's), the leg flown
    and for how long, and the finished legs' metrics (``watch``)."""
    mission = sc.mission
    legs = mission.legs if mission is not None else ()
    if loop is not None and loop.phases is not None and loop.phases.legs is not None:
        legs = loop.phases.legs
    leg = watch.leg if watch is not None else 0
    return {
        "ground_z": ground_z,
        "mission": mission.name if mission is not None else ("operator" if legs else ""),
        "legs": tuple(lg.target for lg in legs),
        "leg": leg,
        "leg_elapsed": t - watch.since if watch is not None and leg > 0 else 0.0,
        "leg_results": watch.results() if watch is not None else (),
    }
