"""Missions on the dashboard: the Mission folder (legs, the one flown, *Take off*, *Set down and land*, *Go to*),
the *Step test* of the Gains tab with each leg's metrics beside the gains that flew it, and *Load mission file*.

*Take off* and *Set down and land* are hold-to-confirm buttons like Land (``web.live_panel``: fire once held
``HOLD_SECONDS``). *Go to* flies the target's number fields, or the point clicked in the 3D scene after
*Pick in scene*: the click's ray meets the horizontal plane at the vehicle's height (``ray_at_height``).
Every control only posts to the ``Operator`` and only for an operator (``web.operator_gate``): the buttons
through ``gate.guard``, the scene click through ``gate.allows``. Positions in m (world, z up), times in s.
"""

from __future__ import annotations

import html
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import viser

from core.mission import Mission, parse_mission
from core.params import ParameterError
from web.autopilot_panel import HOLD_HZ, HOLD_SECONDS, HoldState, hold_released, hold_step
from web.operator_gate import OperatorGate
from web.ports import Operator, SessionView, Vec3
from web.style import num

Refused = Callable[[str, viser.ClientHandle | None], None]
AXES = ("x", "y", "z")


def ray_at_height(origin: Sequence[float], direction: Sequence[float], z: float) -> Vec3 | None:
    """Where the ray from ``origin`` along ``direction`` (world, m) meets the plane at height ``z`` (m);
    None when it runs parallel to it or away from it."""
    dz = float(direction[2])
    if abs(dz) < 1e-9 or not math.isfinite(z):
        return None
    s = (z - float(origin[2])) / dz
    if s <= 0.0:
        return None
    return (float(origin[0]) + s * float(direction[0]), float(origin[1]) + s * float(direction[1]), float(z))


def mission_from_file(path: str) -> Mission:
    """The mission file at ``path`` (TOML, ``core.mission``); ``ParameterError`` (one line) if unusable."""
    p = Path(path).expanduser()
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"cannot read mission file {path}: {exc}") from None
    return parse_mission(text, p.stem)


class HoldButton:
    """A hold-to-confirm button and its progress bar: ``on_fire()`` once it was held ``hold_s``."""

    def __init__(
        self,
        server: viser.ViserServer,
        label: str,
        color: Any,
        hint: str,
        on_fire: Callable[[], None],
        gate: OperatorGate,
        hold_s: float = HOLD_SECONDS,
    ) -> None:
        self._fire, self._hold_s = on_fire, hold_s
        self._lock = threading.Lock()
        self._state = HoldState()
        self.fired = 0
        self.button = server.gui.add_button(f"{label} (hold {hold_s:g} s)", color=color, hint=hint)
        self.progress = server.gui.add_progress_bar(0.0, color=color, visible=False)
        self.button.on_hold(gate.guard(label.lower(), self._held), callback_hz=HOLD_HZ)

    def _held(self, _event: Any = None) -> None:
        with self._lock:
            self._state, progress, fire = hold_step(self._state, time.monotonic(), self._hold_s)
        self.progress.visible = True
        self.progress.value = 100.0 * progress
        if fire:
            self.fired += 1
            self._fire()

    def render(self) -> None:
        with self._lock:
            released = hold_released(self._state, time.monotonic())
            if released:
                self._state = HoldState()
        if released:
            self.progress.value = 0.0
            self.progress.visible = False


def legs_html(v: SessionView) -> str:
    """The legs in force, the one flown marked, with the phase (mode) and the leg's time."""
    if not v.legs and not v.mission:
        return '<div class="sf-note" data-testid="mission">No mission: Go to or a Step test gives legs.</div>'
    rows = []
    for i, p in enumerate(v.legs, start=1):
        now = i == v.leg
        mark = "&#9654; " if now else ""
        style = ' style="color:#4ade80;font-weight:600"' if now else ""
        rows.append(
            f'<div data-testid="mission-leg" data-leg="{i}" data-current="{int(now)}"{style}>{mark}leg {i}: '
            f"({num(p[0], 2)}, {num(p[1], 2)}, {num(p[2], 2)}) m</div>"
        )
    progress = f"leg {v.leg} for {v.leg_elapsed:.1f} s" if v.leg > 0 else "no leg flown"
    return (
        f'<div class="sf-status" data-testid="mission" data-mode="{html.escape(v.mode)}" data-leg="{v.leg}">'
        f"<b>{html.escape(v.mission or 'legs')}</b> &middot; {html.escape(v.mode)} &middot; {progress}"
        f"{''.join(rows)}</div>"
    )


class MissionPanel:
    """The Mission folder of the Flight tab (see the module docstring)."""

    def __init__(self, server: viser.ViserServer, operator: Operator, gate: OperatorGate, refused: Refused):
        self._op, self._gate, self._refused = operator, gate, refused
        self._view: SessionView | None = None
        self._armed: set[int] = set()
        self._lock = threading.Lock()
        gui = server.gui
        with gui.add_folder("Mission", expand_by_default=True):
            self.html = gui.add_html(legs_html_empty())
            self.takeoff = HoldButton(
                server, "Take off", "green", "a mission on the floor: take off and lift the payload",
                operator.takeoff, gate,
            )  # fmt: skip
            self.setdown = HoldButton(
                server, "Set down and land", "orange", "end the legs: set the payload down, move off it, land",
                operator.setdown, gate,
            )  # fmt: skip
            self.go_target = gui.add_vector3(
                "Go to (m)", (0.0, 0.0, -1.7), step=0.05, hint="x, y, z world frame"
            )
            self.go = gui.add_button(
                "Go", icon=viser.Icon.ARROW_RIGHT, hint="fly there at 0.5 m/s, hold there"
            )
            self.pick = gui.add_button(
                "Pick in scene", color="gray", icon=viser.Icon.CLICK,
                hint="then click in the 3D view: go to that point at the vehicle's height",
            )  # fmt: skip
        self.go.on_click(gate.guard("go to", self._go))
        self.pick.on_click(gate.guard("pick go-to point", self._arm))
        server.scene.on_click()(self._clicked)

    def _go(self, _event: viser.GuiEvent[Any]) -> None:
        x, y, z = self.go_target.value
        self._op.go_to((float(x), float(y), float(z)))

    def _arm(self, event: viser.GuiEvent[Any]) -> None:
        if event.client is None or event.client_id is None:
            return
        with self._lock:
            self._armed.add(event.client_id)
        event.client.add_notification("Go to", "click the point in the 3D view", auto_close_seconds=4.0)

    def _clicked(self, event: Any) -> None:
        """A click in the 3D scene (viser's ``SceneClickEvent``): the armed operator's *Go to*."""
        with self._lock:
            if event.client_id not in self._armed:
                return
            self._armed.discard(event.client_id)
        if not self._gate.allows(event.client_id):
            self._gate.refuse(event.client_id, "go to (scene click)")
            return
        v = self._view
        height = v.q[2] if v is not None else math.nan
        point = ray_at_height(event.ray_origin, event.ray_direction, height)
        if point is None:
            self._refused("refused: the click does not meet the vehicle's height", event.client)
            return
        self.go_target.value = point
        self._op.go_to(point)

    def render(self, v: SessionView) -> None:
        self._view = v
        self.html.content = legs_html(v)
        self.takeoff.render()
        self.setdown.render()
        flying = v.phase == "flying"
        self.go.disabled = self.pick.disabled = not flying


def legs_html_empty() -> str:
    return '<div class="sf-note" data-testid="mission">&hellip;</div>'


def _axis_of(result: Mapping[str, Any], previous: Sequence[float] | None) -> str:
    """The axis a leg stepped along: the largest change of target from the previous leg's (x for the first)."""
    target = result.get("target")
    if previous is None or not target:
        return "x"
    d = [abs(float(target[i]) - float(previous[i])) for i in range(3)]
    return AXES[d.index(max(d))]


def results_html(results: Sequence[Mapping[str, Any]]) -> str:
    """Each finished leg's ``T_a`` per axis (s; ``--``: not settled) beside the gains that flew it."""
    if not results:
        return '<div class="sf-note" data-testid="leg-results">No leg finished yet.</div>'
    rows, previous = [], None
    for r in results:
        axis = _axis_of(r, previous)
        previous = r.get("target")
        axes = r.get("axes", {})
        ta = {a: (axes.get(a) or {}).get("T_a") for a in AXES}
        cells = "".join(f"<td>{'&ndash;' if ta[a] is None else f'{ta[a]:.2f}'}</td>" for a in AXES)
        g = r.get("gains", {})
        names = (f"k_p{axis}", f"k_d{axis}", *(("k_dgx", "k_dgy") if axis != "z" else ()))
        gains = " ".join(f"{n}={num(g[n], 3)}" for n in names if n in g)
        attrs = " ".join(f'data-ta-{a}="{"" if ta[a] is None else f"{ta[a]:.4f}"}"' for a in AXES)
        rows.append(
            f'<tr data-testid="leg-result" data-leg="{int(r["leg"])}" data-axis="{axis}" {attrs}>'
            f'<td>{int(r["leg"])}</td>{cells}<td style="font-size:11px">{html.escape(gains)}</td></tr>'
        )
    return (
        '<table class="sf-table" data-testid="leg-results"><tr><th>leg</th><th>T_a x</th><th>T_a y</th>'
        f"<th>T_a z</th><th>gains</th></tr>{''.join(rows)}</table>"
    )


class StepTestPanel:
    """*Step test* in the Gains tab: axis, step (m), hold (s), Run; the finished legs' metrics below."""

    def __init__(self, server: viser.ViserServer, operator: Operator, gate: OperatorGate) -> None:
        gui = server.gui
        with gui.add_folder("Step test", expand_by_default=True):
            gui.add_html(
                '<div class="sf-note">The target steps along the axis, is held, then steps back: two legs, '
                "each a step response, its T_a shown beside the gains that flew it.</div>"
            )
            self.axis = gui.add_dropdown("Step axis", AXES, initial_value="x")
            self.step = gui.add_number("Step (m)", 0.3, min=-2.0, max=2.0, step=0.05)
            self.hold = gui.add_number("Hold (s)", 6.0, min=0.5, max=120.0, step=0.5)
            self.run = gui.add_button("Run step test", icon=viser.Icon.PLAYER_PLAY)
            self.results = gui.add_html(results_html(()))
        self.run.on_click(
            gate.guard(
                "step test",
                lambda e: operator.step_test(self.axis.value, float(self.step.value), float(self.hold.value)),
            )
        )
        self._shown: tuple[int, int] = (-1, -1)

    def render(self, v: SessionView) -> None:
        self.run.disabled = v.phase != "flying"
        key = (v.flight, len(v.leg_results))
        if key != self._shown:
            self._shown = key
            self.results.content = results_html(v.leg_results)


class MissionFile:
    """*Mission file* and *Load mission file* (beside *Load gains file*): the next flight flies it. The path
    field is shared; a viewer's edit is put back (a viewer cannot choose the file an operator loads)."""

    def __init__(self, server: viser.ViserServer, operator: Operator, gate: OperatorGate, refused: Refused):
        gui = server.gui
        self.path = gui.add_text("Mission file", initial_value="", hint="a TOML mission file ([[leg]] ...)")
        self.load = gui.add_button("Load mission file", icon=viser.Icon.FILE_IMPORT, color="gray")
        self._typed = ""

        def typed(_e: Any) -> None:
            self._typed = self.path.value

        def back() -> None:
            self.path.value = self._typed

        def load(event: viser.GuiEvent[Any]) -> None:
            try:
                operator.load_mission(mission_from_file(self._typed.strip()))
            except ParameterError as exc:
                refused(f"refused: {exc}", event.client)

        self.path.on_update(gate.guard("mission file path", typed, undo=back))
        self.load.on_click(gate.guard("load mission file", load))
