"""``swingfree flights``: the flight library, one line per flight (start, scenario, controller, source, T_a)."""

from __future__ import annotations

import argparse
import json

from app.recording.library import FlightSummary, flights_root, list_flights, summary_json
from core.metrics import AXES

NAME = "flights"
HELP = "list the flights in the flight library (--flights DIR, config key 'flights', default ./flights)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print a JSON array of flights")


def _num(v: float | None, digits: int = 2) -> str:
    return "not settled" if v is None else f"{v:.{digits}f}"


def table(flights: list[FlightSummary]) -> str:
    head = (
        f"{'started (UTC)':<29} {'scenario':<9} {'controller':<10} {'source':<6} {'dur (s)':>8}  "
        + " ".join(f"{'T_a ' + a:>11}" for a in AXES)
        + "  status / folder"
    )
    lines = [head]
    for s in flights:
        t_a = " ".join(f"{_num(s.T_a.get(a)) if s.T_a else '?':>11}" for a in AXES)
        dur = "?" if s.duration is None else f"{s.duration:.2f}"
        lines.append(
            f"{(s.started_at or '?'):<29} {(s.scenario or '?'):<9} {(s.controller or '?'):<10} "
            f"{(s.source or '?'):<6} {dur:>8}  {t_a}  {s.status if s.status != 'ok' else ''} {s.folder}".rstrip()
        )
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    root = flights_root(args)
    flights = list_flights(root)
    if args.json:
        print(json.dumps([summary_json(s) for s in flights], indent=2))
    elif not flights:
        print(f"no flights in {root}")
    else:
        print(f"{len(flights)} flight(s) in {root}")
        print(table(flights))
    return 0
