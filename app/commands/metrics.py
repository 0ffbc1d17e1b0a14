"""``swingfree metrics LOG``: recompute the paper's metrics from a recorded flight."""

from __future__ import annotations

import argparse
import json

from app.recording.logfile import read_log
from app.recording.tables import metrics_table
from core.metrics import compute_metrics

NAME = "metrics"
HELP = "metrics (T_a, sigma_d, M_r) of a recorded flight"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("log", help="flight.parquet, or a flight folder")
    p.add_argument("--json", action="store_true", help="print the metrics.json object")
    p.add_argument("--t0", type=float, default=None, help="metrics start in s (default: the log's t0)")
    p.add_argument("--window", default="steady", help="steady (default) or tail:S")


def run(args: argparse.Namespace) -> int:
    log = read_log(args.log)
    t0 = float(log.metadata.get("t0", 0.0)) if args.t0 is None else args.t0
    m = compute_metrics(log.measured, t0=t0, window=args.window)
    m["controller"] = log.metadata.get("controller")
    m["scenario"] = log.metadata.get("scenario")
    if "true_m_p" in log.frame:
        m["true_m_p"] = float(log.frame["true_m_p"].iloc[-1])
    if args.json:
        print(json.dumps(m, indent=2))
    else:
        print(metrics_table(m, f"{m['scenario']} / {m['controller']}: {log.path}"))
    return 0
