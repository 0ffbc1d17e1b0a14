"""Sliders (each with its number box) for the fields of ``Gains`` or ``PlantParams``, from their metadata.

Ranges, units and descriptions come from the dataclass field metadata of ``core.params``. A value the
operator enters is checked with ``core.params.check_value`` in the callback: one outside the safe range is
refused with the check's own message and the slider goes back to the value in force; one inside is handed to
``submit`` (the session's mailbox). Every slider's callback goes through ``gate.guard`` (``web.operator_gate``):
a viewer's move is refused and the slider put back. ``sync`` brings the sliders to the values the loop
reports, except a slider whose change is still on its way to the loop.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import viser

from core.params import ParameterError, check_value, field_meta
from web.operator_gate import OperatorGate

#: How long (s) a submitted value is trusted over what the loop reports, before the loop's value wins.
PENDING_SECONDS = 1.5


def slider_step(default: float, hi: float) -> float:
    """Two significant digits below the default value (a fine keyboard step), never coarser than hi/1000."""
    ref = abs(default) if default != 0.0 else hi / 100.0
    step = 10.0 ** (math.floor(math.log10(ref)) - 2)
    return float(min(step, 10.0 ** math.floor(math.log10(hi / 1000.0))) if hi > 0 else step)


def label_for(name: str, unit: str) -> str:
    """Slider label: the docs/interfaces.md name, then its unit (dimensionless gains get none)."""
    return name if unit in ("", "1") else f"{name} ({unit})"


class ParameterSliders:
    """One slider per field ``names`` of ``cls``, grouped in folders, in the current GUI container.

    ``ui_range`` narrows the slider travel of some fields (``{name: (lo, hi)}``) where the admissible range
    is far wider than useful (the plant); values are still checked against the admissible range.
    ``on_refused(message, client)`` tells the operator why a value was refused. ``gate`` lets only operators
    move a slider (the refused action is named ``f"{action} {field}"``).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        cls: type,
        groups: Sequence[tuple[str, Sequence[str]]],
        submit: Callable[[dict[str, float]], None],
        on_refused: Callable[[str, viser.ClientHandle | None], None],
        ui_range: Mapping[str, tuple[float, float]] | None = None,
        expand: bool = True,
        *,
        gate: OperatorGate,
        action: str,
    ) -> None:
        self.cls = cls
        self._submit = submit
        self._on_refused = on_refused
        self.handles: dict[str, viser.GuiSliderHandle[float]] = {}
        self.folders: list[viser.GuiFolderHandle] = []
        self._ours: dict[str, float] = {}
        self._current: dict[str, float] = {}
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        guard = gate.guard
        for title, names in groups:
            with server.gui.add_folder(title, expand_by_default=expand) as folder:
                self.folders.append(folder)
                for name in names:
                    meta = field_meta(cls, name)
                    lo, hi = (ui_range or {}).get(name, (float(meta["min"]), float(meta["max"])))
                    default = float(defaults[name])  # type: ignore[arg-type]
                    step = slider_step(default, hi)
                    bracket = "(" if meta["min_open"] else "["
                    hint = (
                        f"{meta['doc']}; {meta['unit']}; safe range {bracket}{meta['min']:g}, {meta['max']:g}]; "
                        f"paper/default value {default:g}"
                    )
                    handle = server.gui.add_slider(
                        label_for(name, meta["unit"]),
                        min=lo,
                        max=hi,
                        step=step,
                        initial_value=default,
                        hint=hint,
                    )
                    handle.on_update(guard(f"{action} {name}", self._callback(name), undo=self._undo(name)))
                    self.handles[name] = handle
                    self._current[name] = default

    def _callback(self, name: str) -> Callable[[viser.GuiEvent[Any]], None]:
        def on_update(event: viser.GuiEvent[Any]) -> None:
            if event.client is None:  # our own sync, not the operator
                return
            handle = self.handles[name]
            value = float(handle.value)
            try:
                check_value(self.cls, name, value)
            except ParameterError as exc:
                self._set(name, self._current[name])
                self._on_refused(f"refused: {exc}", event.client)
                return
            self._submit({name: value})

        return on_update

    def _undo(self, name: str) -> Callable[[], None]:
        return lambda: self._set(name, self._current[name])

    def _set(self, name: str, value: float) -> None:
        """Move a slider ourselves (not the operator), remembering when."""
        handle = self.handles[name]
        lo, hi = handle.min, handle.max
        if not lo <= value <= hi:  # outside the slider's travel (a narrowed range): widen it rather than lie
            handle.min, handle.max = min(lo, value), max(hi, value)
        handle.value = value
        self._ours[name] = handle.update_timestamp

    def sync(self, values: Any, disabled: bool = False) -> None:
        """Show ``values`` (a ``Gains`` or ``PlantParams``) on the sliders; ``disabled`` greys them out.

        A slider an operator moved in the last ``PENDING_SECONDS`` s is left alone: its value is on its way
        to the loop (or was refused there, and is put back once that time has passed).
        """
        now = time.time()
        for name, handle in self.handles.items():
            v = float(getattr(values, name))
            self._current[name] = v
            if handle.value != v:
                touched = handle.update_timestamp
                by_operator = touched != self._ours.get(name)
                if not (by_operator and now - touched < PENDING_SECONDS):
                    self._set(name, v)
            if handle.disabled != disabled:
                handle.disabled = disabled
