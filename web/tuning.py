"""The Gains and Plant panels: sliders from ``core.params`` metadata, live gain conditions, revert buttons.

A gain change takes effect at the next control tick (the loop reads its mailbox at the start of each tick)
and is recorded (the ``gain_*`` columns and a ``gain_change`` event of the flight log). The plant panel
changes the simulated plant while it flies, to test robustness; it is hidden for a real vehicle. Every
control is an operator action, registered through ``gate.guard`` (``web.operator_gate``).
"""

from __future__ import annotations

import dataclasses
import threading
import time
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import viser

from core.gain_sets import GainDecision
from core.params import Gains, ParameterError, PlantParams, as_dict, check_value, with_values
from web.conditions_view import ConditionsView
from web.gain_preview import GainPreviewView, decision_text
from web.gain_sets_panel import GainSetsPanel
from web.operator_gate import OperatorGate
from web.ports import Operator, SessionView
from web.sliders import ParameterSliders

GAIN_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Position", ("k_px", "k_py", "k_pz", "k_dx", "k_dy", "k_dz")),
    ("Swing", ("k_dgx", "k_dgy")),
    ("Barrier", ("kappa_x", "kappa_y", "kappa_z", "eps_x", "eps_y", "eps_z")),
    ("Adaptation", ("alpha", "mu_x", "mu_y", "mu_mp", "mu_z")),
)
#: How long (s) an *Apply* waits for the station's answer before it may be pressed again.
ANSWER_S = 15.0
PLANT_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Payload and cable", ("m_p", "l")),
    ("Drag", ("c_x", "c_y", "c_z", "c_gx", "c_gy")),
)
#: Slider travel of the plant parameters (the admissible ranges of ``PlantParams`` are far wider).
PLANT_TRAVEL: dict[str, tuple[float, float]] = {
    "m_p": (0.01, 1.0),
    "l": (0.2, 3.0),
    "c_x": (0.0, 3.0),
    "c_y": (0.0, 3.0),
    "c_z": (0.0, 3.0),
    "c_gx": (0.0, 0.5),
    "c_gy": (0.0, 0.5),
}


def gains_note(lqr: bool) -> str:
    """What a gain change does; with the LQR selected, that these gains do not act on it."""
    text = (
        '<div class="sf-note">A moved gain is previewed below; <b>Apply</b> asks the station for it (or tick '
        "<i>Apply as I drag</i>). The station's guard predicts every change and refuses one that diverges, "
        "trips a failsafe or is unstable; an applied one takes effect at the next control tick, is watched "
        "and is recorded in the flight log. Values outside a gain's safe range are refused.</div>"
    )
    if lqr:
        text += (
            '<div class="sf-msg bad">The LQR baseline is selected: it flies its own fixed state feedback K '
            "and ignores these gains (they are still recorded).</div>"
        )
    return text


def gains_from_file(path: str) -> dict[str, float]:
    """The ``[gains]`` table of the TOML file at ``path`` (``swingfree tune``'s ``tuned.toml``), every value
    checked against its safe range; ``ParameterError`` (one line) when the file or a value is not usable."""
    try:
        table = tomllib.loads(Path(path).expanduser().read_text()).get("gains")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ParameterError(f"cannot read gains file {path}: {exc}") from None
    if not isinstance(table, dict) or not table:
        raise ParameterError(f"{path} has no [gains] table")
    return {name: check_value(Gains, name, value) for name, value in table.items()}


@dataclass(frozen=True, slots=True)
class Asked:
    """A ``set_gains`` on its way to the station: the ``changes`` asked for, the last decision seen before
    (``after``: the station's answer has a larger ``seq``), when (``time.monotonic``, s) and by whom."""

    changes: dict[str, float]
    after: int
    at: float
    client: viser.ClientHandle | None


@dataclass(frozen=True, slots=True)
class Observed:
    """What the panel does after a look at the station (``GainEdits.observe``): the ``pending`` values (moved,
    not applied), the ``overlay`` the sliders show over the gains in force (pending and on their way),
    ``preview``/``apply``: changes to ask for now (None: nothing), ``told``: a refusal or revert to show
    (the line, the browser that asked for it), ``busy``: an *Apply* awaits its answer."""

    pending: dict[str, float]
    overlay: dict[str, float]
    preview: dict[str, float] | None
    apply: dict[str, float] | None
    told: tuple[str, viser.ClientHandle | None] | None
    busy: bool


class GainEdits:
    """The values the operator moved and what became of them (thread-safe: viser's callbacks move, the
    publisher observes). Moves are *pending* and previewed until *Apply* asks for them and the station's
    decision answers (or ``ANSWER_S`` passes). With *Apply as I drag* each move is asked for at once, one
    at a time: a move made while one is on its way waits for its answer and goes next (the latest only)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.pending: dict[str, float] = {}
        self.asked: Asked | None = None
        self._next: dict[str, float] = {}  # live moves waiting for the one on its way
        self._seen: tuple[int, str] = (0, "")
        self._previewed_at: int | None = None  # gains_seq when the pending values were last previewed
        self._gains_seq = 0

    def moved(self, changes: dict[str, float], live: bool) -> tuple[str, dict[str, float]] | None:
        """A slider moved: what to ask for now (``("preview" | "apply", changes)``), None: wait."""
        with self._lock:
            if not live:
                self.pending.update(changes)
                self._previewed_at = self._gains_seq
                return "preview", dict(self.pending)
            for name in changes:
                self.pending.pop(name, None)
            if self.asked is not None:
                self._next.update(changes)
                return None
            self.asked = Asked(dict(changes), self._seen[0], time.monotonic(), None)
            return "apply", dict(changes)

    def apply(self, client: viser.ClientHandle | None) -> dict[str, float] | None:
        """*Apply*: the pending values to ask for (None: nothing pending, or an answer is awaited)."""
        with self._lock:
            if not self.pending or self.asked is not None:
                return None
            self.asked = Asked(dict(self.pending), self._seen[0], time.monotonic(), client)
            return dict(self.pending)

    def discard(self) -> None:
        with self._lock:
            self.pending.clear()
            self._next.clear()

    def observe(self, v: SessionView) -> Observed:
        """Take the station's latest decision and gains into account (the publisher, each panel frame)."""
        d = v.gain_decision
        in_force = as_dict(v.gains)
        told = None
        with self._lock:
            self._gains_seq = v.gains_seq
            key = (d.seq, d.outcome) if d is not None else self._seen
            new = d is not None and key != self._seen
            self._seen = key
            asked = self.asked
            ours = (
                asked is not None
                and d is not None
                and d.seq > asked.after
                and dict(d.changes) == asked.changes
            )
            if new and d is not None and d.outcome in ("refused", "reverted"):
                told = (decision_text(d), asked.client if ours and asked is not None else None)
            done = asked is not None and (
                ours
                or all(in_force.get(k) == x for k, x in asked.changes.items())  # no-op, or applied
                or time.monotonic() - asked.at > ANSWER_S
            )
            if done and asked is not None:
                for name, value in asked.changes.items():
                    if self.pending.get(name) == value:
                        del self.pending[name]
                self.asked = asked = None
            for name in [n for n, x in self.pending.items() if in_force.get(n) == x]:
                del self.pending[name]  # nothing to change
            apply = None
            if self.asked is None and self._next:
                apply, self._next = self._next, {}
                self.asked = Asked(dict(apply), key[0], time.monotonic(), None)
            preview = None
            if self.pending and self._previewed_at != v.gains_seq:  # the gains in force changed
                self._previewed_at = v.gains_seq
                preview = dict(self.pending)
            overlay = {**(self.asked.changes if self.asked is not None else {}), **self._next, **self.pending}
            return Observed(dict(self.pending), overlay, preview, apply, told, self.asked is not None)


class GainsPanel:
    """The preview of a change and *Apply*, the gain sliders by group, "Revert to last good", "Paper
    defaults", *Load gains file*, the gain sets and *Suggest gains* (``web.gain_sets_panel``); the gain
    conditions (in their own ``ConditionsView``) are asked for the gains the sliders show.

    A slider or number box the operator moves is *pending*: it is previewed (``Operator.preview_gains``,
    all pending values together, again whenever the gains in force change) and stays where it was put until
    *Apply* (``Operator.set_gains`` with the pending values) is answered (``SessionView.gain_decision``) or
    *Discard* drops it. With *Apply as I drag* every move is asked for at once (still through the guard). A
    refused or reverted change is shown on the dashboard (``on_refused``), whatever its source."""

    def __init__(
        self,
        server: viser.ViserServer,
        operator: Operator,
        on_refused: Callable[[str, viser.ClientHandle | None], None],
        conditions: ConditionsView,
        gate: OperatorGate,
    ) -> None:
        gui = server.gui
        self._op, self._on_refused = operator, on_refused
        self.conditions = conditions
        conditions.add_summary()
        self.edits = GainEdits()
        self._judged: GainDecision | None = None  # the last decision that came with its prediction
        self._live = False
        self._lqr: bool | None = None
        self.note = gui.add_html(gains_note(lqr=False))
        self.preview = GainPreviewView(server)
        self.sliders = ParameterSliders(
            server, Gains, GAIN_GROUPS, self._moved, on_refused, gate=gate, action="gain"
        )
        # Apply, Discard and the switch sit between the preview and the sliders (created after the sliders,
        # whose callbacks they complete).
        top = self.sliders.folders[0].order
        self.apply = gui.add_button(
            "Apply", icon=viser.Icon.CHECK, disabled=True, order=top - 0.3,
            hint="ask the station for the previewed gains (its guard may still refuse them)",
        )  # fmt: skip
        self.discard = gui.add_button(
            "Discard", icon=viser.Icon.X, color="gray", disabled=True, order=top - 0.2,
            hint="drop the moved values: the sliders show the gains in force again",
        )  # fmt: skip
        self.live = gui.add_checkbox(
            "Apply as I drag", False, order=top - 0.1,
            hint="ask for every move at once; the guard still refuses unsafe values",
        )  # fmt: skip
        self.apply.on_click(gate.guard("apply gains", self._apply))
        self.discard.on_click(gate.guard("discard gains", lambda e: self._discard()))
        self.live.on_update(gate.guard("apply as I drag", self._live_set, undo=self._live_back))
        self.revert = gui.add_button(
            "Revert to last good",
            icon=viser.Icon.ARROW_BACK_UP,
            hint="the gains the last flight started with",
        )
        self.defaults = gui.add_button("Paper defaults", icon=viser.Icon.BOOK, color="gray")
        self.revert.on_click(gate.guard("revert gains", lambda e: operator.revert_gains()))
        self.defaults.on_click(gate.guard("paper default gains", lambda e: operator.default_gains()))
        self.gains_path = gui.add_text(
            "Gains file", initial_value="", hint="a TOML file with a [gains] table"
        )
        self.load = gui.add_button("Load gains file", icon=viser.Icon.FILE_IMPORT, color="gray")
        # The field is shared by every browser: Load reads the path an operator typed, and a viewer's edit
        # is put back, so that a viewer cannot choose the file an operator loads.
        self._gains_path = ""
        self.gains_path.on_update(gate.guard("gains file path", self._path_typed, undo=self._path_back))
        self.load.on_click(gate.guard("load gains file", lambda e: self._load(e.client)))
        self.sets = GainSetsPanel(server, operator, gate)

    # ------------------------------------------------------------------------------------------------
    # viser's callback threads: only post to the operator.
    def _moved(self, changes: dict[str, float]) -> None:
        """A slider or number box moved (its value checked against its range by ``ParameterSliders``)."""
        ask = self.edits.moved(changes, self._live)
        if ask is not None:
            self._ask(*ask)

    def _ask(self, what: str, changes: dict[str, float]) -> None:
        if what == "preview":
            self._op.preview_gains(changes)
        else:
            self._op.set_gains(changes, source="dashboard")

    def _apply(self, event: viser.GuiEvent[Any]) -> None:
        changes = self.edits.apply(event.client)
        if changes is not None:
            self._op.set_gains(changes, source="dashboard")

    def _discard(self) -> None:
        self.edits.discard()

    def _live_set(self, _event: viser.GuiEvent[Any]) -> None:
        self._live = bool(self.live.value)

    def _live_back(self) -> None:
        self.live.value = self._live

    def _load(self, client: viser.ClientHandle | None) -> None:
        path = self._gains_path.strip()
        try:
            changes = gains_from_file(path)
        except ParameterError as exc:
            self._on_refused(f"refused: {exc}", client)
            return
        self._op.set_gains(changes, source=f"file:{Path(path).stem}")

    def _path_typed(self, _event: viser.GuiEvent[Any]) -> None:
        self._gains_path = self.gains_path.value

    def _path_back(self) -> None:
        self.gains_path.value = self._gains_path

    # ------------------------------------------------------------------------------------------------
    # The publisher thread.
    def render(self, v: SessionView) -> None:
        lqr = v.controller == "lqr"
        if lqr != self._lqr:
            self._lqr = lqr
            self.note.content = gains_note(lqr)
        seen = self.edits.observe(v)
        if seen.preview is not None:
            self._ask("preview", seen.preview)
        if seen.apply is not None:
            self._ask("apply", seen.apply)
        if seen.told is not None:
            self._on_refused(*seen.told)
        try:
            shown = with_values(v.gains, dict[str, object](seen.overlay)) if seen.overlay else v.gains
        except ParameterError:
            shown = v.gains
        self.sliders.sync(shown)
        self.preview.render(v.gain_preview, seen.pending, self._judgement(v.gain_decision))
        self.apply.disabled = not seen.pending or seen.busy
        self.discard.disabled = not seen.pending
        self.revert.disabled = v.gains == v.start_gains
        self.defaults.disabled = v.gains == Gains()
        self.conditions.request(shown, v.plant, v.initial_error)
        self.sets.render(v)

    def _judgement(self, d: GainDecision | None) -> GainDecision | None:
        """``d`` with the prediction it was judged on (a revert or a confirmation carries none: it is the
        applied decision's, of the same ``seq``)."""
        if d is None or d.prediction is not None:
            self._judged = d
            return d
        j = self._judged
        if j is not None and j.seq == d.seq:
            return dataclasses.replace(d, prediction=j.prediction)
        return d

    def close(self) -> None:
        self.conditions.close()


#: The fault buttons of the Plant tab: label, ``Operator.inject_fault`` kind, value (s, m or s).
FAULT_BUTTONS: tuple[tuple[str, str, float], ...] = (
    ("Lose mocap for 2 s", "mocap_loss", 2.0),
    ("Lose the payload marker for 2 s", "payload_loss", 2.0),
    ("Mocap noise 5 mm", "mocap_noise", 0.005),
    ("Mocap latency 30 ms", "mocap_latency", 0.03),
    ("Clear noise and latency", "clear", 0.0),
)


def _injector(operator: Operator, kind: str, value: float) -> Callable[[Any], None]:
    def inject(_event: Any) -> None:
        if kind == "clear":
            operator.inject_fault("mocap_noise", 0.0)
            operator.inject_fault("mocap_latency", 0.0)
        else:
            operator.inject_fault(kind, value)

    return inject


class PlantPanel:
    """Payload mass, cable length and drag of the simulated plant, applied live."""

    def __init__(
        self,
        server: viser.ViserServer,
        operator: Operator,
        on_refused: Callable[[str, viser.ClientHandle | None], None],
        gate: OperatorGate,
    ) -> None:
        self.note = server.gui.add_html(
            '<div class="sf-note">Simulated plant only. Changes apply at the next tick, also in flight: the '
            "controller is not told (robustness test); the log records the true payload mass.</div>"
        )
        self.sliders = ParameterSliders(
            server, PlantParams, PLANT_GROUPS, operator.set_plant, on_refused, ui_range=PLANT_TRAVEL,
            gate=gate, action="plant",
        )  # fmt: skip
        self.faults: dict[str, viser.GuiButtonHandle] = {}
        with server.gui.add_folder("Inject a fault (while flying)", expand_by_default=False):
            for label, kind, value in FAULT_BUTTONS:
                button = server.gui.add_button(label, color="gray")
                button.on_click(gate.guard(f"inject {kind}", _injector(operator, kind, value)))
                self.faults[label] = button

    def render(self, v: SessionView) -> None:
        if v.plant is None:
            self.note.content = '<div class="sf-note">No simulated plant: flying a real vehicle.</div>'
            for folder in self.sliders.folders:
                folder.visible = False
            return
        self.sliders.sync(v.plant)
