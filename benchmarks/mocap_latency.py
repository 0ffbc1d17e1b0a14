"""Mocap-to-command latency of live mode, measured at the sender through ``mocap_seq`` (issue 5).

This process plays the mocap bridge: it runs the simulated vehicle (``app.sim.mocap_sim.MocapSim``) at 240 Hz on
zenoh, and a ``swingfree fly --mocap zenoh`` process flies it. For every mocap sample the time from handing
it to zenoh to receiving the ``cmd`` that answers it (same ``mocap_seq``) is measured on this process's
clock. In the same run, beside each sample, a bare ping goes to an echo process that republishes it from
its zenoh callback: the echo round trip is what zenoh and Python cost with no control loop at all.

Target (issue 10): p50 at most 0.2 ms above the echo's p50, p99 at most 1 ms on the normal scheduler, no
command lost. Prints the figures.
On a busy machine the normal scheduler can hold any process back for tens of ms (echo included), which
shows in p99 and max; ``--rt 10`` runs everything under ``SCHED_FIFO`` as a ground station would
(``[live] realtime_priority`` in the config file does it for ``fly``).

    .venv/bin/python benchmarks/mocap_latency.py [--seconds 60] [--rate 240] [--rt 10]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import zenoh  # noqa: E402

from app.sim.mocap_sim import MocapSim, MocapSimSettings  # noqa: E402
from core.scenarios import apply_overrides, case  # noqa: E402
from transports.zenoh_link import VehicleLink, open_session  # noqa: E402

PING, PONG = "swingfree/bench/ping", "swingfree/bench/pong"


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def echo(endpoint: str) -> None:
    """The bare echo: republish every ping from the zenoh callback itself."""
    session = open_session(connect=[endpoint])
    pub = session.declare_publisher(PONG, express=True, priority=zenoh.Priority.REAL_TIME)
    session.declare_subscriber(
        PING, zenoh.handlers.Callback(lambda s: pub.put(s.payload.to_bytes()), indirect=False)
    )
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()


def percentile(values: list[float], q: float) -> float:
    s = sorted(values)
    if not s:
        return math.nan
    k = min(len(s) - 1, max(0, math.ceil(q / 100.0 * len(s)) - 1))
    return s[k]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="measured duration in s (default 60)")
    ap.add_argument("--rate", type=float, default=240.0, help="mocap rate in Hz (default 240)")
    ap.add_argument("--warmup", type=float, default=2.0, help="s of tracking before measuring (default 2)")
    ap.add_argument(
        "--rt",
        type=int,
        default=0,
        metavar="PRIORITY",
        help="run every process of the benchmark under SCHED_FIFO at PRIORITY (1-99; as `chrt -f`)",
    )
    ap.add_argument("--echo", metavar="ENDPOINT", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.rt:  # inherited by the fly and echo processes started below
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt))
    if args.echo:
        echo(args.echo)
        return 0

    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    clock = time.perf_counter
    session = open_session(listen=[ep])
    tmp = Path(tempfile.mkdtemp(prefix="swingfree-bench-"))
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    fly_log = (tmp / "fly.log").open("wb")
    total = args.warmup + args.seconds + 1.0
    fly = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "fly", "--mocap", "zenoh", "--zenoh-connect", ep, "--vehicle", "bench",
         "--duration", f"{total:g}", "--out", str(tmp / "flight"), "--no-report", "--flights", str(tmp)],
        cwd=ROOT, stdout=fly_log, stderr=subprocess.STDOUT, env=env,
    )  # fmt: skip
    echo_proc = subprocess.Popen(
        [sys.executable, str(Path(__file__).resolve()), "--echo", ep],
        cwd=ROOT,
        env=env,
        stderr=subprocess.DEVNULL,
    )
    sent: dict[int, float] = {}
    ping_sent: dict[int, float] = {}
    cmd_rx: list[tuple[float, bytes]] = []
    pong_rx: list[tuple[float, bytes]] = []
    session.declare_subscriber(
        "swingfree/bench/cmd",
        zenoh.handlers.Callback(lambda s: cmd_rx.append((clock(), s.payload.to_bytes())), indirect=False),
    )
    session.declare_subscriber(
        PONG,
        zenoh.handlers.Callback(lambda s: pong_rx.append((clock(), s.payload.to_bytes())), indirect=False),
    )
    ping_pub = session.declare_publisher(PING, express=True, priority=zenoh.Priority.REAL_TIME)
    current = [0]

    def on_sent(seq: int, t: float) -> None:
        current[0] = seq
        sent[seq] = t

    sc = apply_overrides(case(1), {"scenario.x0": 0.2, "scenario.y0": -0.7, "scenario.z0": -1.65})
    holder: list[MocapSim] = []
    link = VehicleLink(session, "bench", on_cmd=lambda t, b: holder[0].on_cmd(t, b) if holder else None)

    def publish(payload: bytes) -> None:
        link.publish_mocap(payload)
        seq = current[0]
        ping_sent[seq] = clock()
        ping_pub.put(seq.to_bytes(8, "little"))

    sim = MocapSim(sc, MocapSimSettings(rate=args.rate), publish, clock=clock, on_sent=on_sent)
    holder.append(sim)
    stop = threading.Event()
    runner = threading.Thread(target=sim.run, args=(stop,), daemon=True)
    print(
        f"benchmark: mocap at {args.rate:g} Hz for {args.seconds:g} s (+{args.warmup:g} s warm-up) ...",
        flush=True,
    )
    runner.start()
    # Wait until the ground station tracks, then measure the samples sent in [start, end).
    deadline = clock() + 20.0
    while clock() < deadline and not any(b'"track"' in b for _, b in cmd_rx[-5:]):
        time.sleep(0.05)
    t_start = clock() + args.warmup
    t_end = t_start + args.seconds
    while clock() < t_end + 0.5:
        time.sleep(0.1)
    stop.set()
    runner.join(5)
    fly.wait(30)
    echo_proc.terminate()
    echo_proc.wait(5)
    session.close()

    fly_log.close()
    if fly.returncode != 0:
        print((tmp / "fly.log").read_text(errors="replace")[-2000:], file=sys.stderr)
    shutil.rmtree(tmp, ignore_errors=True)
    window = [seq for seq, t in sent.items() if t_start <= t < t_end]
    answered: dict[int, float] = {}
    for t, raw in cmd_rx:
        mseq = json.loads(raw).get("mocap_seq")
        if mseq is not None and mseq not in answered:
            answered[mseq] = t
    lat = [(answered[s] - sent[s]) * 1e3 for s in window if s in answered]
    lost = [s for s in window if s not in answered]
    pongs = {int.from_bytes(raw, "little"): t for t, raw in pong_rx}
    rtt = [(pongs[s] - ping_sent[s]) * 1e3 for s in window if s in pongs and s in ping_sent]
    echo_lost = sum(1 for s in window if s not in pongs)

    def row(name: str, v: list[float], n_lost: int) -> str:
        return (
            f"{name:<28} {percentile(v, 50):8.3f} {percentile(v, 99):8.3f} {max(v, default=math.nan):8.3f}"
            f" {len(v):8d} {n_lost:6d}"
        )

    print(f"{'':<28} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'samples':>8} {'lost':>6}")
    print(row("mocap -> cmd (mocap_seq)", lat, len(lost)))
    print(row("bare zenoh echo round trip", rtt, echo_lost))
    p50_excess = percentile(lat, 50) - percentile(rtt, 50)
    ok = [p50_excess <= 0.2, percentile(lat, 99) <= 1.0, not lost]
    print(
        f"p50 above the echo: {p50_excess:.3f} ms (target <= 0.2): {'ok' if ok[0] else 'MISSED'}; "
        f"p99 {percentile(lat, 99):.3f} ms (target <= 1): {'ok' if ok[1] else 'MISSED'}; "
        f"commands lost: {len(lost)} (target 0): {'ok' if ok[2] else 'MISSED'}"
    )
    sched = f"SCHED_FIFO {args.rt}" if args.rt else "normal scheduler"
    print(f"cpus: {os.cpu_count()}, load average: {' '.join(f'{x:.2f}' for x in os.getloadavg())}, {sched}")
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
