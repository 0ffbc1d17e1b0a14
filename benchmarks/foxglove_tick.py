"""Does the control loop keep its tick time while Foxglove watches? Tick p99 with and without a client.

One run, one ground station on the simulated plant at real time (1 kHz control), ``serve --foxglove``'s server
beside it (``app.lab.foxglove_live``), one long flight, ``--pairs`` pairs of phases of ``--seconds`` s each
(none, client; client, none; ...: a drift of the machine's load over the run weighs on both kinds alike):

- ``none-k``   : no Foxglove client (the publisher builds nothing: no channel has a subscriber);
- ``client-k`` : one client (``tests/foxglove_client.py``, in its own process) subscribed to every channel:
  the scene and ``/tf`` at ~50 Hz, ``state`` at 200 Hz, events.

A full garbage collection before each phase keeps one that was pending (the flight's start leaves one due)
from landing in one phase only. For each phase: the loop's tick compute time (median, p99, max and when; mailbox, law, recorder, plant,
``on_tick``), how late ticks started (p99), the control rate, what the publisher sent, the longest garbage
collection and the 1-minute load average. The target of issue 26: p99 with a client within 1.2x of the p99
without, both measured in this run: the ratio of the medians of the phases' p99.

    .venv/bin/python benchmarks/foxglove_tick.py [--seconds 15] [--pairs 4]
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.ground.dashboard import GroundStation, start_ground_station  # noqa: E402
from app.lab.foxglove_live import serve_foxglove  # noqa: E402
from core.scenarios import case  # noqa: E402
from web.operator_gate import OperatorGate  # noqa: E402

TARGET_RATIO = 1.2
GC_PAUSES: list[float] = []  # s, the collections of the phase being measured
_gc_start = [0.0]


def _gc_timer(phase: str, info: dict[str, int]) -> None:
    if phase == "start":
        _gc_start[0] = time.perf_counter()
    else:
        GC_PAUSES.append(time.perf_counter() - _gc_start[0])


@dataclasses.dataclass
class Phase:
    name: str
    ticks: np.ndarray  # s
    lateness: np.ndarray  # s
    rate_hz: float
    frames_per_s: float
    states_per_s: float
    load: float
    received: dict[str, int]
    gc_max_ms: float  # the longest garbage collection in the phase (it holds the GIL)

    @property
    def p99_us(self) -> float:
        return float(np.percentile(self.ticks, 99)) * 1e6

    def row(self) -> str:
        p50 = float(np.percentile(self.ticks, 50)) * 1e6
        late = float(np.percentile(self.lateness, 99)) * 1e3 if self.lateness.size else float("nan")
        return (
            f"{self.name:<10}{self.ticks.size:>8}{p50:>9.1f}{self.p99_us:>9.1f}{self.ticks.max() * 1e6:>9.0f}"
            f"{int(np.argmax(self.ticks)) / 1000.0:>8.2f}{late:>12.2f}{self.rate_hz:>9.0f}{self.frames_per_s:>10.1f}"
            f"{self.states_per_s:>10.1f}{self.gc_max_ms:>8.1f}{self.load:>8.2f}"
        )


def measure(gs: GroundStation, name: str, seconds: float, client_port: int | None) -> Phase:
    s, fox = gs.session, gs.foxglove
    child = None
    if client_port is not None:
        child = subprocess.Popen(
            [sys.executable, str(ROOT / "tests" / "foxglove_client.py"), str(client_port), str(seconds + 2.0)],
            stdout=subprocess.PIPE, text=True,
        )  # fmt: skip
        time.sleep(2.0)  # connected and subscribed
    gc.collect()
    time.sleep(0.5)  # the tick the collection held up is not this phase's
    n0, f0, st0, w0 = s.ticks, fox.frames, fox.states, time.monotonic()
    GC_PAUSES.clear()
    time.sleep(seconds)
    gc_max = max(GC_PAUSES, default=0.0) * 1e3
    n1, f1, st1, w1 = s.ticks, fox.frames, fox.states, time.monotonic()
    load = os.getloadavg()[0]
    received: dict[str, int] = {}
    if child is not None:
        out, _ = child.communicate(timeout=60)
        received = json.loads(out.strip().splitlines()[-1]) if out.strip() else {}
    n = n1 - n0
    ticks = s.tick_durations()[-n:]
    late = s.tick_lateness()[-n:]  # one per paced tick
    dt = w1 - w0
    return Phase(name, ticks, late, n / dt, (f1 - f0) / dt, (st1 - st0) / dt, load, received, gc_max)


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0, help="length of each phase, s (default 15)")
    ap.add_argument("--pairs", type=int, default=4, help="pairs of phases without and with a client (4)")
    args = ap.parse_args()
    gc.callbacks.append(_gc_timer)
    print(f"load average at start (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    with tempfile.TemporaryDirectory() as tmp:
        gs = start_ground_station(port=0, flights=Path(tmp))
        try:
            gs.foxglove = serve_foxglove(gs.session, "127.0.0.1", 0, "quad1", OperatorGate.open())
            gs.session.prepare(dataclasses.replace(case(1), duration=3600.0), "adaptive")
            gs.session.start_flight()
            time.sleep(2.0)  # warm up
            port = gs.foxglove.port
            phases = []
            for k in range(1, args.pairs + 1):  # none, client, client, none, none, ...: drift cancels
                order = ("none", "client") if k % 2 else ("client", "none")
                for kind in order:
                    phases.append(
                        measure(gs, f"{kind}-{k}", args.seconds, port if kind == "client" else None)
                    )
            gs.session.stop_flight()
        finally:
            gs.close()

    print(f"\ncontrol loop at 1 kHz (real time), {args.seconds:g} s per phase; tick times in us")
    print(
        f"{'phase':<10}{'ticks':>8}{'p50':>9}{'p99':>9}{'max':>9}{'max at s':>8}{'late p99 ms':>12}{'rate Hz':>9}"
        f"{'scenes/s':>10}{'states/s':>10}{'gc ms':>8}{'load1':>8}"
    )
    for ph in phases:
        print(ph.row())
    for ph in phases:
        if ph.received:
            print(f"{ph.name}: the client received {ph.received}")
    free = [ph.p99_us for ph in phases if ph.name.startswith("none")]
    watched = [ph.p99_us for ph in phases if ph.name.startswith("client")]
    without, with_client = statistics.median(free), statistics.median(watched)
    ratio = with_client / without
    print(
        f"p99 tick time with a Foxglove client / without (medians of {len(watched)} phases each): "
        f"{with_client:.1f} / {without:.1f} us = {ratio:.2f}x (target <= {TARGET_RATIO}x): "
        f"{'MET' if ratio <= TARGET_RATIO else 'NOT MET'}; the client-free phases spread "
        f"{min(free):.0f}-{max(free):.0f} us"
    )
    print(f"load average at the end (1, 5, 15 min): {', '.join(f'{x:.2f}' for x in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
