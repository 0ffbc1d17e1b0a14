"""``swingfree identify LOG...``: fit the plant parameters to recorded flights (``core.identify``)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

NAME = "identify"
HELP = "fit m_p, l and the drag coefficients to recorded flights; writes plant.toml"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logs", nargs="+", metavar="LOG", help="flight.parquet files or flight folders")
    p.add_argument("--json", action="store_true", help="print the estimates as JSON")
    p.add_argument(
        "--out", metavar="DIR", default=None, help="folder for plant.toml (default: current directory)"
    )


def run(args: argparse.Namespace) -> int:
    from app.replay.identified import (
        identification_json,
        identification_table,
        identify_paths,
        plant_toml,
    )

    logs, ident = identify_paths(args.logs)
    out = Path(args.out) if args.out else Path.cwd()
    out.mkdir(parents=True, exist_ok=True)
    target = out / "plant.toml"
    target.write_text(plant_toml(ident, [str(log.path) for log in logs]), encoding="utf-8")
    if args.json:
        print(json.dumps(identification_json(ident)))
        return 0
    # The lag needs the measured attitude; flight.parquet (core.log_schema) records none today.
    print(identification_table(ident, "attitude lag: not fitted (the logs have no attitude columns)"))
    print(f"plant: {target}")
    return 0
