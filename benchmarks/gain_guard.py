"""The gain guard's cost: a preview's latency, and the loop's tick time while previews run beside it.

No network: one process builds a live station as ``swingfree fly --mocap zenoh`` does (mocap feed, journaled
recorder, the tuned gains) and hands it mocap payloads of a quadrotor hovering near its target with a swinging
payload, one every ``--gap`` s (240 Hz), in this thread, as the loop's thread does for a mailbox item.

1. Preview latency: ``Station.preview_gains`` (``app.station.gain_desk``: the engine flies the step and the
   remaining flight with the current and the proposed gains, and the closed loop is linearised) asked one at a
   time, from the request to the answer. Prints p50, p90, max in ms.
2. The loop's tick with previews running: the station's time per sample (``_on_mocap``: estimate, law,
   command, record) in blocks that alternate between no previews (the baseline) and a thread asking previews
   back to back (what a dragged slider does). Prints p50 and p99 in us and the ratio previews / baseline.

    .venv/bin/python benchmarks/gain_guard.py [--previews 60] [--samples 6000] [--gap 0.004167]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.recording.recorder import FlightRecorder  # noqa: E402
from app.station.mailbox import Mailbox  # noqa: E402
from app.station.settings import LiveSettings  # noqa: E402
from app.station.station import Station  # noqa: E402
from core.params import with_values  # noqa: E402
from core.scenarios import case  # noqa: E402


def payloads(n: int, target: tuple[float, float, float], length: float, start: int) -> list[bytes]:
    """``n`` mocap messages (docs/interfaces.md 4) of a quadrotor hovering near ``target`` with a 5 deg swing."""
    out = []
    for i in range(start, start + n):
        t = i / 240.0
        qx, qy, qz = target[0] + 0.01 * math.sin(t), target[1], target[2]
        g = math.radians(5.0) * math.sin(2.0 * t)
        p = [qx + length * math.sin(g), qy, qz - length * math.cos(g)]
        out.append(json.dumps({"t": t, "seq": i, "quad": {"p": [qx, qy, qz]}, "payload": {"p": p}}).encode())
    return out


def pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--previews", type=int, default=60, help="previews timed one at a time (default 60)")
    ap.add_argument("--samples", type=int, default=6000, help="mocap samples per regime (default 6000)")
    ap.add_argument("--gap", type=float, default=1 / 240, help="s between samples (default 1/240)")
    args = ap.parse_args()
    tuned = tomllib.loads((ROOT / "docs" / "tuned-gains.toml").read_text())["gains"]
    sc = case(1)
    sc = sc.__class__(**{**{f: getattr(sc, f) for f in sc.__slots__}, "gains": with_values(sc.gains, tuned)})
    folder = Path(tempfile.mkdtemp(prefix="swingfree-bench-")) / "f"
    clock = time.perf_counter
    st = Station(
        sc, "adaptive", LiveSettings(), mailbox=Mailbox(), publish_cmd=lambda _b: None, clock=clock,
        make_recorder=lambda _m: FlightRecorder(with_truth=False, journal=folder, metadata={}),
    )  # fmt: skip
    stop = threading.Event()
    stop.set()
    st.run(stop=stop)  # the loop's set-up and first tick
    seq = 0

    def feed(n: int, times: list[float] | None) -> None:
        nonlocal seq
        for payload in payloads(n, sc.target, sc.plant.l, seq):
            t0 = clock()
            st._on_mocap(t0, payload, t0)
            if times is not None:
                times.append(clock() - t0)
            time.sleep(args.gap)
        seq += n

    feed(480, None)  # 2 s: tracking, the caches warm
    print(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}; station in {st.loop_state.mode}"
    )

    # 1. Preview latency, one at a time (the first loads the guard's kernels: reported apart).
    latencies = []
    for i in range(args.previews + 1):
        preview = st.preview_gains({"k_py": 1.0 + 0.1 * i}).result(timeout=60)
        if preview.prediction is None:
            print(f"preview {i} failed: {preview.error}")
            return 1
        latencies.append(preview.latency_s)
        feed(2, None)
    first, rest = latencies[0], latencies[1:]
    print(
        f"preview latency: first {first * 1e3:.1f} ms (loads the kernels); then p50 "
        f"{statistics.median(rest) * 1e3:.1f} ms, p90 {pct(rest, 0.9) * 1e3:.1f} ms, max {max(rest) * 1e3:.1f} ms "
        f"over {len(rest)}"
    )

    # 2. The loop's tick beside previews asked back to back, in alternating blocks.
    busy = threading.Event()
    done = threading.Event()
    asked = [0]

    def drag() -> None:
        k = 0
        while not done.is_set():
            if not busy.wait(0.05):
                continue
            st.preview_gains({"k_py": 1.0 + 0.01 * (k % 500)}).result(timeout=60)
            k += 1
            asked[0] += 1

    thread = threading.Thread(target=drag, daemon=True)
    thread.start()
    ticks: dict[str, list[float]] = {"baseline": [], "previews": []}
    block = 480
    for _ in range(max(1, args.samples // block)):
        for name in ("baseline", "previews"):
            if name == "previews":
                busy.set()
            else:
                busy.clear()
            time.sleep(0.1)  # the regime settles (a preview in flight finishes)
            feed(block, ticks[name])
    busy.clear()
    done.set()
    thread.join(5)
    print(f"previews answered meanwhile: {asked[0]}; station in {st.loop_state.mode}")
    print(f"{'':<10} {'tick p50':>9} {'p99':>9} {'max':>9}  (us)")
    for name, v in ticks.items():
        print(f"{name:<10} {statistics.median(v) * 1e6:9.1f} {pct(v, 0.99) * 1e6:9.1f} {max(v) * 1e6:9.1f}")
    ratio = pct(ticks["previews"], 0.99) / pct(ticks["baseline"], 0.99)
    print(f"tick p99 with previews / without: {ratio:.2f}x (load average {os.getloadavg()[0]:.2f})")
    if st.recorder is not None:
        st.recorder.abort()
    st.close_guard()
    return 0


if __name__ == "__main__":
    sys.exit(main())
