"""``swingfree fly --mocap zenoh``: one headless live flight, the station on zenoh mocap, recorded as usual.

The loop itself is ``app.station.station.Station`` on the zenoh port (``app.station.zenoh_port``); this
module runs it for ``sc.duration`` s of flight time from the first accepted mocap sample and writes the
flight folder.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from app.recording.flight_result import FlightResult, flight_metadata
from app.recording.recorder import FlightRecorder
from app.station.process import ensure_log_handler, use_realtime_scheduler
from app.station.settings import LiveSettings, live_settings_from_config
from app.station.station import NoMocapError, RecorderFactory, Station
from app.station.zenoh_port import open_live
from core.controllers.base import Measurement
from core.scenarios import Scenario

log = logging.getLogger("swingfree.live")


def fly_live(
    sc: Scenario,
    controller_name: str,
    *,
    vehicle: str,
    connect: list[str],
    listen: list[str],
    zenoh_config: str | None = None,
    settings: LiveSettings,
    make_recorder: RecorderFactory,
    mocap_source: Any = None,
    on_station: Callable[[Station], None] | None = None,
) -> tuple[Station, FlightRecorder]:
    """Fly ``sc.duration`` s of flight time (from the first accepted mocap sample) on live data.

    Ctrl-C ends the flight early and keeps what was recorded. ``NoMocapError`` if no valid mocap arrived
    within ``settings.supervision.wait_for_mocap_s``. ``on_station(station)``: called once before the loop
    runs.
    """
    ensure_log_handler()
    if settings.realtime_priority:
        use_realtime_scheduler(settings.realtime_priority)
    with open_live(
        sc,
        controller_name,
        settings,
        vehicle=vehicle,
        connect=connect,
        listen=listen,
        zenoh_config=zenoh_config,
        make_recorder=make_recorder,
        mocap_source=mocap_source,
        # Through the mailbox: ticking in the zenoh callback thread (direct_mocap=True, Station.take_mocap)
        # saves the hand-over, but in alternated runs of benchmarks/mocap_latency.py with the steady tick it
        # was not clearly faster (0.16-0.28 ms above the echo against 0.17-0.36), and it bypasses the
        # mailbox's bound and its counted drops.
        direct_mocap=False,
    ) as live:
        loop = live.loop
        if on_station is not None:
            on_station(loop)
        log.info("live: waiting for mocap on swingfree/%s/mocap", vehicle)
        try:
            loop.run(duration=sc.duration, wait_for_mocap=settings.supervision.wait_for_mocap_s)
        except KeyboardInterrupt:
            if loop.recorder is None:
                raise
            log.warning("interrupted: keeping the flight recorded so far")
    c = loop.snapshot_counters()
    rejected = ", ".join(f"{k} {v}" for k, v in sorted(c["rejected"].items())) or "none"
    log.info(
        "live: %d mocap received, %d accepted, dropped: %s; %d cmd sent (%d by the watchdog)",
        c["mocap_received"],
        c["mocap_accepted"],
        rejected,
        c["cmd_sent"],
        c["watchdog_ticks"],
    )
    if loop.recorder is None:
        raise NoMocapError("no valid mocap arrived: nothing was recorded")
    return loop, loop.recorder


def run_fly(args: Any, sc: Scenario, on_station: Callable[[Station], None] | None = None) -> int:
    """``swingfree fly --mocap zenoh``: the headless live flight, recorded into a flight folder as usual
    (``on_station``: as ``fly_live``'s)."""
    import datetime as dt
    from pathlib import Path

    from app.config import load_config
    from app.lab.ros2_in import mocap_source_from_args
    from app.recording.library import flight_folder, flights_root
    from app.recording.tables import metrics_table
    from app.recording.writing import write_flight

    config = load_config(args.config, getattr(args, "assignments", None))
    settings = live_settings_from_config(config)
    vehicle = args.vehicle or config.get("vehicle") or "quad1"
    folder = Path(args.out) if args.out else flight_folder(flights_root(args), sc.name, args.controller)

    made: list[FlightRecorder] = []

    def make_recorder(first: Measurement) -> FlightRecorder:
        started_at = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
        meta = flight_metadata(sc, args.controller, "zenoh", started_at)
        meta.update(q0=list(first.q), vehicle=vehicle, live={"settings": settings.describe()})
        made.append(FlightRecorder(with_truth=False, journal=folder, metadata=meta))
        return made[-1]

    try:
        loop, rec = fly_live(
            sc,
            args.controller,
            vehicle=vehicle,
            connect=list(args.zenoh_connect),
            listen=list(args.zenoh_listen),
            zenoh_config=getattr(args, "zenoh_config", None),
            settings=settings,
            make_recorder=make_recorder,
            mocap_source=mocap_source_from_args(args),  # --mocap ros2
            on_station=on_station,
        )
    except BaseException:
        for rec in made:
            rec.abort()  # the journal stays for 'swingfree recover'
        raise
    meta = dict(rec.metadata)
    meta["live"] = {"settings": settings.describe(), "counters": loop.snapshot_counters()}
    if loop.ended_at is not None and sc.mission is None:  # the station's own landing follows the flight
        meta["metrics_until"] = loop.ended_at
    t_end = rec.t_last if math.isfinite(rec.t_last) else 0.0
    metrics = write_flight(
        folder, FlightResult(recorder=rec, metadata=meta), args.controller, report=not args.no_report
    )
    print(metrics_table(metrics, f"{sc.name} / {args.controller}: {t_end:.1f} s live over zenoh ({vehicle})"))
    print(f"log: {folder / 'flight.parquet'}")
    if (folder / "report.html").exists():
        print(f"report: {folder / 'report.html'}")
    return 0
