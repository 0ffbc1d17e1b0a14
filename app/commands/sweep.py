"""``swingfree sweep``: a grid (``--vary``) and/or Monte Carlo (``--random``) of flights through the engine."""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path

from app.batch.engines import ENGINES, make_engine
from app.batch.progress import Progress
from app.batch.spec import SweepSpec, parse_random, parse_vary
from app.config import load_config, load_mission, overrides_from
from app.station.settings import live_table
from core.engine import CONTROLLERS
from core.params import ParameterError

NAME = "sweep"
HELP = "fly a grid or Monte Carlo of flights through the compiled engine into one table"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--case", default="1", help="paper case 1-4, slack or floor (default 1)")
    p.add_argument(
        "--mission",
        default=None,
        metavar="FILE",
        help="every flight flies the legs (and take-off, set-down) of a mission file (TOML)",
    )
    p.add_argument("--controller", default="adaptive", help="adaptive or lqr (default adaptive)")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="K=V")
    p.add_argument("--duration", type=float, default=None, help="flight length in s (default: the case's)")
    p.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="NAME=SPEC",
        help="A:B:N or V1,V2,...; several form a grid",
    )
    p.add_argument(
        "--random",
        action="append",
        default=[],
        metavar="NAME=DIST",
        help="U(lo,hi), LogU(lo,hi) or N(mu,sigma)",
    )
    p.add_argument(
        "--samples", type=int, default=1, help="draws of the --random names per grid point (default 1)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the draws and of the flights (default 0)")
    p.add_argument(
        "--out", default=None, metavar="DIR", help="output folder (default sweeps/<UTC time>_caseN)"
    )
    p.add_argument("--engine", default="local", help="local (default) or dask")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler, tcp://HOST:8786")
    p.add_argument(
        "--chunk", type=int, default=None, help="flights per engine task (default 256 local, 2000 dask)"
    )
    p.add_argument("--no-report", action="store_true", help="skip sweep.html")


def sweep_spec_from_args(args: argparse.Namespace) -> SweepSpec:
    """The sweep the command line asks for; ``ParameterError`` / ``ConfigError`` on a bad one."""
    if args.controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {args.controller!r} (known: {', '.join(CONTROLLERS)})")
    if args.engine not in ENGINES:
        raise ParameterError(f"unknown engine {args.engine!r} (known: {', '.join(ENGINES)})")
    if args.duration is not None and not args.duration > 0:
        raise ParameterError(f"--duration must be positive, got {args.duration:g}")
    if args.samples < 1:
        raise ParameterError(f"--samples must be at least 1, got {args.samples}")
    if args.samples > 1 and not args.random:
        raise ParameterError("--samples needs at least one --random NAME=DIST")
    config = load_config(args.config, args.assignments)
    base = overrides_from(config, args.assignments)
    if args.duration is not None:
        base["scenario.duration"] = args.duration
    return SweepSpec(
        case=int(args.case) if args.case.strip().isdigit() else args.case.strip(),
        controller=args.controller,
        base=base,
        vary=tuple(parse_vary(t) for t in args.vary),
        random=tuple(parse_random(t) for t in args.random),
        samples=args.samples,
        seed=args.seed,
        live=live_table(config),
        mission=load_mission(Path(args.mission)) if args.mission is not None else None,
    )


def run(args: argparse.Namespace) -> int:
    from app.batch.sweep import REPORT, SPEC_FILE, TABLE, run_sweep  # loads the engine

    spec = sweep_spec_from_args(args)
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    out = Path(args.out) if args.out else Path("sweeps") / f"{stamp}_case{spec.case}"
    if args.chunk is not None and args.chunk < 1:
        raise ParameterError(f"--chunk must be at least 1, got {args.chunk}")
    engine = make_engine(args.engine, args.scheduler)
    if args.chunk is not None:
        engine.chunk = args.chunk
    progress = Progress(spec.n_flights)
    try:
        result = run_sweep(spec, engine, out, on_progress=progress.update, report=not args.no_report)
    except KeyboardInterrupt:
        progress.close()
        print(f"swingfree sweep: interrupted, finished rows kept in {out / TABLE} (partial)", file=sys.stderr)
        raise
    finally:
        engine.close()
    progress.close()
    info = result.spec
    print(
        f"{info['flights_done']} flights in {info['wall_s']:g} s ({info['flights_per_s']} flights/s, "
        f"{info['simulated_s_per_wall_s']} simulated s per wall s)"
    )
    print(f"table: {out / TABLE}")
    print(f"spec: {out / SPEC_FILE}")
    if (out / REPORT).exists():
        print(f"report: {out / REPORT}")
    return 0
