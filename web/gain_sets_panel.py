"""Gain sets, the history of gain changes and *Suggest gains*, in the Gains tab.

* **Gain sets** (``SessionView.gain_sets``: paper, tuned, each loaded file, last good, A, B): a dropdown and
  *Switch to this set* (``Operator.apply_gain_set``: through the station's guard, like any change), *Store as
  A* / *Store as B* (the gains in force), and which set the gains in force are.
* **History** (``SessionView.gain_history``): each change, newest first: when it was in force (s, flight
  time), where it came from, what became of it, the gains it changed, the legs flown under it and their
  adjusting times ``T_a`` (s).
* **Suggest gains** (``Operator.suggest_gains``): runs in the background in the station on the last recorded
  flight (or while hovering); its progress bar, then what it proposes and the predicted metrics of the
  current and the suggested gains; *Apply suggested* (``Operator.apply_suggested``) goes through the guard.

Every control is an operator action (``gate.guard``); the set chosen in the dropdown is shared by every
browser, so a viewer's choice is put back.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping
from typing import Any

import viser

from core.gain_sets import PAPER, STORABLE, GainChange, GainHistory, GainSets, Suggestion
from core.params import as_dict
from web.operator_gate import OperatorGate
from web.ports import Operator, SessionView
from web.style import num

#: Rows of the history table (the newest).
HISTORY_ROWS = 8
AXES = ("x", "y", "z")


def _same(a: Mapping[str, float], b: Mapping[str, float]) -> bool:
    return all(math.isclose(float(a[k]), float(b.get(k, math.nan)), rel_tol=1e-12, abs_tol=1e-12) for k in a)


def in_force_names(sets: GainSets, gains: Mapping[str, float]) -> list[str]:
    """The sets equal to ``gains`` (the gains in force)."""
    return [name for name, values in sets.sets.items() if values and _same(values, gains)]


def sets_html(sets: GainSets, gains: Mapping[str, float]) -> str:
    names = in_force_names(sets, gains)
    now = ", ".join(html.escape(n) for n in names) if names else "none of the sets (changed since)"
    return (
        f'<div class="sf-note" data-testid="gain-sets" data-in-force="{html.escape(",".join(names))}">'
        f"In force: <b>{now}</b>. Switching goes through the guard like any change.</div>"
    )


def _diff(before: Mapping[str, float] | None, after: Mapping[str, float]) -> str:
    if before is None:
        return "start"
    changed = [f"{k} {before[k]:.4g}&rarr;{float(v):.4g}" for k, v in after.items()
               if k in before and not math.isclose(float(before[k]), float(v), rel_tol=1e-12, abs_tol=1e-12)]  # fmt: skip
    return ", ".join(changed) if changed else "no change"


def _legs(change: GainChange) -> str:
    if not change.legs:
        return "&ndash;"
    parts = []
    for leg in change.legs:
        m = change.metrics.get(leg)
        ta = m.get("T_a") if isinstance(m, Mapping) else None
        if isinstance(ta, Mapping):
            cells = " ".join(
                f"{a} {num(ta.get(a), 2)}"
                for a in AXES
                if a in ta  # type: ignore[arg-type]
            )
            parts.append(f"{leg}: T_a {cells}")
        else:
            parts.append(str(leg))
    return "<br>".join(parts)


def _t(v: float) -> str:
    return num(v, 1) if math.isfinite(v) else "&ndash;"


def _span(c: GainChange) -> str:
    start = _t(c.t_start) if math.isfinite(c.t_start) else "start"
    return f"{start}&ndash;{_t(c.t_end) if math.isfinite(c.t_end) else 'now'}"


def history_html(history: GainHistory, rows: int = HISTORY_ROWS) -> str:
    """The newest ``rows`` changes: in force from, to (s), source, outcome, what changed, legs and T_a."""
    changes = history.changes
    if not changes:
        return '<div class="sf-note" data-testid="gain-history">No gain change yet.</div>'
    out = []
    first = max(0, len(changes) - rows)
    for i in range(len(changes) - 1, first - 1, -1):
        c = changes[i]
        before = changes[i - 1].gains if i > 0 else None
        bad = c.outcome in ("refused", "reverted")
        outcome = f'<span style="color:#e5484d">{c.outcome}</span>' if bad else html.escape(c.outcome)
        out.append(
            f'<tr data-testid="gain-history-row" data-source="{html.escape(c.source)}" '
            f'data-outcome="{html.escape(c.outcome)}" data-legs="{",".join(str(n) for n in c.legs)}">'
            f"<td>{_span(c)}</td>"
            f'<td style="text-align:left">{html.escape(c.source)}</td><td>{outcome}</td>'
            f'<td style="text-align:left;font-size:10.5px">{_diff(before, c.gains)}</td>'
            f'<td style="text-align:left;font-size:10.5px">{_legs(c)}</td></tr>'
        )
    more = f'<div class="sf-note">{first} older not shown</div>' if first else ""
    return (
        '<table class="sf-table" data-testid="gain-history"><thead><tr><th>in force (s)</th>'
        '<th style="text-align:left">source</th><th>outcome</th><th style="text-align:left">changed</th>'
        f'<th style="text-align:left">legs flown</th></tr></thead><tbody>{"".join(out)}</tbody></table>{more}'
    )


def _value(v: object) -> str:
    if isinstance(v, bool) or v is None:
        return html.escape(str(v)) if v is not None else "&ndash;"
    if isinstance(v, int | float):
        return num(float(v), 3)
    if isinstance(v, Mapping):
        return " ".join(f"{html.escape(str(k))} {_value(x)}" for k, x in v.items())
    return html.escape(str(v))


def suggestion_html(s: Suggestion | None, gains: Mapping[str, float]) -> str:
    """The state of the last *Suggest gains*, what it proposes against the gains in force, and the predicted
    metrics of the current and the suggested gains."""
    if s is None:
        return (
            '<div class="sf-note" data-testid="suggestion" data-state="">After a flight, or while hovering, '
            "<i>Suggest gains</i> identifies the plant from the flight and tunes the gains on it in the "
            "background; <i>Apply suggested</i> then goes through the guard.</div>"
        )
    state = html.escape(s.state)
    cls = "sf-msg bad" if s.state == "failed" else "sf-msg"
    text = f'<div class="{cls}">{html.escape(s.message or s.state)}</div>'
    if s.state == "running":
        return f'<div data-testid="suggestion" data-state="{state}">{text}</div>'
    body = ""
    if s.gains is not None:
        body += f'<div class="sf-note">proposes: {_diff(gains, s.gains)}</div>'
    cur, new = s.predicted.get("current", {}), s.predicted.get("suggested", {})
    keys = list(dict.fromkeys([*cur, *new]))
    if keys:
        rows = "".join(
            f'<tr data-metric="{html.escape(str(k))}"><td>{html.escape(str(k))}</td>'
            f"<td>{_value(cur.get(k))}</td><td>{_value(new.get(k))}</td></tr>"
            for k in keys
        )
        body += (
            '<table class="sf-table"><thead><tr><th>predicted</th><th>current</th><th>suggested</th></tr>'
            f"</thead><tbody>{rows}</tbody></table>"
        )
    if s.folder:
        body += f'<div class="sf-note">written to {html.escape(s.folder)}</div>'
    return f'<div data-testid="suggestion" data-state="{state}">{text}{body}</div>'


def can_suggest(v: SessionView) -> bool:
    """A flight to learn from: one recorded (and not flying now), or hovering (tracking) now."""
    if v.phase == "flying":
        return v.mode == "track"
    return v.last is not None


class GainSetsPanel:
    """The *Gain sets* and *Suggest gains* folders (the module docstring), in the current GUI container."""

    def __init__(self, server: viser.ViserServer, operator: Operator, gate: OperatorGate) -> None:
        gui = server.gui
        self._op = operator
        self._names: tuple[str, ...] = ()
        self._chosen: str = PAPER
        self._shown: dict[str, object] = {}
        with gui.add_folder("Gain sets", expand_by_default=True):
            self.in_force = gui.add_html(sets_html(GainSets({}), {}))
            first: list[str] = [PAPER]
            self.choice = gui.add_dropdown(
                "Gain set",
                tuple(first),
                initial_value=first[0],
                hint="paper, tuned, loaded files, last good, A, B",
            )
            self.switch = gui.add_button(
                "Switch to this set", icon=viser.Icon.SWITCH_HORIZONTAL, hint="through the guard"
            )
            self.store: dict[str, viser.GuiButtonHandle] = {}
            for name in STORABLE:
                self.store[name] = gui.add_button(
                    f"Store as {name}", color="gray", icon=viser.Icon.DEVICE_FLOPPY,
                    hint=f"keep the gains in force as set {name}",
                )  # fmt: skip
            with gui.add_folder("History of changes", expand_by_default=True):
                self.history = gui.add_html(history_html(GainHistory()))
        with gui.add_folder("Suggest gains", expand_by_default=True):
            self.suggest = gui.add_button(
                "Suggest gains", icon=viser.Icon.WAND, hint="identify the plant from the flight, tune on it"
            )
            self.progress = gui.add_progress_bar(0.0, visible=False, animated=True)
            self.result = gui.add_html(suggestion_html(None, {}))
            self.apply = gui.add_button(
                "Apply suggested", icon=viser.Icon.CHECK, disabled=True, hint="through the guard"
            )
        self.choice.on_update(gate.guard("choose gain set", self._choose, undo=self._choice_back))
        self.switch.on_click(gate.guard("switch gain set", lambda e: operator.apply_gain_set(self._chosen)))
        for name, button in self.store.items():
            button.on_click(gate.guard(f"store gain set {name}", self._storer(name)))
        self.suggest.on_click(gate.guard("suggest gains", lambda e: operator.suggest_gains()))
        self.apply.on_click(gate.guard("apply suggested gains", lambda e: operator.apply_suggested()))

    def _storer(self, name: str) -> Any:
        return lambda _e: self._op.store_gain_set(name)

    def _choose(self, _event: viser.GuiEvent[Any]) -> None:
        self._chosen = str(self.choice.value)

    def _choice_back(self) -> None:
        self.choice.value = self._chosen

    def _set(self, key: str, handle: Any, content: str) -> None:
        if self._shown.get(key) != content:
            self._shown[key] = content
            handle.content = content

    def render(self, v: SessionView) -> None:
        gains = as_dict(v.gains)
        sets = v.gain_sets
        names = tuple(sets.names())
        if names and names != self._names:
            self._names = names
            self.choice.options = names
            if self._chosen not in names:
                self._chosen = names[0]
            self.choice.value = self._chosen
        self._set("sets", self.in_force, sets_html(sets, gains))
        self.switch.disabled = not names
        self._set("history", self.history, history_html(v.gain_history))
        s = v.suggestion
        running = s is not None and s.state == "running"
        self.progress.visible = running
        if running and s is not None:
            self.progress.value = 100.0 * max(0.0, min(1.0, s.progress))
        self._set("suggestion", self.result, suggestion_html(s, gains))
        self.suggest.disabled = running or not can_suggest(v)
        self.apply.disabled = not (
            s is not None and s.state == "done" and s.gains is not None and not _same(s.gains, gains)
        )
