"""The Gains and Plant panels: sliders from ``core.params`` metadata, live gain conditions, revert buttons.

A gain change takes effect at the next control tick (the loop reads its mailbox at the start of each tick)
and is recorded (the ``gain_*`` columns and a ``gain_change`` event of the flight log). The plant panel
changes the simulated plant while it flies, to test robustness; it is hidden for a real vehicle. Every
control is an operator action, registered through ``gate.guard`` (``web.operator_gate``).
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser

from core.params import Gains, ParameterError, PlantParams, check_value
from web.conditions_view import ConditionsView
from web.operator_gate import OperatorGate
from web.ports import Operator, SessionView
from web.sliders import ParameterSliders

GAIN_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Position", ("k_px", "k_py", "k_pz", "k_dx", "k_dy", "k_dz")),
    ("Swing", ("k_dgx", "k_dgy")),
    ("Barrier", ("kappa_x", "kappa_y", "kappa_z", "eps_x", "eps_y", "eps_z")),
    ("Adaptation", ("alpha", "mu_x", "mu_y", "mu_mp", "mu_z")),
)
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
        '<div class="sf-note">A change takes effect at the next control tick and is recorded in the flight '
        "log. Values outside a gain's safe range are refused.</div>"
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


class GainsPanel:
    """Gain sliders by group, "Revert to last good", "Paper defaults"; the gain conditions (shown in their
    own ``ConditionsView``, beside the sliders) are asked for whenever the gains change."""

    def __init__(
        self,
        server: viser.ViserServer,
        operator: Operator,
        on_refused: Callable[[str, viser.ClientHandle | None], None],
        conditions: ConditionsView,
        gate: OperatorGate,
    ) -> None:
        gui = server.gui
        self.conditions = conditions
        conditions.add_summary()
        self._lqr: bool | None = None
        self.note = gui.add_html(gains_note(lqr=False))
        self.revert = gui.add_button(
            "Revert to last good",
            icon=viser.Icon.ARROW_BACK_UP,
            hint="the gains the last flight started with",
        )
        self.defaults = gui.add_button("Paper defaults", icon=viser.Icon.BOOK, color="gray")
        self.revert.on_click(gate.guard("revert gains", lambda e: operator.revert_gains()))
        self.defaults.on_click(gate.guard("paper default gains", lambda e: operator.default_gains()))
        self.sliders = ParameterSliders(
            server, Gains, GAIN_GROUPS, operator.set_gains, on_refused, gate=gate, action="gain"
        )
        self.gains_path = gui.add_text(
            "Gains file", initial_value="", hint="a TOML file with a [gains] table"
        )
        self.load = gui.add_button("Load gains file", icon=viser.Icon.FILE_IMPORT, color="gray")
        # The field is shared by every browser: Load reads the path an operator typed, and a viewer's edit
        # is put back, so that a viewer cannot choose the file an operator loads.
        self._gains_path = ""
        self.gains_path.on_update(gate.guard("gains file path", self._path_typed, undo=self._path_back))
        self.load.on_click(
            gate.guard("load gains file", lambda e: self._load(operator, on_refused, e.client))
        )

    def _load(
        self,
        operator: Operator,
        on_refused: Callable[[str, viser.ClientHandle | None], None],
        client: viser.ClientHandle | None,
    ) -> None:
        try:
            operator.set_gains(gains_from_file(self._gains_path.strip()))
        except ParameterError as exc:
            on_refused(f"refused: {exc}", client)

    def _path_typed(self, _event: viser.GuiEvent[Any]) -> None:
        self._gains_path = self.gains_path.value

    def _path_back(self) -> None:
        self.gains_path.value = self._gains_path

    def render(self, v: SessionView) -> None:
        lqr = v.controller == "lqr"
        if lqr != self._lqr:
            self._lqr = lqr
            self.note.content = gains_note(lqr)
        self.sliders.sync(v.gains)
        self.revert.disabled = v.gains == v.start_gains
        self.defaults.disabled = v.gains == Gains()
        self.conditions.request(v.gains, v.plant, v.initial_error)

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
