"""``swingfree report LOG [LOG ...]``: the post-flight report, or a side-by-side comparison of several flights."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.recording.logfile import read_log

NAME = "report"
HELP = "post-flight report (self-contained HTML); several logs give a side-by-side comparison"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="flight.parquet files or flight folders")
    p.add_argument(
        "--out",
        metavar="FILE",
        default=None,
        help="HTML file (default: report.html next to a single log; comparison.html here for several)",
    )


def default_out(paths: list[Path]) -> Path:
    if len(paths) == 1:
        return paths[0].parent / "report.html"
    return Path("comparison.html")


def run(args: argparse.Namespace) -> int:
    from app.recording.report import write_report

    logs = [read_log(p) for p in args.logs]
    out = Path(args.out) if args.out else default_out([log.path for log in logs])
    write_report(logs, out)
    print(f"report: {out}")
    return 0
