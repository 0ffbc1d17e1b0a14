"""The flight library behind the dashboard's Library tab: the ``web.ports.Library`` port on the folders of
``app.recording.library``.

``FlightLibrary(root)`` lists the flights (their footers and ``metrics.json``, not their data), loads one
flight's columns for playback as plain numpy arrays, and re-flies a flight with other gains through the
counterfactual replay of ``app.replay`` into a new folder of the same library. The dashboard calls these
from worker threads.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from app.recording.library import list_flights
from app.recording.logfile import read_log
from web.playback import COLUMNS


class ReplayUnavailableError(RuntimeError):
    """The counterfactual replay cannot run here (its module is missing); the message is one line."""


@dataclass(frozen=True)
class LibraryRow:
    """One flight of the library (``web.ports.FlightRow``): times in s, ``T_a`` per axis (None: not settled)."""

    folder: Path
    started_at: str | None
    scenario: str | None
    controller: str | None
    source: str | None
    duration: float | None
    T_a: Mapping[str, float | None]
    status: str
    replay_of: str | None


@dataclass(frozen=True)
class LoadedFlight:
    """A flight's columns (``web.ports.FlightData``): 1-D float arrays per log column, and its metadata."""

    folder: Path
    columns: Mapping[str, np.ndarray]
    metadata: Mapping[str, Any] = field(default_factory=dict)


REPLAY_MODULE = "app.replay.closed_loop"
#: ``replay(folder, gains, out_root) -> new folder``: the counterfactual replay with the gains changed.
Replay = Callable[[Path, Mapping[str, float], Path], Path]


def app_replay(folder: Path, gains: Mapping[str, float], out_root: Path) -> Path:
    """Re-fly ``folder`` with ``gains`` through ``app.replay.closed_loop.replay_flight`` into a new folder
    under ``out_root``; ``ReplayUnavailableError`` when that module is not there."""
    try:
        replay = importlib.import_module(REPLAY_MODULE)
    except ImportError:
        raise ReplayUnavailableError(
            f"replay not available: this installation has no counterfactual replay ({REPLAY_MODULE})"
        ) from None
    replay_flight = getattr(replay, "replay_flight", None)
    if replay_flight is None:
        raise ReplayUnavailableError(f"replay not available: {REPLAY_MODULE} has no replay_flight")
    overrides = {f"gains.{name}": float(value) for name, value in gains.items()}
    return Path(replay_flight(folder, overrides=overrides, out=out_root))


class FlightLibrary:
    """The ``web.ports.Library`` of the flight folders under ``root``; ``replay`` re-flies a flight."""

    def __init__(self, root: Path, replay: Replay = app_replay) -> None:
        self.root = Path(root)
        self._replay = replay

    def list_flights(self) -> Sequence[LibraryRow]:
        """Every flight under the root, oldest first."""
        return [
            LibraryRow(
                folder=self.root / s.folder,
                started_at=s.started_at,
                scenario=s.scenario,
                controller=s.controller,
                source=s.source,
                duration=s.duration,
                T_a=dict(s.T_a),
                status=s.status,
                replay_of=s.replay_of,
            )
            for s in list_flights(self.root)
        ]

    def load(self, folder: Path) -> LoadedFlight:
        """The columns playback needs of the flight in ``folder`` (``LogError`` for a log that is not valid)."""
        log = read_log(Path(folder), columns=COLUMNS)
        columns = {name: log.frame[name].to_numpy(dtype=np.float64) for name in log.frame.columns}
        return LoadedFlight(folder=Path(folder), columns=columns, metadata=dict(log.metadata))

    def refly(self, folder: Path, gains: Mapping[str, float]) -> Path:
        """Re-fly the flight in ``folder`` with ``gains`` into a new folder of this library."""
        return self._replay(Path(folder), gains, self.root)
