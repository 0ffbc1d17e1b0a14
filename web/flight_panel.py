"""The Flight panel: scenario, controller, Start / Stop / Reset / kick payload, speed, camera, status line.

Every control only posts to the ``Operator`` (the loop's mailbox), and only for an operator: each flying
control is registered through ``gate.guard`` (``web.operator_gate``); a viewer's edit of a shared field is
put back to what the loop reports. Camera and force arrow are views, each browser's own (``web.client_view``,
placed at ``FlightPanel.view_order``). The status line shows what the loop publishes: phase and mode, flight
time, control rate and tick time, whether the flight is recorded, and the cable (with the slack intervals
of this flight latched by ``web.slack_latch``).
"""

from __future__ import annotations

import dataclasses
import html
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import viser

from core.params import ParameterError
from core.scenarios import Scenario, apply_overrides, case
from web.operator_gate import OperatorGate
from web.ports import Operator, SessionView
from web.slack_latch import SlackLatch
from web.style import num

CUSTOM = "Custom start and target"
#: Dropdown label -> ``core.scenarios.case`` key (a paper case's number or a named case), None: custom.
SCENARIOS: dict[str, int | str | None] = {
    "Case 1: paper gains, vs LQR": 1,
    "Case 2: heavy payload 0.179 kg": 2,
    "Case 3: initial swing 22.1, 13.5 deg": 3,
    "Case 4: kick at 19.5 s": 4,
    "Slack cable: thrust cut for 0.3 s": "slack",
    "Floor to floor": "floor",
    CUSTOM: None,
}
#: How long (s) an operator's edit of a field wins over what the loop reports.
OPERATOR_GRACE = 1.5
CONTROLLER_LABELS = {"adaptive": "Adaptive (Xian et al. 2019)", "lqr": "LQR baseline"}
PHASE_STYLE = {
    "ready": ("READY", "#3f3f46", "#e4e4e7"),
    "flying": ("FLYING", "#1f6f43", "#dcfce7"),
    "finished": ("LANDED", "#1e3a8a", "#dbeafe"),
}


def scenario_label(name: str) -> str:
    """The dropdown label of a scenario name (``case1`` .. ``case4``, ``slack``; anything else is custom)."""
    for label, number in SCENARIOS.items():
        if number is not None and case(number).name == name:
            return label
    return CUSTOM


#: How the vehicle is modelled and flown rather than which flight it is: kept from the station's scenario
#: (``serve --case/--set/--config``) whichever case the operator picks.
CARRIED = ("plant_model", "attitude_tau", "control_rate", "physics_rate", "barrier", "barrier_in_z")


def build_scenario(
    choice: str,
    start: Sequence[float],
    target: Sequence[float],
    duration: float,
    base: Scenario | None = None,
) -> Scenario:
    """The scenario the operator picked: a paper case, or ``base`` (default case 1) moved to a custom start
    and target (m). ``base`` is the station's scenario: picking its own case gives it back with all its
    overrides; another case keeps its ``CARRIED`` settings (the plant model above all).

    ``ParameterError`` for a bad duration or coordinate.
    """
    number = SCENARIOS.get(choice)
    overrides: dict[str, object] = {"scenario.duration": float(duration)}
    home = base if base is not None else case(1)
    carried = {k: getattr(home, k) for k in CARRIED}
    if number is None:
        base = dataclasses.replace(home, name="case1") if home.name == "custom" else home
        for key, v in zip(("x0", "y0", "z0"), start, strict=True):
            overrides[f"scenario.{key}"] = float(v)
        for key, v in zip(("x_d", "y_d", "z_d"), target, strict=True):
            overrides[f"scenario.{key}"] = float(v)
        sc = apply_overrides(base, overrides)
        return dataclasses.replace(sc, name="custom", notes="custom start and target")
    chosen = case(number)
    if chosen.name == home.name:
        return apply_overrides(home, overrides)
    return apply_overrides(dataclasses.replace(chosen, **carried), overrides)


def status_html(v: SessionView, latch: SlackLatch | None = None) -> str:
    """The status line: phase pill, mode, time, control rate, tick time, recording state, cable (``latch``:
    the slack intervals seen in this flight)."""
    label, bg, fg = PHASE_STYLE.get(v.phase, (v.phase.upper(), "#3f3f46", "#e4e4e7"))
    pill = f'<span class="sf-pill" data-testid="phase" data-phase="{v.phase}" style="background:{bg};color:{fg}">{label}</span>'
    rate = f"{v.control_rate_hz:,.0f} Hz ({v.sim_rate:.2f}&times;)" if v.phase == "flying" else "&ndash;"
    if v.recording:
        rec = f'<span style="color:#e5484d">&#9679; REC</span> <span data-testid="ticks">{v.recorded_ticks:,}</span> ticks'
    elif v.saving:
        rec = '<span style="color:#f5a524">&#9679; saving&hellip;</span>'
    elif v.last is not None:
        rec = f'saved <span style="color:#a1a1aa">{html.escape(v.last.folder.name)}</span>'
    else:
        rec = '<span style="color:#71717a">not recording</span>'
    q = v.q
    over = f' <span style="color:#f5a524">{v.overruns} overruns</span>' if v.overruns else ""
    alarm = v.mode in ("hold", "land", "kill", "degraded")
    reason = (
        f' <span data-testid="reason" style="color:#f5a524">({html.escape(v.reason)})</span>'
        if alarm and v.reason
        else ""
    )
    return (
        '<div class="sf-status" data-testid="status">'
        f"{pill}<b>{html.escape(v.scenario)}</b> &middot; {html.escape(v.controller)} &middot; "
        f'<span class="k">mode</span> <span data-testid="mode">{html.escape(v.mode)}</span>{reason}{leg_html(v)} &middot; '
        f'<span class="k">{html.escape(v.source)}</span><br>'
        f'<span class="k">t</span> <span data-testid="t">{v.t:6.2f}</span> / {v.duration:g} s &nbsp; '
        f'<span class="k">control</span> <span data-testid="rate">{rate}</span><br>'
        f'<span class="k">loop tick</span> p50 {v.tick_p50_ms:.3f} / p99 <span data-testid="p99">{v.tick_p99_ms:.3f}</span> ms{over}'
        f" &nbsp; {rec}<br>"
        f'<span class="k">quad</span> <span data-testid="quad">{num(q[0], 3)}, {num(q[1], 3)}, {num(q[2], 3)}</span> m'
        f' &nbsp; <span class="k">swing</span> {num(math.degrees(q[3]), 1)}, {num(math.degrees(q[4]), 1)}&deg;'
        f' &nbsp; <span class="k">m&#770;<sub>p</sub></span> {num(v.mp_hat, 4)} kg'
        f"{cable_html(v, latch)}"
        "</div>"
    )


def leg_html(v: SessionView) -> str:
    """The leg flown (``leg N of M``, with its time), when the flight flies legs."""
    if v.leg <= 0:
        return ""
    return (
        f' &middot; <span class="k">leg</span> <span data-testid="leg" data-leg="{v.leg}">{v.leg}</span>'
        f" of {len(v.legs)} ({v.leg_elapsed:.1f} s)"
    )


def cable_html(v: SessionView, latch: SlackLatch | None = None) -> str:
    """The cable's state: a red ``cable SLACK`` marker whenever it is slack; while the loop flies, else
    ``taut`` with its tension (N) where known (the simulated plant). ``latch``: the slack intervals seen in
    this flight, shown until the next flight starts (on the ground too)."""
    latched = latch.html() if latch is not None else ""
    if v.cable_slack:
        more = f" &middot; {latched}" if latched else ""
        return (
            '<br><span data-testid="cable" data-slack="1" style="color:#e5484d;font-weight:700">'
            f"&#9888; cable SLACK</span>{more}"
        )
    if v.phase != "flying" and v.mode == "idle":
        return f"<br>{latched}" if latched else ""
    tension = f" {num(v.cable_tension, 2)} N" if math.isfinite(v.cable_tension) else ""
    more = f"<br>{latched}" if latched else ""
    return f'<br><span data-testid="cable" data-slack="0"><span class="k">cable</span> taut{tension}</span>{more}'


class FlightPanel:
    """The controls of a flight, in the current GUI container."""

    def __init__(
        self,
        server: viser.ViserServer,
        operator: Operator,
        controllers: Sequence[str],
        speeds: Sequence[str],
        initial: Scenario,
        on_refused: Callable[[str, viser.ClientHandle | None], None],
        gate: OperatorGate,
    ) -> None:
        gui = server.gui
        self._op = operator
        self._view: SessionView | None = None
        self._base = initial
        self._on_refused = on_refused
        self.scenario = gui.add_dropdown(
            "Scenario", tuple(SCENARIOS), initial_value=scenario_label(initial.name)
        )
        self.start_pos = gui.add_vector3(
            "Start (m)", initial.q0[:3], step=0.05, hint="quadrotor start, world frame"
        )
        self.target = gui.add_vector3(
            "Target (m)", initial.target, step=0.05, hint="x_d, y_d, z_d, world frame"
        )
        self.duration = gui.add_number("Duration (s)", initial.duration, min=1.0, max=3600.0, step=1.0)
        self._controller_names = {CONTROLLER_LABELS.get(c, c): c for c in controllers}
        self.controller = gui.add_dropdown("Controller", tuple(self._controller_names))
        self.speed = gui.add_dropdown("Sim speed", tuple(speeds), initial_value=speeds[0])
        self.start = gui.add_button("Start", color="green", icon=viser.Icon.PLAYER_PLAY)
        self.stop = gui.add_button("Stop", color="red", icon=viser.Icon.PLAYER_STOP, disabled=True)
        self.reset = gui.add_button("Reset", color="gray", icon=viser.Icon.REFRESH)
        self.kick = gui.add_button(
            "Kick payload", color="orange", icon=viser.Icon.BOLT, disabled=True,
            hint="the case-4 disturbance now: swing rates jump by 1.723, 1.730 rad/s",
        )  # fmt: skip
        # Where each browser's own Camera and Force arrow go (between the kick and what follows).
        self.view_order = self.kick.order + 0.25
        self._ours: dict[int, float] = {}
        self._layout_inputs = (self.scenario, self.start_pos, self.target, self.duration, self.controller)

        guard = gate.guard
        for handle in self._layout_inputs:
            handle.on_update(guard("prepare flight", self._prepare, undo=self._restore))
        self.start.on_click(guard("start", lambda e: self._op.start_flight()))
        self.stop.on_click(guard("stop", lambda e: self._op.stop_flight()))
        self.reset.on_click(guard("reset", lambda e: self._op.reset()))
        self.kick.on_click(guard("kick", lambda e: self._op.kick()))
        self.speed.on_update(
            guard("speed", lambda e: self._op.set_speed(self.speed.value), undo=self._restore)
        )

    def _prepare(self, event: viser.GuiEvent[Any]) -> None:
        if event.client is None:
            return
        choice = self.scenario.value
        number = SCENARIOS.get(choice)
        if event.target is self.scenario and number is not None:
            sc = case(number)
            self.start_pos.value = sc.q0[:3]
            self.target.value = sc.target
            self.duration.value = sc.duration
        elif event.target in (self.start_pos, self.target) and number is not None:
            self.scenario.value = CUSTOM
            choice = CUSTOM
        try:
            sc = build_scenario(
                choice, self.start_pos.value, self.target.value, float(self.duration.value), self._base
            )
        except ParameterError as exc:
            self._on_refused(f"refused: {exc}", event.client)
            return
        self._op.prepare(sc, self._controller_names[self.controller.value])

    def render(self, v: SessionView) -> None:
        self._view = v
        flying = v.phase == "flying"
        for handle in self._layout_inputs:
            handle.disabled = flying
        self.start.disabled = flying
        self.stop.disabled = not flying
        sim = v.source == "sim"
        self.kick.disabled = not flying or not sim
        self.kick.visible = sim
        self._show(self.speed, v.speed)
        self.speed.visible = sim
        self.start_pos.visible = sim  # a live vehicle starts where it is
        # The flight the loop has prepared (it may have been chosen elsewhere: another browser, a script).
        self._show(self.controller, CONTROLLER_LABELS.get(v.controller, v.controller))
        self._show(self.scenario, scenario_label(v.scenario))
        self._show(self.start_pos, tuple(v.start))
        self._show(self.target, tuple(v.target))
        self._show(self.duration, float(v.duration))

    def _restore(self) -> None:
        """Put the fields back to what the loop last reported (a viewer's edit was refused)."""
        v = self._view
        if v is None:
            return
        self._put(self.speed, v.speed)
        self._put(self.controller, CONTROLLER_LABELS.get(v.controller, v.controller))
        self._put(self.scenario, scenario_label(v.scenario))
        self._put(self.start_pos, tuple(v.start))
        self._put(self.target, tuple(v.target))
        self._put(self.duration, float(v.duration))

    def _put(self, handle: Any, value: Any) -> None:
        handle.value = value
        self._ours[id(handle)] = handle.update_timestamp

    def _show(self, handle: Any, value: Any) -> None:
        """Set ``handle`` to what the loop reports, unless an operator changed it in the last moments (that
        change is still on its way to the loop)."""
        if handle.value == value:
            return
        touched = handle.update_timestamp
        if touched != self._ours.get(id(handle)) and time.time() - touched < OPERATOR_GRACE:
            return
        handle.value = value
        self._ours[id(handle)] = handle.update_timestamp


def message_html(text: str) -> str:
    """A notice for the operator; refusals and failures in red."""
    if not text:
        return ""
    bad = text.startswith(("refused", "could not")) or "no metrics" in text
    return f'<div class="sf-msg{" bad" if bad else ""}" data-testid="message">{html.escape(text)}</div>'


class StatusBar:
    """The status line and the last notice, above the tabs so every tab shows them. ``observe`` (every
    frame) feeds the slack latch; ``render`` (panel rate) draws."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.status = server.gui.add_html(
            '<div class="sf-status" data-testid="status">connecting to the control loop&hellip;</div>'
        )
        self.message = server.gui.add_html("")
        self._message_seq = -1
        self.slack = SlackLatch()

    def observe(self, v: SessionView) -> None:
        """One look at the snapshot, every frame: a short slack interval is latched even between renders."""
        self.slack.observe(v)

    def show(self, text: str) -> None:
        """Show a notice now (a refusal made in the dashboard itself)."""
        self.message.content = message_html(text)

    def render(self, v: SessionView) -> None:
        self.slack.observe(v)  # the same snapshot twice is one look
        self.status.content = status_html(v, self.slack)
        if v.message_seq != self._message_seq:
            self._message_seq = v.message_seq
            self.message.content = message_html(v.message)
