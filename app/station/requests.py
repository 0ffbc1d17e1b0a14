"""The requests any thread may make of a station: each posts a value to the station's mailbox, and the loop's
thread acts on it at its next item (``app.station.station``). Nothing here touches the loop state."""

from __future__ import annotations

from collections.abc import Mapping
from concurrent.futures import Future

from app.recording.recorder import FlightRecorder
from app.station.mailbox import Mailbox
from app.station.ticks import RecorderFactory
from core.mission import Leg
from core.scenarios import Scenario

Vec3 = tuple[float, float, float]


class StationRequests:
    """The station's thread-safe requests (operator actions, gains, target, flights), posted to ``mailbox``."""

    mailbox: Mailbox

    def kill(self) -> None:
        """Operator kill: zero thrust at once, latched until ``confirm()``."""
        self.mailbox.put_local(("kill", None))

    def confirm(self) -> None:
        """Operator confirmation: leave hold/land/kill once the conditions are clear."""
        self.mailbox.put_local(("confirm", None))

    def land(self) -> None:
        """Operator land: a closed-loop descent from where the vehicle is (open loop if mocap is stale),
        latched until ``confirm()``."""
        self.mailbox.put_local(("land", None))

    def takeoff(self) -> None:
        """Operator take-off: a mission that starts on the floor leaves ``ground`` now."""
        self.mailbox.put_local(("takeoff", None))

    def setdown(self) -> None:
        """Operator *Set down and land*: the legs end; the payload is set down (at the mission's point, or
        below the vehicle), the vehicle moves off it and lands."""
        self.mailbox.put_local(("setdown", None))

    def fly_legs(self, legs: tuple[Leg, ...]) -> None:
        """Operator legs (*Go to*, *Step test*: ``app.station.operator_legs``) from now, in place of the legs
        not yet flown; checked in the loop (refused with a ``legs_refused`` event and a log line)."""
        self.mailbox.put_local(("legs", tuple(legs)))

    def set_gains(self, changes: Mapping[str, object], source: str = "local") -> None:
        """Ask for a change of some gains from ``source``: checked against their ranges in the loop, then
        predicted by the gain guard (``app.station.gain_desk``) before it applies, like ``gains/set``."""
        self.mailbox.put_local(("gains", (dict(changes), source)))

    def set_target(self, target: Vec3) -> None:
        """Move the target (m, world frame)."""
        self.mailbox.put_local(("target", tuple(float(v) for v in target)))

    def configure(self, sc: Scenario, controller_name: str) -> Future[str | None]:
        """Fly ``sc`` with ``controller_name`` from the next tick (fresh controller state, ``idle`` until the
        next mocap sample); refused while a flight is recorded: the future gives None, or why."""
        done: Future[str | None] = Future()
        self.mailbox.put_local(("configure", (sc, controller_name, done)))
        return done

    def begin_flight(self, make_recorder: RecorderFactory) -> None:
        """Start recording a flight now (or at the first mocap sample); ignored while one is recorded."""
        self.mailbox.put_local(("begin", make_recorder))

    def end_flight(self) -> Future[FlightRecorder | None]:
        """Stop recording; the future gives the flight's recorder (None if none was recorded)."""
        done: Future[FlightRecorder | None] = Future()
        self.mailbox.put_local(("end", done))
        return done
