"""The station's own time from a mocap sample to its command: the steady kernel against ``loop_step``.

No network: one process builds two live stations as ``swingfree fly --mocap zenoh`` does (mocap feed, journaled
recorder), one with the compiled steady tick (``app.station.steady``, the default) and one with every tick by
``core.loop.loop_step`` (the baseline, ``Station(steady_kernel=False)``), and hands both the same mocap
payloads of a quadrotor hovering near its target with a swinging payload, alternating between them in
blocks. Per sample it measures, on this process's clock, the time from handing the payload to the station
(``_on_mocap``, what the loop thread runs for a mailbox item) to the command's bytes reaching the publisher, and
the whole tick (record, values) too. Two regimes: back to back (hot caches) and one sample every ``--gap`` s
(240 Hz by default: the caches cool between samples, as in flight). Prints medians and p90 in us, and the
ratio baseline / steady.

    .venv/bin/python benchmarks/station_sample.py [--samples 3000] [--gap 0.004167]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.recording.recorder import FlightRecorder  # noqa: E402
from app.station.mailbox import Mailbox  # noqa: E402
from app.station.settings import LiveSettings  # noqa: E402
from app.station.station import Station  # noqa: E402
from core.scenarios import case  # noqa: E402


def payloads(n: int, target: tuple[float, float, float], length: float) -> list[bytes]:
    """``n`` mocap messages (docs/interfaces.md 4) of a quadrotor hovering near ``target`` with a 5 deg swing."""
    out = []
    for i in range(n):
        t = i / 240.0
        qx, qy, qz = target[0] + 0.01 * math.sin(t), target[1], target[2]
        g = math.radians(5.0) * math.sin(2.0 * t)
        p = [qx + length * math.sin(g), qy, qz - length * math.cos(g)]
        out.append(json.dumps({"t": t, "seq": i, "quad": {"p": [qx, qy, qz]}, "payload": {"p": p}}).encode())
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=3000, help="samples per station and regime (default 3000)")
    ap.add_argument(
        "--gap", type=float, default=1 / 240, help="s between samples when spaced (default 1/240)"
    )
    args = ap.parse_args()
    sc = case(1)
    tmp = Path(tempfile.mkdtemp(prefix="swingfree-bench-"))
    stations: dict[str, Station] = {}
    sent: dict[str, float] = {}
    clock = time.perf_counter

    def publisher(name: str) -> Callable[[bytes], None]:
        return lambda _payload: sent.__setitem__(name, clock())

    for name, steady in (("steady", True), ("loop_step", False)):
        folder = tmp / name
        st = Station(
            sc,
            "adaptive",
            LiveSettings(),
            mailbox=Mailbox(),
            publish_cmd=publisher(name),
            make_recorder=lambda _m, folder=folder: FlightRecorder(
                with_truth=False, journal=folder, metadata={}
            ),
            clock=clock,
            steady_kernel=steady,
        )
        st.run(stop=_already_set())  # one tick and the loop's set-up, so that samples tick as in run()
        stations[name] = st
    n = args.samples + 200
    stream = payloads(2 * n, sc.target, sc.plant.l)  # one stream (seq and t go on), half per regime
    results: dict[tuple[str, str], tuple[list[float], list[float]]] = {}
    regimes = (("back to back", 0.0), (f"every {args.gap * 1e3:.2f} ms", args.gap))
    for k, (regime, gap) in enumerate(regimes):
        for name in stations:
            results[regime, name] = ([], [])
        msgs = stream[k * n : (k + 1) * n]
        block, i = 50, 0
        while i < len(msgs):
            for name, st in stations.items():
                for payload in msgs[i : i + block]:
                    t0 = clock()
                    st._on_mocap(t0, payload, t0)
                    t1 = clock()
                    to_cmd, whole = results[regime, name]
                    to_cmd.append(sent[name] - t0)
                    whole.append(t1 - t0)
                    if gap:
                        time.sleep(gap)
            i += block
        for name, st in stations.items():
            mode = st.loop_state.mode
            if mode != "track":
                print(f"{name}: the station is in {mode}, not track: the figures are not of steady ticks")
    steady_ticks = stations["steady"].steady.ticks
    print(f"steady kernel ticks: {steady_ticks} of {stations['steady'].counters['cmd_sent']}")
    print(f"{'':<24} {'station':<10} {'to cmd p50':>10} {'p90':>8} {'whole p50':>10} {'p90':>8}  (us)")
    for regime in dict.fromkeys(r for r, _ in results):
        med = {}
        for name in stations:
            to_cmd, whole = (sorted(v[200:]) for v in results[regime, name])  # after the first samples
            p90 = (to_cmd[int(0.9 * len(to_cmd))], whole[int(0.9 * len(whole))])
            med[name] = statistics.median(to_cmd)
            print(
                f"{regime:<24} {name:<10} {med[name] * 1e6:10.1f} {p90[0] * 1e6:8.1f}"
                f" {statistics.median(whole) * 1e6:10.1f} {p90[1] * 1e6:8.1f}"
            )
        print(f"{'':<24} loop_step / steady, sample to command: {med['loop_step'] / med['steady']:.2f}x")
    for st in stations.values():
        if st.recorder is not None:
            st.recorder.abort()
    return 0


def _already_set() -> threading.Event:
    """A stop event already set: ``Station.run`` does its set-up and first tick, then returns."""
    stop = threading.Event()
    stop.set()
    return stop


if __name__ == "__main__":
    sys.exit(main())
