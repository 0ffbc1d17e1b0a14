"""``swingfree suggest FLIGHT...``: gains proposed from the flights themselves (``app.batch.suggest``)."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

NAME = "suggest"
HELP = (
    "identify the plant from flights, tune on it and its intervals, propose gains only if they are "
    "predicted better"
)


#: The CLI's defaults (those of ``app.batch.suggest.suggest`` too; not imported from there, which loads the
#: engine, so that building the parser stays fast).
DEFAULT_TIME_LIMIT_S = 60.0
DEFAULT_SAMPLES = 4
LINE_INTERVAL = 5.0
LABELS = {"suggested.toml": "gains", "suggest.json": "json", "report.md": "report"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("flight_logs", nargs="+", metavar="FLIGHT", help="flight folders or flight.parquet files")
    p.add_argument(
        "--mission",
        default=None,
        metavar="FILE",
        help="tune for a mission file (TOML) instead of the last flight's own scenario",
    )
    p.add_argument(
        "--time-limit",
        type=float,
        default=DEFAULT_TIME_LIMIT_S,
        metavar="S",
        help=f"wall time of the whole run in s (default {DEFAULT_TIME_LIMIT_S:g})",
    )
    p.add_argument(
        "--samples",
        type=int,
        default=DEFAULT_SAMPLES,
        help=f"tuning plants: the identified one, then draws inside its intervals (default {DEFAULT_SAMPLES})",
    )
    p.add_argument("--popsize", type=int, default=None, help="CMA-ES candidates per generation")
    p.add_argument("--seed", type=int, default=0, help="seed of the plant draws and the search (default 0)")
    p.add_argument(
        "--out", required=True, metavar="DIR", help="folder for suggested.toml, suggest.json, report.md"
    )


class _Lines:
    """Progress on stderr: one line rewritten on a terminal; otherwise a line every ``LINE_INTERVAL`` s of the
    search only, which starts once every input has been read and checked (so that bad input stays one line)."""

    def __init__(self) -> None:
        self.tty = sys.stderr.isatty()
        self.last = -1e9

    def __call__(self, fraction: float, line: str) -> None:
        if self.tty:
            sys.stderr.write(f"\r{100 * fraction:3.0f} % {line}\x1b[K")
        elif line.startswith("tuning:") and time.monotonic() - self.last >= LINE_INTERVAL:
            self.last = time.monotonic()
            sys.stderr.write(f"{100 * fraction:3.0f} % {line}\n")
        sys.stderr.flush()

    def clear(self) -> None:
        """End the rewritten line (before the result, or the one-line error)."""
        if self.tty:
            sys.stderr.write("\r\x1b[K")
            sys.stderr.flush()


def _t_a(m: Any, axis: str) -> str:
    if m is None:
        return "-"
    v = m["T_a"][axis]
    return "not settled" if v is None else f"{v:.3f}"


def run(args: argparse.Namespace) -> int:
    from app.batch.suggest import suggest
    from core.metrics import AXES

    lines = _Lines()
    try:
        result = suggest(
            args.flight_logs,
            args.out,
            mission=args.mission,
            time_limit_s=args.time_limit,
            seed=args.seed,
            samples=args.samples,
            popsize=args.popsize,
            progress=lines,
        )
    finally:
        lines.clear()
    print(result.message)
    cur, sug = result.predicted["current"], result.predicted["suggested"]
    print(f"predicted on the identified plant ({result.trials} candidates in {result.wall_s:.1f} s):")
    print(f"  {'T_a (s)':<10} {'flown':>12} {'current':>12} {'suggested':>12}")
    for axis in AXES:
        flown = result.flown[axis]
        shown = "not settled" if flown is None else f"{flown:.3f}"
        print(f"  {axis:<10} {shown:>12} {_t_a(cur, axis):>12} {_t_a(sug, axis):>12}")
    objective = "-" if sug is None else f"{sug['objective_s']:.3f}"
    print(f"  {'objective':<10} {'':>12} {cur['objective_s']:>12.3f} {objective:>12}")
    for name, label in LABELS.items():
        if name in result.files:
            print(f"{label}: {result.files[name]}")
    return 0
