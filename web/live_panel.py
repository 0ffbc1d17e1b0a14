"""The supervision controls of the Flight panel: KILL and Land behind hold-to-confirm, and Confirm (resume).

Shown for every supervised flight (the simulated plant too). KILL latches zero thrust in the loop (the
failsafe mode ``kill``); Land latches a closed-loop descent (``land``); Confirm asks the loop to leave
``kill`` or ``land``, or ``hold`` / ``land`` when ``[live] resume = "confirm"``, once the conditions are clear. Both only call the ``Operator``, which posts to the loop's
mailbox, and only for an operator (both registered through ``gate.guard``, ``web.operator_gate``). With a
MAVLink link the Autopilot panel carries the kill instead (it also force-disarms).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from web.autopilot_panel import HOLD_HZ, HOLD_SECONDS, HoldState, hold_released, hold_step
from web.operator_gate import OperatorGate
from web.ports import Operator, SessionView


class LiveControls:
    """KILL (hold) and Confirm buttons in the current GUI container."""

    def __init__(
        self,
        server: viser.ViserServer,
        operator: Operator,
        gate: OperatorGate,
        hold_seconds: float = HOLD_SECONDS,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._op = operator
        self._clock = clock
        self._hold_s = hold_seconds
        self._lock = threading.Lock()
        self._hold = HoldState()
        self._land_hold = HoldState()
        self.kills = 0
        self.lands = 0
        gui = server.gui
        self.kill_button = gui.add_button(
            f"KILL (hold {hold_seconds:g} s)",
            color="red",
            hint="zero thrust at once, in the air too: hold the button down",
        )
        self.kill_progress = gui.add_progress_bar(0.0, color="red", visible=False)
        self.land_button = gui.add_button(
            f"Land (hold {hold_seconds:g} s)",
            color="orange",
            hint="descend where it is, under position control, and cut the thrust on the ground",
        )
        self.land_progress = gui.add_progress_bar(0.0, color="orange", visible=False)
        self.confirm_button = gui.add_button(
            "Confirm (resume)", color="gray", hint="leave kill / hold / land once mocap is back"
        )
        self.kill_button.on_hold(gate.guard("kill", self._held), callback_hz=HOLD_HZ)
        self.land_button.on_hold(gate.guard("land", self._land_held), callback_hz=HOLD_HZ)
        self.confirm_button.on_click(gate.guard("confirm (resume)", lambda _e: self._op.confirm()))

    def _held(self, _event: viser.GuiEvent[Any] | None = None) -> None:
        with self._lock:
            self._hold, progress, fire = hold_step(self._hold, self._clock(), self._hold_s)
        self.kill_progress.visible = True
        self.kill_progress.value = 100.0 * progress
        if fire:
            self.kills += 1
            self._op.kill()

    def _land_held(self, _event: viser.GuiEvent[Any] | None = None) -> None:
        with self._lock:
            self._land_hold, progress, fire = hold_step(self._land_hold, self._clock(), self._hold_s)
        self.land_progress.visible = True
        self.land_progress.value = 100.0 * progress
        if fire:
            self.lands += 1
            self._op.land()

    def render(self, v: SessionView) -> None:
        visible = v.autopilot is None  # with an autopilot the Autopilot panel carries the kill
        self.kill_button.visible = visible
        with self._lock:
            released = hold_released(self._hold, self._clock())
            if released:
                self._hold = HoldState()
            if hold_released(self._land_hold, self._clock()):
                self._land_hold = HoldState()
                self.land_progress.value = 0.0
                self.land_progress.visible = False
        if released or not visible:
            self.kill_progress.value = 0.0
            self.kill_progress.visible = False
