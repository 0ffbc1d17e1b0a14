"""``swingfree export LOG --format csv|mcap``: a flight log as CSV, or as MCAP for Foxglove (3D scene, plots)."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.recording.logfile import read_log

NAME = "export"
HELP = "export a flight log as CSV or as MCAP (Foxglove: 3D scene, plots, events)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="flight.parquet, or a flight folder")
    p.add_argument("--format", choices=("csv", "mcap"), default="csv", help="csv (default) or mcap")
    p.add_argument("--out", metavar="FILE", default=None, help="output file (default: next to the log)")


def run(args: argparse.Namespace) -> int:
    from app.recording.export import export

    log = read_log(args.log)
    out = Path(args.out) if args.out else log.path.with_suffix(f".{args.format}")
    export(log, args.format, out, vehicle=args.vehicle)
    print(f"{args.format}: {out} ({len(log.frame)} ticks)")
    return 0
