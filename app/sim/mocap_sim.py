"""A simulated vehicle on zenoh: runs the plant in real time, obeys ``cmd.force``, publishes ``mocap``.

For rehearsing live mode on one machine (``swingfree mocap-sim`` in one terminal, ``swingfree fly --mocap
zenoh`` or ``serve --mocap zenoh`` in another) and for the end-to-end and fault-injection tests. The mocap it
publishes can be degraded on purpose: latency, position noise, dropped frames, payload-marker loss (random,
or in a time window), a stream that stops, another frame convention.

The plant stands still at the scenario's start until the first ``cmd`` in a mode other than ``idle``
arrives (the vehicle is on its stand); from then on it integrates with the last valid ``cmd.force`` held
(zero-order hold), so if commands stop the vehicle keeps the last one, as an autopilot without a failsafe
would. Times: the published ``t`` is this process's monotonic clock (s); the windows of the settings count
simulated time (s) from the moment the plant started moving.
"""

from __future__ import annotations

import collections
import math
import queue
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core.cable import CablePlant, payload_point
from core.estimation import MocapSample
from core.model import payload_position
from core.plants import simulated_plant
from core.scenarios import Scenario
from transports.codec import FRAMES, DecodeError, decode_cmd, encode_mocap

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class MocapSimSettings:
    """How the simulated mocap is published.

    ``rate`` Hz; ``latency`` s added before publishing; ``noise`` m (standard deviation of each position
    coordinate); ``dropout``: probability that a frame is not sent; ``payload_loss``: probability that the
    payload marker is not tracked in a frame; ``payload_loss_window``: simulated time span (s) during which
    the payload is never tracked; ``stop_after``: simulated time (s) after which no mocap is published;
    ``frame``: ``z_up``, ``y_up`` or ``ned``; ``seed`` for the random faults.
    """

    rate: float = 240.0
    latency: float = 0.0
    noise: float = 0.0
    dropout: float = 0.0
    payload_loss: float = 0.0
    payload_loss_window: tuple[float, float] | None = None
    stop_after: float | None = None
    frame: str = "z_up"
    seed: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and 0.0 < self.rate <= 2000.0):
            raise ValueError(f"--rate must lie in (0, 2000] Hz, got {self.rate:g}")
        if not (math.isfinite(self.latency) and 0.0 <= self.latency <= 5.0):
            raise ValueError(f"--latency must lie in [0, 5] s, got {self.latency:g}")
        if not (math.isfinite(self.noise) and 0.0 <= self.noise <= 1.0):
            raise ValueError(f"--noise must lie in [0, 1] m, got {self.noise:g}")
        for name in ("dropout", "payload_loss"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ValueError(f"--{name.replace('_', '-')} must be a probability in [0, 1], got {v:g}")
        if self.frame not in FRAMES:
            raise ValueError(f"--frame must be one of {', '.join(FRAMES)}")


@dataclass
class MocapSimStats:
    """Counters of one run."""

    frames: int = 0
    published: int = 0
    dropped: int = 0
    payload_lost: int = 0
    cmd_received: int = 0
    cmd_rejected: int = 0
    overruns: int = 0
    modes: dict[str, int] = field(default_factory=dict)


class MocapSim:
    """The simulated vehicle. ``publish`` sends one mocap payload; ``on_cmd`` is the zenoh sink for ``cmd``.

    ``on_sent(seq, t)`` (optional) is told the clock time each frame was handed to ``publish``.
    """

    def __init__(
        self,
        sc: Scenario,
        settings: MocapSimSettings,
        publish: Callable[[bytes], None],
        *,
        clock: Callable[[], float] = time.monotonic,
        on_sent: Callable[[int, float], None] | None = None,
    ) -> None:
        self.scenario = sc
        self.settings = settings
        self._publish = publish
        self._clock = clock
        self._on_sent = on_sent
        self._plant = simulated_plant(sc)
        self._state: Any = self._plant.initial_state(sc.q0, sc.dq0)
        # The compiled plant loads on its first call (about a second in a new process): do it now, result
        # discarded, so the first command does not stall the mocap stream and read as stale at the station.
        self._plant.advance(self._state, (0.0, 0.0, 0.0), 1e-3)
        self._cmds: queue.SimpleQueue[bytes] = queue.SimpleQueue()
        self._rng = random.Random(settings.seed)
        self.force: Vec3 = (0.0, 0.0, 0.0)
        self.attitude: tuple[float, float, float, float] | None = None
        self.active = False
        self.t_sim = 0.0
        self._kicked = sc.disturbance is None
        self._last_cmd_seq: int | None = None
        self.stats = MocapSimStats()
        self._seq = 0

    def on_cmd(self, arrival: float, payload: bytes) -> None:
        """Zenoh sink: queue a ``cmd`` payload for the simulation thread."""
        self._cmds.put(payload)

    @property
    def coordinates(self) -> Any:
        """The plant's generalised coordinates now (``q`` m, rad; ``dq`` m/s, rad/s)."""
        return self._plant.coordinates(self._state)

    def _take_commands(self) -> None:
        while True:
            try:
                payload = self._cmds.get_nowait()
            except queue.Empty:
                return
            self.stats.cmd_received += 1
            try:
                cmd = decode_cmd(payload)
            except DecodeError:
                self.stats.cmd_rejected += 1
                continue
            if self._last_cmd_seq is not None and cmd.seq <= self._last_cmd_seq:
                continue
            self._last_cmd_seq = cmd.seq
            self.stats.modes[cmd.mode] = self.stats.modes.get(cmd.mode, 0) + 1
            self.force = cmd.force
            self.attitude = cmd.q
            if cmd.mode != "idle":
                self.active = True

    def _frame(self, now: float) -> MocapSample | None:
        s = self.settings
        c = self._plant.coordinates(self._state)
        payload = payload_position(c.q, self._plant.params)
        plant = self._plant
        if isinstance(plant, CablePlant) and plant.ground_z is not None and self._state.slack:
            payload = np.array(payload_point(plant, self._state)[0])  # where it lies, not l along the cable
        self.stats.frames += 1
        seq = self._seq
        self._seq += 1
        if s.stop_after is not None and self.active and self.t_sim >= s.stop_after:
            return None
        if s.dropout > 0.0 and self._rng.random() < s.dropout:
            self.stats.dropped += 1
            return None
        lost = s.payload_loss > 0.0 and self._rng.random() < s.payload_loss
        w = s.payload_loss_window
        if w is not None and self.active and w[0] <= self.t_sim < w[1]:
            lost = True
        if lost:
            self.stats.payload_lost += 1

        def noisy(p: Any) -> Vec3:
            if s.noise <= 0.0:
                return (float(p[0]), float(p[1]), float(p[2]))
            g = self._rng.gauss
            return (p[0] + g(0.0, s.noise), p[1] + g(0.0, s.noise), p[2] + g(0.0, s.noise))

        return MocapSample(
            t=now,
            seq=seq,
            quad_p=noisy(c.q),
            quad_valid=True,
            payload_p=noisy(payload) if not lost else (math.nan, math.nan, math.nan),
            payload_valid=not lost,
            quad_q=self.attitude,
        )

    def run(self, stop: threading.Event | None = None, duration: float | None = None) -> MocapSimStats:
        """Run in real time until ``stop`` is set or ``duration`` s of wall time have passed."""
        s = self.settings
        period = 1.0 / s.rate
        start = self._clock()
        next_frame = start
        pending: collections.deque[tuple[float, int, bytes]] = collections.deque()
        sc = self.scenario
        while stop is None or not stop.is_set():
            now = self._clock()
            if duration is not None and now - start >= duration:
                break
            wake = min(next_frame, pending[0][0]) if pending else next_frame
            if wake > now:
                time.sleep(wake - now)
                continue
            while pending and pending[0][0] <= now:
                _, seq, payload = pending.popleft()
                if self._on_sent is not None:
                    self._on_sent(seq, self._clock())
                self._publish(payload)
                self.stats.published += 1
            if next_frame > now:
                continue
            self._take_commands()
            if self.active:
                self._state = self._plant.advance(self._state, self.force, period)
                self.t_sim += period
                d = sc.disturbance
                if not self._kicked and d is not None and self.t_sim >= d.t:
                    self._state = self._plant.kick(self._state, d.dgamma_x, d.dgamma_y)
                    self._kicked = True
            sample = self._frame(self._clock())
            if sample is not None:
                pending.append((self._clock() + s.latency, sample.seq, encode_mocap(sample, s.frame)))
            next_frame += period
            if next_frame < now - 0.05:  # fell more than 50 ms behind: re-anchor instead of bursting
                next_frame = now + period
                self.stats.overruns += 1
        return self.stats
