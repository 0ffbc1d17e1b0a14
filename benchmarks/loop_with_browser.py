"""Does the control loop keep its rate while a browser watches? p99 tick time with and without Chromium.

One run, one ground station on the simulated plant at real time (1 kHz control), one long flight:

1. ``none``    : no browser connected, for ``--seconds`` s;
2. ``browser`` : one headless Debian Chromium showing the dashboard (3D scene, live plots), same length;
3. ``none-2``  : the browser closed again (shows drift of the machine's load during the run).

For each phase it prints the loop's tick compute time (median, p99, max; the work of one control tick:
mailbox, control law, recorder, plant), how late ticks started against the wall-clock schedule (p99), the
achieved control rate, and the dashboard's publish rate. The target of issue 4: p99 tick time with the
browser within 1.2x of the run without. Ratios are against phase 1, measured in the same run.

    .venv/bin/python benchmarks/loop_with_browser.py [--seconds 8] [--port 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.ground.dashboard import GroundStation, start_ground_station  # noqa: E402
from core.scenarios import case  # noqa: E402

sys.path.insert(0, str(ROOT / "tests"))
from chromium import CHROMIUM, CHROMIUM_ARGS  # noqa: E402

TARGET_RATIO = 1.2


@dataclasses.dataclass
class Phase:
    name: str
    ticks: np.ndarray  # s
    lateness: np.ndarray  # s
    rate_hz: float
    frames_per_s: float
    plot_updates_per_s: float

    def row(self, ref: Phase | None) -> str:
        p50, p99 = np.percentile(self.ticks, (50, 99)) * 1e6
        late99 = float(np.percentile(self.lateness, 99)) * 1e3 if self.lateness.size else float("nan")
        ratio = "" if ref is None else f"{p99 / (np.percentile(ref.ticks, 99) * 1e6):8.2f}x"
        return (
            f"{self.name:<9}{self.ticks.size:>8}{p50:>10.1f}{p99:>10.1f}{self.ticks.max() * 1e6:>10.0f}"
            f"{late99:>12.2f}{self.rate_hz:>10.0f}{self.frames_per_s:>9.1f}{self.plot_updates_per_s:>9.1f}{ratio:>10}"
        )


def measure(gs: GroundStation, name: str, seconds: float) -> Phase:
    s, d = gs.session, gs.dashboard
    n0, f0, u0, w0 = s.ticks, d.frames, d.plot_updates, time.monotonic()
    late0 = s.tick_lateness().size
    time.sleep(seconds)
    n1, f1, u1, w1 = s.ticks, d.frames, d.plot_updates, time.monotonic()
    n = n1 - n0
    ticks = s.tick_durations()[-n:]
    late_all = s.tick_lateness()
    late = late_all[-min(n, max(late_all.size - late0, 0)) :] if late_all.size > late0 else np.zeros(0)
    dt = w1 - w0
    return Phase(name, ticks, late, n / dt, (f1 - f0) / dt, (u1 - u0) / dt)


def browser_updates_per_s(page: Any) -> float:
    return float(
        page.evaluate(
            """() => new Promise(resolve => {
                const chart = Object.values(window.__viserTestpoints.uplots)[0].chart;
                let last = chart.data, n = 0;
                const id = setInterval(() => { if (chart.data !== last) { last = chart.data; n++; } }, 2);
                setTimeout(() => { clearInterval(id); resolve(n / 3.0); }, 3000);
            })"""
        )
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each phase, s (default 8)")
    ap.add_argument("--port", type=int, default=0, help="dashboard port (default: any free port)")
    ap.add_argument("--width", type=int, default=1440)
    ap.add_argument("--height", type=int, default=900)
    ap.add_argument("--switch-interval", type=float, default=None, help="sys.setswitchinterval, s")
    args = ap.parse_args()
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        gs = start_ground_station(port=args.port, flights=Path(tmp))
        try:
            gs.session.prepare(dataclasses.replace(case(1), duration=3600.0), "adaptive")
            gs.session.start_flight()
            time.sleep(2.0)  # warm up
            phases = [measure(gs, "none", args.seconds)]
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": args.width, "height": args.height})
                page.goto(f"http://127.0.0.1:{gs.port}/")
                page.get_by_role("button", name="Stop").wait_for(timeout=30_000)
                time.sleep(2.0)
                phases.append(measure(gs, "browser", args.seconds))
                applied = browser_updates_per_s(page)
                browser.close()
            time.sleep(1.0)
            phases.append(measure(gs, "none-2", args.seconds))
            gs.session.stop_flight()
        finally:
            gs.close()

    print(f"\ncontrol loop at 1 kHz (real time), {args.seconds:g} s per phase; tick times in us")
    print(
        f"{'phase':<9}{'ticks':>8}{'p50':>10}{'p99':>10}{'max':>10}{'late p99 ms':>12}"
        f"{'rate Hz':>10}{'frames/s':>9}{'plots/s':>9}{'p99 ratio':>10}"
    )
    ref = phases[0]
    for ph in phases:
        print(ph.row(None if ph is ref else ref))
    ratio = float(np.percentile(phases[1].ticks, 99) / np.percentile(ref.ticks, 99))
    drift = float(np.percentile(phases[2].ticks, 99) / np.percentile(ref.ticks, 99))
    print(
        f"plot updates applied by the browser: {applied:.1f} per second (pushed: {phases[1].plot_updates_per_s:.1f})"
    )
    print(
        f"p99 tick time with a browser / without: {ratio:.2f}x (target <= {TARGET_RATIO}x): "
        f"{'MET' if ratio <= TARGET_RATIO else 'NOT MET'}; without again / without: {drift:.2f}x"
    )
    print(
        f"median of the two browser-free p99s: {statistics.median([np.percentile(ph.ticks, 99) * 1e6 for ph in (phases[0], phases[2])]):.1f} us"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
