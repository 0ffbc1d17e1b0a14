"""Operator mode: everyone who opens the dashboard sees the flight; only operators may fly it.

``OperatorGate(required, token)`` holds the one piece of state the check needs: the ids of the viser
clients (browsers) that entered the right token, behind a lock, and the count of refused actions. With
``required=False`` (``serve`` on loopback without ``--operator-token``) every browser is an operator.

The check sits in the callback path, on the server, before anything reaches the ``Operator`` port: a
hidden or disabled button is not a lock (a browser can send any GUI message it likes). Every operator
control of every panel is registered through ``OperatorGate.guard``::

    button.on_click(gate.guard("start", lambda event: operator.start_flight()))
    slider.on_update(gate.guard("gain k_px", on_update, undo=put_the_slider_back))
    button.on_hold(gate.guard("kill", on_held), callback_hz=20.0)

``guard(action, callback, undo)`` returns a viser callback that calls ``callback(event)`` only when the
event's client is an operator. A refused event is counted, logged (``logging``, logger
``swingfree.operator``, one line with the client id and the action) and shown to that browser as a
notification; ``undo()`` then puts a shared widget back (viser has already copied a viewer's edit of a
shared slider or dropdown to every browser). Events without a client are the server's own value
assignments (a panel syncing to the loop): they never reach the callback. A panel that adds an operator
control (Land, fault injection, loading a gains file, ...) takes the gate and registers that control's
callback through ``guard``; nothing else is needed.

``OperatorLogin`` puts the ``Operator token`` field (per browser: a token typed in one browser is never
sent to another) and its ``Sign in`` button into each browser's page.
"""

from __future__ import annotations

import hmac
import ipaddress
import logging
import secrets
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser

from core.params import ParameterError

LOG = logging.getLogger("swingfree.operator")
TOKEN_LABEL = "Operator token"
#: Refusals of the same action by the same browser closer together than this (s) are counted but logged and
#: shown once (a viewer dragging a slider or holding KILL sends tens of events per second).
REPEAT_QUIET_S = 2.0

GuiCallback = Callable[[viser.GuiEvent[Any]], Any]


def new_token() -> str:
    """A fresh random operator token (URL-safe text, 256 bits)."""
    return secrets.token_urlsafe(32)


def read_token(path: Path) -> str:
    """The token held in ``path`` (surrounding whitespace stripped); ``ParameterError`` (one line) when the
    file cannot be read or holds nothing."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else type(exc).__name__
        raise ParameterError(f"--operator-token {path}: cannot read the token file ({reason})") from None
    token = text.strip()
    if not token:
        raise ParameterError(f"--operator-token {path}: the token file is empty")
    return token


def is_loopback(host: str) -> bool:
    """True if ``host`` only accepts connections from this machine (operator mode is on for any other host)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class OperatorGate:
    """Who may fly: the set of operator client ids (under a lock) and the refusal count.

    ``required``: operator mode is on; a client must ``authenticate`` with ``token`` first. Off: every
    client is an operator and ``token`` is not used.
    """

    def __init__(
        self, required: bool, token: str | None, clock: Callable[[], float] = time.monotonic
    ) -> None:
        if required and not token:
            raise ValueError("operator mode needs a non-empty token")
        self._required = required
        self._token = token.encode() if token else b""
        self._clock = clock
        self._lock = threading.Lock()
        self._operators: set[int] = set()
        self._refused = 0
        self._last_shown: dict[tuple[int | None, str], float] = {}

    @classmethod
    def open(cls) -> OperatorGate:
        """Every browser is an operator (loopback without a token file)."""
        return cls(required=False, token=None)

    @property
    def required(self) -> bool:
        return self._required

    @property
    def refused(self) -> int:
        """Operator actions and sign-ins refused so far."""
        with self._lock:
            return self._refused

    def allows(self, client_id: int | None) -> bool:
        """True if ``client_id`` may fly (always, when operator mode is off; never for no client)."""
        if client_id is None:
            return False
        if not self._required:
            return True
        with self._lock:
            return client_id in self._operators

    def authenticate(self, client_id: int, text: str) -> bool:
        """Make ``client_id`` an operator if ``text`` (whitespace stripped) is the token; a wrong token is
        refused, counted and logged (the text itself never is)."""
        ok = hmac.compare_digest(text.strip().encode(), self._token) if self._required else True
        with self._lock:
            if ok:
                self._operators.add(client_id)
            else:
                self._refused += 1
        if ok:
            LOG.info("swingfree operator: client %s signed in as operator", client_id)
        else:
            LOG.warning("swingfree operator: refused sign-in from client %s (wrong token)", client_id)
        return ok

    def forget(self, client_id: int) -> None:
        """``client_id`` disconnected (a reconnecting browser is a new client and signs in again)."""
        with self._lock:
            self._operators.discard(client_id)
            for key in [k for k in self._last_shown if k[0] == client_id]:
                del self._last_shown[key]

    def refuse(self, client_id: int | None, action: str) -> bool:
        """Count a refused ``action`` of ``client_id``; True if it should be logged and shown (not a repeat
        within ``REPEAT_QUIET_S``)."""
        now = self._clock()
        with self._lock:
            self._refused += 1
            last = self._last_shown.get((client_id, action))
            show = last is None or now - last >= REPEAT_QUIET_S
            if show:
                self._last_shown[(client_id, action)] = now
        if show:
            LOG.warning("swingfree operator: refused %s from client %s (not an operator)", action, client_id)
        return show

    def guard(self, action: str, callback: GuiCallback, undo: Callable[[], Any] | None = None) -> GuiCallback:
        """``callback`` behind the operator check: see the module docstring."""

        def guarded(event: viser.GuiEvent[Any]) -> Any:
            if event.client_id is None:  # the server's own assignment, not a browser
                return None
            if self.allows(event.client_id):
                return callback(event)
            if undo is not None:
                undo()
            if self.refuse(event.client_id, action) and event.client is not None:
                event.client.add_notification(
                    "Refused: viewers cannot fly",
                    f"{action}: enter the operator token (Operator panel) to fly",
                    color="red",
                    auto_close_seconds=6.0,
                )
            return None

        return guarded


def login_html(operator: bool) -> str:
    """The sign-in state shown to one browser."""
    if operator:
        return '<div class="sf-msg" data-testid="operator-state" data-operator="yes">Operator: you can fly.</div>'
    return (
        '<div class="sf-note" data-testid="operator-state" data-operator="no">Viewer: you see the flight. '
        "Enter the operator token to fly it.</div>"
    )


def mask_css(uuid: str) -> str:
    """Draw the text input labelled by ``uuid`` as a password field (viser's text input has no such
    option): the row whose label is ``for=uuid`` shows discs."""
    return (
        f'<style>div:has(> div > p > label[for="{uuid}"]) input '
        "{ -webkit-text-security: disc; font-family: monospace; }</style>"
    )


class OperatorLogin:
    """The per-browser ``Operator`` folder: the ``Operator token`` field, ``Sign in`` and the sign-in
    state, added to each browser that connects (operator mode only); a disconnect forgets the client.
    ``order`` places the folder among the shared panel's controls."""

    def __init__(self, server: viser.ViserServer, gate: OperatorGate, order: float | None = None) -> None:
        self._gate = gate
        self._order = order
        if gate.required:
            server.on_client_connect(self._add)
            server.on_client_disconnect(self._remove)

    def _add(self, client: viser.ClientHandle) -> None:
        gui = client.gui
        with gui.add_folder("Operator", order=self._order, expand_by_default=True):
            state = gui.add_html(login_html(self._gate.allows(client.client_id)))
            field = gui.add_text(
                TOKEN_LABEL, "", hint="the token printed by serve, or held in its token file"
            )
            gui.add_html(mask_css(field._impl.uuid))  # viser has no public id of a handle
            sign_in = gui.add_button("Sign in", icon=viser.Icon.KEY, color="gray")

        @sign_in.on_click
        def _(event: viser.GuiEvent[Any]) -> None:
            ok = self._gate.authenticate(client.client_id, field.value)
            field.value = ""
            state.content = login_html(ok or self._gate.allows(client.client_id))
            if not ok:
                client.add_notification(
                    "Wrong operator token",
                    "refused (counted and logged)",
                    color="red",
                    auto_close_seconds=6.0,
                )

    def _remove(self, client: viser.ClientHandle) -> None:
        self._gate.forget(client.client_id)
