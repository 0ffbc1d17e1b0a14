"""The station's side of Foxglove live (issue 26; ``app.lab.foxglove_live``): what runs in the loop's thread
(``TickTap``), what ``fly`` asks of its station (``StationControls``), and who may act (the operator gate of
the Foxglove clients).

Units: SI, world frame z up; times in s.
"""

from __future__ import annotations

import collections
import contextlib
import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

from app.station.session_gains import check_barrier
from app.station.station import Station, StationTick
from core.params import ParameterError, with_values
from web.operator_gate import OperatorGate, is_loopback, new_token, read_token

#: The most ``state`` messages per second of the loop's clock.
STATE_HZ = 200.0
#: Decimated ticks kept for the publisher (a stalled publisher loses the oldest).
STATE_BACKLOG = 2048


def gate_id(client: int) -> int:
    """The ``OperatorGate`` id of Foxglove client ``client``: negative, apart from viser's client ids."""
    return -1 - client


class Controls(Protocol):
    """What Foxglove may ask of the station: ``web.ports.Operator`` (``serve``) or ``StationControls``."""

    def set_gains(self, changes: Mapping[str, float], source: str = ...) -> None: ...
    def kill(self) -> None: ...
    def land(self) -> None: ...
    def confirm(self) -> None: ...


class StationControls:
    """``Controls`` over the attached ``Station`` itself (``fly``): the requests post to its mailbox; a gain
    change is first checked against the overshoot barrier as the dashboard's (``check_barrier``)."""

    def __init__(self) -> None:
        self.station: Station | None = None

    def _station(self) -> Station:
        if self.station is None:
            raise ParameterError("the station has not started yet")
        return self.station

    def set_gains(self, changes: Mapping[str, float], source: str = "foxglove") -> None:
        station = self._station()
        latest = station.latest
        if latest is not None and math.isfinite(latest.mocap_age):
            check_barrier(with_values(latest.gains, dict(changes)), latest.meas.q, latest.target)
        station.set_gains(dict(changes), source)

    def kill(self) -> None:
        self._station().kill()

    def land(self) -> None:
        self._station().land()

    def confirm(self) -> None:
        self._station().confirm()


class TickTap:
    """The loop thread's side of the publisher (see the module docstring): ``latest`` and the decimated
    ticks."""

    def __init__(self, state_hz: float = STATE_HZ) -> None:
        self.latest: StationTick | None = None
        self._period = 1.0 / state_hz - 1e-6  # a control grid at exactly state_hz keeps every tick
        self._next = -math.inf
        self._ticks: collections.deque[StationTick] = collections.deque(maxlen=STATE_BACKLOG)

    def on_tick(self, tick: StationTick) -> None:
        """The loop's thread, after every tick: store it; keep it for ``state`` if its time has come."""
        self.latest = tick
        t = tick.cmd.t
        if t >= self._next or t < self._next - 1.0:  # (the station's clock went back: a new start)
            self._next = t + self._period
            self._ticks.append(tick)

    def drain(self) -> list[StationTick]:
        """The decimated ticks since the last call, oldest first (the publisher's thread)."""
        out: list[StationTick] = []
        pop = self._ticks.popleft
        with contextlib.suppress(IndexError):
            while True:
                out.append(pop())
        return out


def chain(first: Callable[[StationTick], None] | None, second: Callable[[StationTick], None]) -> Any:
    """``second`` after ``first`` (if any), as one ``on_tick``."""
    if first is None:
        return second

    def both(tick: StationTick) -> None:
        first(tick)
        second(tick)

    return both


def foxglove_gate(
    host: str, token_file: str | None = None, dashboard: OperatorGate | None = None
) -> tuple[OperatorGate, str | None]:
    """The operator rule of a Foxglove server on ``host``, and the token when it was generated here (to be
    printed): the dashboard's gate when it asks for a token; else the token in ``token_file``; else, on a
    host other than loopback, a new token; else (loopback) every client is an operator."""
    if dashboard is not None and dashboard.required:
        return dashboard, None
    if token_file is not None:
        return OperatorGate(required=True, token=read_token(Path(token_file))), None
    if is_loopback(host):
        return dashboard if dashboard is not None else OperatorGate.open(), None
    token = new_token()
    return OperatorGate(required=True, token=token), token
