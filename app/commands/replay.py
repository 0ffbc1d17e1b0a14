"""``swingfree replay FLIGHT``: re-fly a recorded flight (counterfactual replay) or run its law open loop."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "replay"
HELP = "re-fly a recorded flight on the simulator (with --set/--controller changes), or --open-loop"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("flight", metavar="FLIGHT", help="a flight folder or its flight.parquet")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--controller", default=None, help="adaptive or lqr (default: the recorded one)")
    p.add_argument(
        "--plant",
        default=None,
        metavar="identified|logged|FILE",
        help="plant to fly: identified from the flight (default for live flights), the logged one "
        "(default for simulated flights) or a [plant] TOML file",
    )
    p.add_argument("--out", default=None, metavar="DIR", help="flight folder (default: a new library folder)")
    p.add_argument(
        "--open-loop",
        action="store_true",
        help="run the control law on the recorded measurements and compare its forces with the recorded ones",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--no-report", action="store_true", help="skip report.html")


def run(args: argparse.Namespace) -> int:
    from app.recording.logfile import read_log
    from app.replay.closed_loop import parse_overrides

    overrides = parse_overrides(args.assignments)
    if args.open_loop:
        from app.replay.open_loop import open_loop

        if args.plant is not None:
            from core.params import ParameterError

            raise ParameterError("--open-loop flies no plant: --plant does not apply")
        result = open_loop(read_log(args.flight), overrides, args.controller)
        if args.json:
            print(json.dumps({"ticks": result.ticks, "max_force_diff_N": result.max_force_diff}))
            return 0
        print(f"open loop: {result.ticks} ticks of the law on the recorded measurements")
        print(
            f"max |f_replayed - f_recorded| = {result.max_force_diff:.3g} N (at t = {result.max_at_t:.3f} s)"
        )
        rms = ", ".join(f"{k} {v:.3g}" for k, v in result.rms_force_diff.items())
        print(f"RMS difference per axis (N): {rms}")
        if result.skipped:
            modes = ", ".join(f"{m} {n}" for m, n in sorted(result.skipped.items()))
            print(f"ticks without the law (not compared): {modes}")
        return 0
    from app.recording.library import flights_root
    from app.recording.tables import metrics_table
    from app.replay.closed_loop import replay_flight
    from app.replay.model_error import model_error

    original = read_log(args.flight)
    root = flights_root(args) if args.flights else None
    folder = replay_flight(
        args.flight,
        overrides,
        args.controller,
        args.plant,
        out=root,
        into=Path(args.out) if args.out else None,
        report=not args.no_report,
    )
    replayed = read_log(folder)
    error = model_error(original, replayed)
    metrics = json.loads((folder / "metrics.json").read_text())
    if args.json:
        print(json.dumps({"folder": str(folder), "metrics": metrics, "difference": error}))
        return 0
    print(metrics_table(metrics, f"replay of {original.path.parent.name}"))
    rp = error["rms_position_m"]
    print(
        f"difference from the recorded flight: RMS position x {rp['x']:.3g} m, y {rp['y']:.3g} m, "
        f"z {rp['z']:.3g} m; largest distance {error['max_position_m']:.3g} m"
    )
    print(f"log: {folder / 'flight.parquet'}")
    if (folder / "report.html").exists():
        print(f"report: {folder / 'report.html'}")
    return 0
