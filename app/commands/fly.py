"""``swingfree fly``: one headless flight, written to a flight folder with its metrics."""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path
from typing import Any

from app.config import load_config, overrides_from
from app.flight import CONTROLLERS, FlightResult, fly_sim
from app.recorder import write_log
from app.tables import metrics_table
from core.metrics import compute_metrics
from core.params import ParameterError
from core.scenarios import Scenario, apply_overrides, case

NAME = "fly"
HELP = "fly one headless flight and print its metrics table"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--case", type=int, default=1, help="paper case 1-4 (default 1)")
    p.add_argument("--controller", default="adaptive", help="adaptive or lqr (default adaptive)")
    p.add_argument("--duration", type=float, default=None, help="flight length in s (default: the case's)")
    p.add_argument("--out", default=None, help="flight folder (default: a new folder in the flight library)")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--mocap", choices=("sim", "zenoh"), default="sim", help="sim (default) or zenoh")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The case chosen on the command line with the config file's and ``--set``'s overrides applied."""
    config = load_config(args.config)
    overrides = overrides_from(config, args.assignments)
    if args.duration is not None:
        overrides["scenario.duration"] = args.duration
    return apply_overrides(case(args.case), overrides)


def flights_root(args: argparse.Namespace, config: dict[str, Any]) -> Path:
    return Path(args.flights or config.get("flights") or "flights")


def flight_folder(root: Path, scenario: str, controller: str, now: dt.datetime | None = None) -> Path:
    """``<root>/<UTC time>_<scenario>_<controller>/``, made unique if that name is taken."""
    stamp = (now or dt.datetime.now(dt.UTC)).strftime("%Y%m%dT%H%M%SZ")
    base = root / f"{stamp}_{scenario}_{controller}"
    folder, n = base, 1
    while folder.exists():
        n += 1
        folder = base.with_name(f"{base.name}-{n}")
    return folder


def write_flight(folder: Path, result: FlightResult, controller: str) -> dict[str, Any]:
    """Write ``flight.parquet`` and ``metrics.json`` into ``folder``; returns the metrics object."""
    df = result.recorder.frame()
    write_log(folder / "flight.parquet", df, result.metadata, result.recorder.events)
    metrics = compute_metrics(df, t0=float(result.metadata["t0"]))
    metrics["controller"] = controller
    metrics["scenario"] = result.metadata["scenario"]
    if "true_m_p" in df:
        metrics["true_m_p"] = float(df["true_m_p"].iloc[-1])
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    return metrics


def run(args: argparse.Namespace) -> int:
    if args.controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {args.controller!r} (known: {', '.join(CONTROLLERS)})")
    if args.duration is not None and not args.duration > 0:
        raise ParameterError(f"--duration must be positive, got {args.duration:g}")
    sc = scenario_from_args(args)
    if args.mocap == "zenoh":
        raise ParameterError("--mocap zenoh is not available in this build yet")
    result = fly_sim(sc, args.controller)
    folder = (
        Path(args.out)
        if args.out
        else flight_folder(flights_root(args, load_config(args.config)), sc.name, args.controller)
    )
    metrics = write_flight(folder, result, args.controller)
    print(metrics_table(metrics, f"{sc.name} / {args.controller}: {sc.duration:g} s simulated"))
    print(f"log: {folder / 'flight.parquet'}")
    return 0
