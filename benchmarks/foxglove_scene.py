"""Foxglove scene cost: microseconds to build and encode one ``SceneUpdate`` (issue 26), and the MCAP export.

Prints, best and median of ``--repeats`` rounds of ``--frames`` frames each (a moving 41-point trail, so every
frame brings a new trail point as in flight; floor, force, target drawn):
- ``scene_update(frame).encode()`` with a taut and with a slack cable;
- ``frame_transforms(frame).encode()`` and one ``state_message`` as compact JSON;
- with ``--log DIR``, the wall time and size of ``swingfree export DIR --format mcap`` in this process.
Target: a few tens of microseconds per scene update, so that the live server draws at 30-60 Hz beside the loop.
Usage: .venv/bin/python benchmarks/foxglove_scene.py [--frames 400] [--repeats 9] [--log FLIGHT_DIR]
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from transports.foxglove_scene import SceneFrame, frame_transforms, scene_update, state_message


def frames(n: int, slack: bool) -> list[SceneFrame]:
    out = []
    for k in range(n):
        trail = tuple((0.01 * (k + i), 0.001 * (k + i), -1.7) for i in range(41))
        out.append(
            SceneFrame(
                t_ns=1_700_000_000_000_000_000 + k * 20_000_000,
                vehicle="quad1",
                quad=trail[-1],
                attitude=(0.99, 0.05, 0.05, 0.0),
                payload=(0.15, 0.2, -2.78),
                slack=slack,
                target=(0.5, -1.0, -1.7),
                force=(0.3, 0.2, 10.6),
                trail=trail,
                ground_z=-3.2,
            )
        )
    return out


def per_call_us(
    fn: Callable[[SceneFrame], object], fs: list[SceneFrame], repeats: int
) -> tuple[float, float]:
    rounds = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for f in fs:
            fn(f)
        rounds.append((time.perf_counter() - t0) / len(fs) * 1e6)
    return min(rounds), statistics.median(rounds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--log", default=None, help="a flight folder to export as MCAP")
    args = ap.parse_args()
    for slack in (False, True):
        fs = frames(args.frames, slack)
        best, med = per_call_us(lambda f: scene_update(f).encode(), fs, args.repeats)
        size = len(scene_update(fs[0]).encode())
        print(
            f"scene_update + encode ({'slack' if slack else 'taut'} cable): {best:.1f} us best, {med:.1f} us median, {size} B"
        )
    fs = frames(args.frames, False)
    best, med = per_call_us(lambda f: frame_transforms(f).encode(), fs, args.repeats)
    print(f"frame_transforms + encode: {best:.1f} us best, {med:.1f} us median")

    def state(f: SceneFrame) -> bytes:
        q = (*f.quad, 0.05, -0.02)
        msg = state_message(1.0, q, (0.0,) * 5, f.target, f.force, 0.07, "track", 1)
        return json.dumps(msg, separators=(",", ":")).encode()

    best, med = per_call_us(state, fs, args.repeats)
    print(f"state_message + JSON: {best:.1f} us best, {med:.1f} us median")
    if args.log:
        from app.recording.export import export
        from app.recording.logfile import read_log

        log = read_log(args.log)
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "flight.mcap"
            t0 = time.perf_counter()
            export(log, "mcap", out)
            wall = time.perf_counter() - t0
            print(
                f"export {args.log} ({len(log.frame)} ticks): {wall:.2f} s, {out.stat().st_size / 1e6:.2f} MB"
            )


if __name__ == "__main__":
    main()
