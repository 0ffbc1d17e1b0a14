"""MAVLink rates and latencies against the pymavlink autopilot emulator on 127.0.0.1 (UDP).

Three measurements, printed as a table:

1. raw link: the ground station sends ``SET_ATTITUDE_TARGET`` at ``--rate`` Hz for ``--seconds`` s;
   the emulator (same process, same monotonic clock) time-stamps each arrival, giving the command rate it
   sees, the inter-arrival jitter and the one-way latency (send call -> parsed by the autopilot);
2. the same through MAVProxy (``--no-mavproxy`` to skip): one extra hop;
3. closed loop: ``swingfree fly --mavlink`` flies the emulator for ``--flight`` s; the emulator measures the
   command rate, the GCS heartbeat rate, and the state-to-command latency (its ``LOCAL_POSITION_NED`` +
   ``ODOMETRY`` out -> the ground station's ``SET_ATTITUDE_TARGET`` answering it back in), i.e. the whole
   ground-station path: parse, pairing, gate, estimator, control law, attitude conversion, send.

Usage: .venv/bin/python benchmarks/mavlink_rates.py [--seconds 5] [--rate 100] [--flight 10]
"""

from __future__ import annotations

import argparse
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from mavlink_emulator import AutopilotEmulator  # noqa: E402

from transports.mavlink_link import MavlinkLink  # noqa: E402


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stats_ms(values: list[float]) -> str:
    a = np.asarray(values) * 1000.0
    if a.size == 0:
        return "n/a"
    return f"p50 {np.percentile(a, 50):6.2f}  p95 {np.percentile(a, 95):6.2f}  max {a.max():6.2f} ms"


class TimedLink(MavlinkLink):
    """A link that remembers when each ``time_boot_ms`` was sent (for one-way latency)."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.sent: dict[int, float] = {}

    def send_attitude_target(self, q_world, thrust):  # type: ignore[no-untyped-def]
        boot = self.time_boot_ms()
        t = time.monotonic()
        ok = super().send_attitude_target(q_world, thrust)
        if ok:
            self.sent.setdefault(boot, t)
        return ok


def raw_link(seconds: float, rate: float, via_mavproxy: bool) -> dict[str, str]:
    a, b = free_port(), free_port()
    emu = AutopilotEmulator(f"udpout:127.0.0.1:{a}").start()
    proxy = None
    gs_port = a
    tmp = tempfile.TemporaryDirectory()
    if via_mavproxy:
        proxy = subprocess.Popen(
            [
                str(ROOT / ".venv" / "bin" / "python"),
                str(ROOT / ".venv" / "bin" / "mavproxy.py"),
                f"--master=udpin:127.0.0.1:{a}",
                f"--out=udpout:127.0.0.1:{b}",
                "--daemon",
                "--non-interactive",
                "--default-modules=",
                f"--state-basedir={tmp.name}",
                f"--logfile={tmp.name}/mav.tlog",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=tmp.name,
        )
        gs_port = b
    link = TimedLink(f"udpin:127.0.0.1:{gs_port}").start()
    try:
        if not link.wait_heartbeat(15.0):
            return {"error": "no heartbeat"}
        time.sleep(0.5)
        n0 = len(emu.stats.attitude_targets)
        period = 1.0 / rate
        t_next = time.monotonic()
        end = t_next + seconds
        while time.monotonic() < end:
            link.send_attitude_target((1.0, 0.0, 0.0, 0.0), 0.5)
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
        time.sleep(0.2)
        got = emu.stats.attitude_targets[n0:]
        arrivals = [g[0] for g in got]
        lat = [g[0] - link.sent[g[1]] for g in got if g[1] in link.sent]
        span = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else float("nan")
        return {
            "commands sent / received": f"{len(link.sent)} / {len(got)}",
            "command rate at autopilot": f"{(len(got) - 1) / span:7.1f} Hz (asked {rate:g})",
            "inter-arrival": stats_ms(list(np.diff(arrivals))),
            "one-way latency": stats_ms(lat),
        }
    finally:
        link.close()
        emu.stop()
        if proxy is not None:
            proxy.terminate()
            proxy.wait(timeout=5)
        tmp.cleanup()


def closed_loop(seconds: float) -> dict[str, str]:
    from app.station.mavlink_flight import fly_mavlink
    from app.station.mavlink_settings import MavlinkSettings, live_settings_for_mavlink
    from core.scenarios import case

    port = free_port()
    emu = AutopilotEmulator(f"udpout:127.0.0.1:{port}").start()
    try:
        import dataclasses

        sc = dataclasses.replace(case(1), duration=seconds)
        settings = MavlinkSettings(arm=True, wait_s=10.0)
        live = live_settings_for_mavlink({}, settings)
        t0 = time.monotonic()
        from app.recording.recorder import FlightRecorder

        flight = fly_mavlink(
            sc,
            "adaptive",
            f"udpin:127.0.0.1:{port}",
            settings,
            live,
            make_recorder=lambda _first: FlightRecorder(with_truth=False),
        )
        wall = time.monotonic() - t0
    finally:
        emu.stop()
    st = emu.stats
    ready = flight.bridge.ready_at or 0.0
    arr = [a[0] for a in st.attitude_targets if a[0] >= ready]
    hb = st.gcs_heartbeats
    lat = st.state_to_command[-len(arr) :] if arr else []
    c = flight.link_counters
    rec = flight.recorder
    final = ""
    if rec is not None:
        df = rec.frame()
        if len(df):
            last = df.iloc[-1]
            final = f"x {last['x']:+.3f}  y {last['y']:+.3f}  z {last['z']:+.3f} m (target 0.5, -1.0, -1.7)"
    return {
        "flight": f"{seconds:g} s of flight in {wall:.1f} s wall (incl. arming)",
        "command rate at autopilot": f"{(len(arr) - 1) / (arr[-1] - arr[0]):7.1f} Hz"
        if len(arr) > 1
        else "n/a",
        "inter-arrival": stats_ms(list(np.diff(arr))),
        "GCS heartbeat rate at autopilot": f"{(len(hb) - 1) / (hb[-1] - hb[0]):7.2f} Hz"
        if len(hb) > 1
        else "n/a",
        "autopilot heartbeats at GCS": f"{c['heartbeats_received']}",
        "state -> command latency": stats_ms(lat),
        "final position": final,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=100.0)
    ap.add_argument("--flight", type=float, default=10.0)
    ap.add_argument("--no-mavproxy", action="store_true")
    args = ap.parse_args()
    sections = [("raw link, direct", raw_link(args.seconds, args.rate, False))]
    if not args.no_mavproxy:
        sections.append(("raw link, through MAVProxy", raw_link(args.seconds, args.rate, True)))
    sections.append(("closed loop: fly --mavlink on the emulator", closed_loop(args.flight)))
    for title, rows in sections:
        print(f"\n{title}")
        for k, v in rows.items():
            print(f"  {k:34s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
