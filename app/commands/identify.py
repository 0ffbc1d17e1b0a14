"""``swingfree identify LOG...``: fit the plant parameters to recorded flights (``core.identify``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "identify"
HELP = "fit m_p, l, the drag coefficients (and the attitude lag) to recorded flights; writes plant.toml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="flight.parquet files or flight folders")
    p.add_argument("--json", action="store_true", help="print the estimates as JSON")
    p.add_argument(
        "--out", metavar="DIR", default=None, help="folder for plant.toml (default: current directory)"
    )


def run(args: argparse.Namespace) -> int:
    from app.recording.logfile import read_log
    from app.replay.identified import identification_json, identification_table, plant_toml
    from app.replay.identified_lag import identify_with_lag, lag_json, lag_note, lag_toml

    logs = [read_log(p) for p in args.logs]
    ident = identify_with_lag(logs)
    out = Path(args.out) if args.out else Path.cwd()
    out.mkdir(parents=True, exist_ok=True)
    target = out / "plant.toml"
    target.write_text(plant_toml(ident, [str(log.path) for log in logs]) + lag_toml(ident), encoding="utf-8")
    if args.json:
        print(json.dumps(identification_json(ident) | lag_json(ident)))
        return 0
    print(identification_table(ident, lag_note(ident)))
    print(f"plant: {target}")
    return 0
