"""The Autopilot panel: link state, armed, mode, battery, the autopilot's attitude beside the commanded one;
Arm / Disarm behind a confirmation dialog, KILL behind a hold-to-confirm button.

Imports ``core``, ``viser`` and ``web.operator_gate``. The buttons never act themselves: they call the
``on_arm`` / ``on_disarm`` / ``on_kill`` callbacks, which must only hand the request to the loop's mailbox
(or the MAVLink link, whose sends are thread-safe) and return. ``update(status)`` draws an
``core.autopilot.AutopilotStatus``; call it from the dashboard's publish loop (30-60 Hz is plenty; the HTML
is re-sent only when it changed). Arm, Disarm (the button and its confirmation) and KILL are operator actions,
registered through ``gate.guard`` (default: every browser is an operator).

Wiring, in the dashboard (``web/dashboard.py``)::

    self.autopilot = AutopilotPanel(server, on_arm=op.arm, on_disarm=op.disarm, on_kill=op.kill, gate=gate)
    ...
    self.autopilot.update(snapshot.autopilot)  # AutopilotStatus, or None without --mavlink

Attitudes are shown as the autopilot shows them (NED/FRD roll, pitch, yaw in degrees, as in QGroundControl),
with the angle between the autopilot's attitude and the commanded one.
"""

from __future__ import annotations

import html
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import viser

from core.attitude import euler_from_quat, quat_angle_between, quat_world_to_ned
from core.autopilot import AutopilotStatus
from web.operator_gate import OperatorGate

#: Seconds the KILL button must be held; a gap longer than ``HOLD_GAP_S`` between hold events ends a hold.
HOLD_SECONDS = 1.5
#: Hold events further apart than this (s) start a new hold. A browser rendering the scene in software on a
#: busy machine delays its 20 Hz hold events by several hundred ms: with 0.3 s here, holding *Set down and
#: land* through a flight flown as fast as possible took 44 s of holding to find 1.5 s without such a gap.
#: A KILL must confirm on a loaded machine too; a release still shows within a second.
HOLD_GAP_S = 1.0
HOLD_HZ = 20.0


@dataclass(frozen=True, slots=True)
class HoldState:
    """A hold-to-confirm in progress: when it started and when the last hold event came (s), fired yet."""

    started: float | None = None
    last: float = -math.inf
    fired: bool = False


def hold_step(
    state: HoldState, now: float, hold_s: float = HOLD_SECONDS, gap_s: float = HOLD_GAP_S
) -> tuple[HoldState, float, bool]:
    """One hold event at ``now`` (s): the new state, the progress in ``[0, 1]`` and whether to fire now.

    A hold fires once, when it has lasted ``hold_s``; events further apart than ``gap_s`` start a new hold.
    """
    if state.started is None or now - state.last > gap_s:
        state = HoldState(started=now, last=now, fired=False)
    started = state.started if state.started is not None else now
    progress = min(1.0, (now - started) / hold_s) if hold_s > 0 else 1.0
    fire = progress >= 1.0 and not state.fired
    return HoldState(started=started, last=now, fired=state.fired or fire), progress, fire


def hold_released(state: HoldState, now: float, gap_s: float = HOLD_GAP_S) -> bool:
    """True when no hold event came for ``gap_s`` s (the button was let go)."""
    return state.started is not None and now - state.last > gap_s


def _deg(v: float) -> str:
    return f"{math.degrees(v):+6.1f}"


def _rpy(q: tuple[float, float, float, float] | None) -> str:
    if q is None:
        return "&ndash;"
    r, p, y = euler_from_quat(quat_world_to_ned(q))
    return f"{_deg(r)} {_deg(p)} {_deg(y)}"


def status_html(s: AutopilotStatus | None) -> str:
    """The panel's status block for ``s`` (None: no MAVLink link configured)."""
    if s is None:
        return '<div class="sf-status" data-testid="ap-status"><span class="k">no autopilot link (start with --mavlink URL)</span></div>'
    if not s.connected:
        link = '<span data-testid="ap-link" style="color:#f5a524">&#9679; waiting for heartbeat</span>'
    elif s.link_ok:
        link = '<span data-testid="ap-link" style="color:#30a46c">&#9679; link OK</span>'
    else:
        age = f" ({s.heartbeat_age:.1f} s)" if s.heartbeat_age is not None else ""
        link = f'<span data-testid="ap-link" style="color:#e5484d">&#9679; LINK LOST{age}</span>'
    armed = (
        '<span data-testid="ap-armed" style="color:#e5484d;font-weight:700">ARMED</span>'
        if s.armed
        else '<span data-testid="ap-armed" style="color:#a1a1aa">disarmed</span>'
    )
    mode_color = "#30a46c" if s.offboard else "#e4e4e7"
    mode = f'<span data-testid="ap-mode" style="color:{mode_color}">{html.escape(s.mode or "?")}</span>'
    volts = f"{s.battery_voltage:.2f} V" if s.battery_voltage is not None else "&ndash;"
    pct = f" {s.battery_remaining:.0f} %" if s.battery_remaining is not None else ""
    low = s.battery_remaining is not None and s.battery_remaining < 20.0
    battery = (
        f'<span data-testid="ap-battery" style="color:{"#e5484d" if low else "#e4e4e7"}">{volts}{pct}</span>'
    )
    err = ""
    if s.attitude is not None and s.commanded_q is not None:
        err = f" &nbsp; <span class='k'>error</span> {math.degrees(quat_angle_between(s.attitude, s.commanded_q)):.1f}&deg;"
    thrust = f"{s.commanded_thrust:.3f}" if s.commanded_thrust is not None else "&ndash;"
    sign = "signed" if s.signing else "unsigned"
    rejected = f", {s.rejected} rejected" if s.rejected else ""
    ack = f"<br><span class='k'>last ack</span> {html.escape(s.last_ack)}" if s.last_ack else ""
    return (
        '<div class="sf-status" data-testid="ap-status">'
        f"{link} &middot; {armed} &middot; {mode} &middot; "
        f"{html.escape(s.autopilot)} sys {s.system_id if s.system_id is not None else '?'}<br>"
        f"<span class='k'>battery</span> {battery}<br>"
        "<span class='k'>roll pitch yaw (deg, NED)</span><br>"
        f"<span class='k'>autopilot</span> <span data-testid='ap-att'>{_rpy(s.attitude)}</span><br>"
        f"<span class='k'>commanded</span> <span data-testid='ap-cmd'>{_rpy(s.commanded_q)}</span>{err}<br>"
        f"<span class='k'>thrust</span> {thrust} &nbsp; <span class='k'>sent</span> {s.commands_sent:,} &nbsp; "
        f"<span class='k'>MAVLink 2</span> {sign}{rejected}{ack}"
        "</div>"
    )


class AutopilotPanel:
    """The Autopilot folder in the current GUI container of ``server``."""

    def __init__(
        self,
        server: viser.ViserServer,
        *,
        on_arm: Callable[[], Any],
        on_disarm: Callable[[], Any],
        on_kill: Callable[[], Any],
        hold_seconds: float = HOLD_SECONDS,
        clock: Callable[[], float] = time.monotonic,
        label: str = "Autopilot",
        gate: OperatorGate | None = None,
    ) -> None:
        self._on_arm, self._on_disarm, self._on_kill = on_arm, on_disarm, on_kill
        self._clock = clock
        self._hold_s = hold_seconds
        self._lock = threading.Lock()
        self._hold = HoldState()
        self._html = ""
        self._gate = gate if gate is not None else OperatorGate.open()
        self.kills = 0
        gui = server.gui
        with gui.add_folder(label):
            self.status = gui.add_html(status_html(None))
            self.arm_button = gui.add_button("Arm", color="green", hint="asks for confirmation")
            self.disarm_button = gui.add_button("Disarm", hint="asks for confirmation")
            self.kill_button = gui.add_button(
                f"KILL (hold {hold_seconds:g} s)",
                color="red",
                hint="stops the motors at once, in the air too: hold the button down",
            )
            self.kill_progress = gui.add_progress_bar(0.0, color="red", visible=False)
        guard = self._gate.guard
        self.arm_button.on_click(
            guard("arm", lambda event: self._confirm(event, "Arm the vehicle?", "Arm", self._on_arm))
        )
        self.disarm_button.on_click(
            guard(
                "disarm", lambda event: self._confirm(event, "Disarm the vehicle?", "Disarm", self._on_disarm)
            )
        )
        self.kill_button.on_hold(guard("kill", self._kill_held), callback_hz=HOLD_HZ)

    # ------------------------------------------------------------------------------- confirmations

    def _confirm(self, event: viser.GuiEvent[Any], question: str, action: str, do: Callable[[], Any]) -> None:
        client = event.client
        if client is None:
            return
        with client.gui.add_modal(question) as modal:
            client.gui.add_markdown(
                "The autopilot will be asked now. Make sure the area around the vehicle is clear."
                if action == "Arm"
                else "In the air, the autopilot refuses a normal disarm; use KILL to stop the motors."
            )
            yes = client.gui.add_button(action, color="green" if action == "Arm" else None)
            no = client.gui.add_button("Cancel")

            def confirmed(_: viser.GuiEvent[Any]) -> None:
                modal.close()
                do()

            # Checked again: the confirmation is the action itself.
            yes.on_click(self._gate.guard(action.lower(), confirmed))

            @no.on_click
            def _(_: viser.GuiEvent[Any]) -> None:
                modal.close()

    # --------------------------------------------------------------------------------- hold to kill

    def _kill_held(self, _event: viser.GuiEvent[Any] | None = None) -> None:
        with self._lock:
            self._hold, progress, fire = hold_step(self._hold, self._clock(), self._hold_s)
        self.kill_progress.visible = True
        self.kill_progress.value = 100.0 * progress
        if fire:
            self.kills += 1
            self._on_kill()

    # ------------------------------------------------------------------------------------- drawing

    def update(self, status: AutopilotStatus | None) -> None:
        """Draw ``status`` (thread-safe; call from the publish loop)."""
        text = status_html(status)
        if text != self._html:
            self._html = text
            self.status.content = text
        with self._lock:
            released = hold_released(self._hold, self._clock())
            if released:
                self._hold = HoldState()
        if released:
            self.kill_progress.value = 0.0
            self.kill_progress.visible = False
