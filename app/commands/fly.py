"""``swingfree fly``: one headless flight (computed in compiled code, or journaled while the station flies it),
then ``flight.parquet``, metrics and report."""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pyarrow as pa

from app.commands.mocap_bridge import add_ros2_arguments
from app.config import load_config, scenario_from_args
from app.recording.flight_result import flight_metadata
from app.recording.library import finish_flight, flight_folder, flights_root, recover_folder
from app.recording.log_writer import check_space
from app.recording.recorder import FlightRecorder, save_columns
from app.recording.tables import metrics_table
from app.recording.writing import write_flight
from app.sim.headless import EngineFlight, fly_engine, fly_sim
from app.sim.long_flight import write_compiled_flight
from app.station.settings import check_mission, live_settings_from_config
from core.engine import CONTROLLERS
from core.params import ParameterError
from core.scenarios import Scenario, validate

NAME = "fly"
HELP = "fly one headless flight and print its metrics table"

__all__ = ["flight_folder", "flights_root", "run", "scenario_from_args", "write_flight"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--case",
        default="1",
        help="paper case 1-4, slack (thrust cut, slack cable) or floor (floor to floor; default 1)",
    )
    p.add_argument("--controller", default="adaptive", help="adaptive or lqr (default adaptive)")
    p.add_argument("--duration", type=float, default=None, help="flight length in s (default: the case's)")
    p.add_argument("--out", default=None, help="flight folder (default: a new folder in the flight library)")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--mocap", choices=("sim", "zenoh", "ros2"), default="sim", help="sim (default), zenoh or ros2"
    )
    add_ros2_arguments(p)
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace the simulated flight to the wall clock (t = 0 at the log's started_at)",
    )
    p.add_argument("--no-report", action="store_true", help="skip report.html")
    p.add_argument(
        "--mission",
        default=None,
        metavar="FILE",
        help="fly the legs (and take-off, set-down) of a mission file (TOML; docs/interfaces.md)",
    )
    p.add_argument(
        "--from-sweep", default=None, metavar="DIR", help="fly row --row N of the sweep in DIR again"
    )
    p.add_argument(
        "--row", type=int, default=None, metavar="N", help="with --from-sweep: the row's flight number"
    )
    p.add_argument(
        "--foxglove",
        nargs="?",
        const="127.0.0.1:8765",
        default=None,
        metavar="[HOST:]PORT",
        help="serve the flight to Foxglove as it flies (WebSocket; default off, 127.0.0.1:8765 without a "
        "value; with --realtime, --mocap zenoh or --mavlink): scene, /tf, state, events, gains, kill/land/confirm",
    )
    p.add_argument(
        "--operator-token",
        metavar="FILE",
        default=None,
        help="with --foxglove: only Foxglove clients that present the token in FILE may change gains or act "
        "(a --foxglove HOST other than loopback turns it on too, with a token generated and printed)",
    )


def wall_clock_pacer() -> Callable[[float], None]:
    """A ``pace(t)`` for ``fly_sim`` that holds each tick until the wall clock reaches flight time ``t`` (s).

    It paces a simulated flight (which otherwise runs as fast as the machine allows) to real time, so it can
    be watched, or interrupted like a real one; ``t = 0`` is the moment this is called.
    """
    t_zero = time.monotonic()

    def pace(t: float) -> None:
        ahead = t - (time.monotonic() - t_zero)
        if ahead > 0.002:
            time.sleep(ahead)

    return pace


def start_recorder(folder: Path, metadata: dict[str, Any]) -> FlightRecorder:
    """A journaling recorder for a simulated flight (true state recorded) in ``folder``."""
    return FlightRecorder(with_truth=True, journal=folder, metadata=metadata)


def _sweep_row(args: argparse.Namespace) -> Scenario:
    """The scenario (and, into ``args``, the controller and the row's per-flight seed) of ``--from-sweep DIR
    --row N``, built as the sweep did."""
    from app.batch.sweep import row_flight

    if args.row is None or args.assignments or args.duration is not None:
        raise ParameterError(
            "--from-sweep DIR needs --row N and flies that row as it was (no --set, --duration)"
        )
    spec, _, settings = row_flight(Path(args.from_sweep), args.row)
    args.controller = spec.controller
    args.flight_seed = spec.seed  # the row's wind and mocap noise
    args.flight_settings = settings  # the sweep's [live] settings
    return spec.scenario


def run(args: argparse.Namespace) -> int:
    if getattr(args, "foxglove", None) is None:
        if getattr(args, "operator_token", None) is not None:
            raise ParameterError("--operator-token is for --foxglove (who may tune the flight from Foxglove)")
        return _run(args, None)
    watch, host = _start_foxglove(args)
    shown: list[bool] = []

    def on_station(station: Any) -> None:  # the address once the flight's station is there
        if not shown:
            shown.append(True)
            where = "127.0.0.1" if host in ("0.0.0.0", "::") else host
            where = f"[{where}]" if ":" in where else where
            print(f"foxglove: ws://{where}:{watch.port} (Foxglove WebSocket)", file=sys.stderr, flush=True)
        watch.attach(station)

    try:
        return _run(args, on_station)
    finally:
        watch.close()


def _start_foxglove(args: argparse.Namespace) -> tuple[Any, str]:
    """``--foxglove``: the server (``app.lab.foxglove_live``) before the flight, for a flight that flies in
    real time through the station; one-line errors for anything else."""
    from app.lab.foxglove_live import FoxgloveLive, foxglove_gate
    from transports.foxglove_link import parse_address
    from transports.foxglove_scene import check_vehicle

    host, port = parse_address(args.foxglove)
    live = args.mavlink or args.mocap in ("zenoh", "ros2")
    if not live and not args.realtime:
        raise ParameterError(
            "--foxglove watches a flight as it flies: add --realtime (or fly a vehicle: --mocap zenoh, --mavlink)"
        )
    config = load_config(args.config, args.assignments)
    vehicle = check_vehicle(args.vehicle or config.get("vehicle") or "quad1")
    gate, token = foxglove_gate(host, args.operator_token)
    if token is not None:
        print(
            f"swingfree fly: foxglove operator token: {token} (--foxglove {host}: Foxglove clients are viewers "
            "until they set the parameter swingfree.operator_token to it)",
            file=sys.stderr,
            flush=True,
        )
    ground_z = live_settings_from_config(config).supervision.ground_z if live else None
    return FoxgloveLive(vehicle, gate, ground_z=ground_z).start(host, port), host


def _run(args: argparse.Namespace, on_station: Callable[[Any], None] | None) -> int:
    """``fly`` itself; ``on_station`` (``--foxglove``): called with the station before its first tick."""
    if args.controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {args.controller!r} (known: {', '.join(CONTROLLERS)})")
    if args.duration is not None and not args.duration > 0:
        raise ParameterError(f"--duration must be positive, got {args.duration:g}")
    if args.mavlink and args.mocap == "ros2":
        raise ParameterError(
            "--mocap ros2 does not combine with --mavlink: run mocap-bridge --mocap ros2 beside it"
        )
    if args.mavlink:  # a live flight through an autopilot (or the test emulator)
        from app.station.mavlink_flight import run_fly_mavlink

        return run_fly_mavlink(args, on_station)
    if args.mission is not None and args.from_sweep is not None:
        raise ParameterError("--mission does not combine with --from-sweep")
    sc = scenario_from_args(args) if args.from_sweep is None else _sweep_row(args)
    validate(sc)
    if sc.mission is not None:
        if sc.limits != "vehicle":
            raise ParameterError("a mission flies through the station: it needs scenario.limits=vehicle")
        check_mission(sc, live_settings_from_config(load_config(args.config, args.assignments)), guard=True)
        other = [leg.controller for leg in sc.mission.legs if leg.controller not in (None, args.controller)]
        if other:
            raise ParameterError(
                f"a leg's controller {other[0]!r} differs from the flight's: not supported yet"
            )
    if on_station is not None and args.mocap == "sim" and sc.limits != "vehicle":
        raise ParameterError("--foxglove watches the station: it needs scenario.limits=vehicle (the default)")
    if sc.faults.any and (sc.limits != "vehicle" or args.mocap != "sim"):
        raise ParameterError(
            "scenario.mocap_* and payload_loss faults need the simulated plant with scenario.limits=vehicle"
        )
    if args.mocap in ("zenoh", "ros2"):
        from app.ground.live_flight import run_fly  # live mode: mocap in, cmd out over zenoh

        return run_fly(args, sc, on_station)
    folder = Path(args.out) if args.out else flight_folder(flights_root(args), sc.name, args.controller)
    seed = getattr(args, "flight_seed", 0)  # a sweep row's per-flight seed (wind, mocap noise)
    # A log the disk cannot hold is refused before the flight, not found out an hour into it (a journaled
    # flight may need its journal beside the log: the compiled one does not).
    ticks = math.floor(sc.duration * sc.control_rate + 1e-9) + 1
    check_space(folder, ticks, journaled=args.realtime or sc.faults.any or sc.mission is not None)
    started_at = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
    if (
        not args.realtime
    ):  # the chunks' Arrow memory back to the system as each is written (mimalloc keeps it)
        pa.set_memory_pool(pa.system_memory_pool())
    # the paper's model, unpaced: one compiled run (a sweep's row too, as the sweep flew it)
    if sc.limits == "paper" and not args.realtime:
        return _report(
            args, sc, folder, fly_in_engine(folder, sc, args.controller, started_at, not args.no_report, seed)
        )
    settings = None
    if sc.limits == "vehicle":  # supervised: the station's limits, modes, failsafes and command
        from app.station.sim_port import fly_supervised, write_supervised_compiled

        settings = getattr(args, "flight_settings", None)  # a sweep row's: the sweep's [live] settings
        if settings is None:
            settings = live_settings_from_config(load_config(args.config, args.assignments))
        # Unpaced, the compiled station flies it (its log written as it flies), unless only the station
        # can write its log.
        if not args.realtime:
            written = write_supervised_compiled(
                folder, sc, args.controller, settings, started_at, seed, not args.no_report
            )
            if written is not None:
                return _report(args, sc, folder, written.metrics)
        if args.realtime:  # load the compiled kernels first (seconds in a new process): t = 0 is started_at
            warm = dataclasses.replace(sc, duration=2.0 / sc.control_rate, disturbance=None, t0=0.0)
            fly_supervised(warm, args.controller, settings, FlightRecorder(with_truth=True), None)
            started_at = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
    rec = start_recorder(folder, flight_metadata(sc, args.controller, "sim", started_at))
    pace = wall_clock_pacer() if args.realtime else None
    try:
        if settings is not None:
            from app.station.sim_port import fly_supervised

            result = fly_supervised(sc, args.controller, settings, rec, pace, seed, on_station=on_station)
        else:
            result = fly_sim(sc, args.controller, rec, pace=pace)
    except KeyboardInterrupt:
        rec.abort()
        print(f"swingfree fly: {recover_folder(folder)}", file=sys.stderr)  # keep what was flown
        raise
    except BaseException:
        rec.abort()  # everything flown so far stays in the journal for 'swingfree recover'
        raise
    return _report(args, sc, folder, write_flight(folder, result, args.controller, report=not args.no_report))


def fly_in_engine(
    folder: Path, sc: Scenario, controller: str, started_at: str, report: bool, seed: int = 0
) -> dict[str, Any]:
    """Fly ``sc`` (the paper's model) in compiled code (``app.sim.long_flight``; ``seed`` a sweep row's),
    writing ``flight.parquet`` as it flies (no journal: nothing is in the air while it computes), then
    ``metrics.json`` and ``report.html``; returns the metrics. A mission's log from its whole record."""
    if sc.mission is not None:
        return save_engine_flight(folder, fly_engine(sc, controller, started_at, seed), report)
    written = write_compiled_flight(folder, sc, controller, started_at=started_at, seed=seed, report=report)
    assert written is not None  # nothing to refuse without accept
    return written.metrics


def save_engine_flight(folder: Path, flight: EngineFlight, report: bool) -> dict[str, Any]:
    """Write a flight the engine computed: ``flight.parquet`` from its arrays (no journal: nothing is in the
    air while it computes), ``metrics.json`` and ``report.html``; returns the metrics."""
    folder.mkdir(parents=True, exist_ok=True)
    modes = flight.arrays.modes if flight.arrays.modes is not None else flight.arrays.mode
    save_columns(folder / "flight.parquet", flight.columns(), modes, flight.metadata, flight.events)
    return finish_flight(folder, flight.metadata, report=report)


def _report(args: argparse.Namespace, sc: Scenario, folder: Path, metrics: dict[str, Any]) -> int:
    print(metrics_table(metrics, f"{sc.name} / {args.controller}: {sc.duration:g} s simulated"))
    print(f"log: {folder / 'flight.parquet'}")
    if (folder / "report.html").exists():
        print(f"report: {folder / 'report.html'}")
    return 0
