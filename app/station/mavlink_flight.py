"""One flight through the MAVLink vehicle port: ``fly_mavlink``, and ``swingfree fly --mavlink URL``.

``fly_mavlink`` flies the station wired by ``app.station.mavlink_port.open_mavlink_live`` for the scenario's
duration and asks the autopilot for ``mavlink.on_end`` at the end; ``run_fly_mavlink`` is the command:
settings from the config and ``--set``, the flight, its log, report and the hover throttle it implies.
"""

from __future__ import annotations

import argparse
import datetime as dt
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from app.config import load_config
from app.recording.flight_result import FlightResult, flight_metadata
from app.recording.recorder import FlightRecorder
from app.station.mavlink_bridge import MavlinkBridge
from app.station.mavlink_port import open_mavlink_live
from app.station.mavlink_settings import (
    MavlinkSettings,
    live_settings_for_mavlink,
    settings_from,
    split_mavlink_assignments,
)
from app.station.process import ensure_log_handler
from app.station.settings import LiveSettings, check_mission
from app.station.station import NoMocapError, Station
from core.autopilot import AutopilotStatus
from core.controllers.base import Measurement
from core.scenarios import Scenario, validate
from transports.mavlink_protocol import MavlinkLinkError

log = logging.getLogger("swingfree.mavlink")


@dataclass
class MavlinkFlight:
    """What ``fly_mavlink`` returns: the loop, the bridge, the recorder (None if the loop never started)."""

    loop: Station
    bridge: MavlinkBridge
    recorder: FlightRecorder | None
    link_counters: dict[str, int]
    status: AutopilotStatus


def fly_mavlink(
    sc: Scenario,
    controller_name: str,
    url: str,
    settings: MavlinkSettings,
    live: LiveSettings,
    *,
    make_recorder: Callable[[Measurement], FlightRecorder] | None = None,
    zenoh: dict[str, Any] | None = None,
    on_station: Callable[[Station], None] | None = None,
) -> MavlinkFlight:
    """Fly ``sc.duration`` s (flight time, from the first measurement after arming) through ``url``.

    Ctrl-C ends the flight early and keeps the record; ``on_end`` is asked of the autopilot either way.
    ``on_station(station)``: called once before the loop runs (``fly --foxglove``).
    """
    ensure_log_handler()
    if not logging.getLogger().handlers and not log.handlers:
        handler = logging.StreamHandler()
        handler.setFormatter(logging.Formatter("swingfree: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)
    with open_mavlink_live(
        sc, controller_name, url, settings, live, make_recorder=make_recorder, zenoh=zenoh
    ) as ml:
        loop, link = ml.loop, ml.link
        if on_station is not None:
            on_station(loop)
        try:
            loop.run(duration=sc.duration, wait_for_mocap=settings.wait_s)
        except NoMocapError:
            st = link.status()
            how = "" if settings.arm else " (arm it and switch the mode, or set mavlink.arm=true)"
            if ml.mailbox.gate.is_set():
                raise MavlinkLinkError(
                    f"no measurement reached the loop within {settings.wait_s:g} s"
                ) from None
            raise MavlinkLinkError(
                f"the autopilot was not armed in offboard within {settings.wait_s:g} s{how}: it reports "
                f"{'armed' if st.armed else 'disarmed'}, mode {st.mode or 'unknown'}"
            ) from None
        except KeyboardInterrupt:
            if loop.recorder is None:
                raise
            log.warning("interrupted: keeping the flight recorded so far")
        finally:
            ml.bridge.finish()
            time.sleep(0.2)  # let the request and its acknowledgement cross before the link closes
        return MavlinkFlight(loop, ml.bridge, loop.recorder, link.counters(), link.status())


def run_fly_mavlink(args: argparse.Namespace, on_station: Callable[[Station], None] | None = None) -> int:
    """``swingfree fly --mavlink URL [--mocap zenoh]``: one live flight through an autopilot (``on_station``:
    as ``fly_mavlink``'s)."""
    from app.config import scenario_from_args
    from app.recording.library import flight_folder, flights_root
    from app.recording.tables import metrics_table
    from app.recording.writing import write_flight

    rest, mav_overrides = split_mavlink_assignments(list(args.assignments))
    config = load_config(args.config, getattr(args, "assignments", None))
    settings = settings_from(config, mav_overrides)
    live = live_settings_for_mavlink(config, settings)
    sc = scenario_from_args(argparse.Namespace(**{**vars(args), "assignments": rest}))
    validate(sc)
    check_mission(sc, live, guard=True)
    folder = Path(args.out) if args.out else flight_folder(flights_root(args), sc.name, args.controller)
    vehicle = args.vehicle or config.get("vehicle") or "quad1"
    zenoh = None
    if args.mocap == "zenoh":
        zenoh = {
            "vehicle": vehicle,
            "connect": list(args.zenoh_connect),
            "listen": list(args.zenoh_listen),
            "config": getattr(args, "zenoh_config", None),
        }
    meta_extra = {
        "mavlink": {**settings.describe(), "url": args.mavlink},
        "live": {"settings": live.describe()},
        "vehicle": vehicle,
        "measurements": "zenoh" if zenoh else "mavlink",
    }

    def make_recorder(first: Measurement) -> FlightRecorder:
        started_at = dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds")
        meta = flight_metadata(sc, args.controller, "mavlink", started_at)
        meta.update(q0=list(first.q), **meta_extra)
        return FlightRecorder(with_truth=False, journal=folder, metadata=meta)

    flight = fly_mavlink(
        sc, args.controller, args.mavlink, settings, live, make_recorder=make_recorder, zenoh=zenoh,
        on_station=on_station,
    )  # fmt: skip
    rec = flight.recorder
    if rec is None:
        raise MavlinkLinkError("nothing was recorded")
    hover = flight.bridge.hover_estimate()
    meta = dict(rec.metadata)
    meta["mavlink"] = {
        **meta_extra["mavlink"],
        "autopilot": flight.status.autopilot,
        "counters": flight.link_counters,
        "hover_estimate": hover,
    }
    meta["live"] = {"settings": live.describe(), "counters": flight.loop.snapshot_counters()}
    if flight.loop.ended_at is not None and sc.mission is None:  # the station's own landing follows
        meta["metrics_until"] = flight.loop.ended_at
    t_end = rec.t_last if math.isfinite(rec.t_last) else 0.0
    metrics = write_flight(
        folder, FlightResult(recorder=rec, metadata=meta), args.controller, report=not args.no_report
    )
    c = flight.link_counters
    title = f"{sc.name} / {args.controller}: {t_end:.1f} s through MAVLink ({flight.status.autopilot})"
    print(metrics_table(metrics, title))
    print(
        f"mavlink: {c['commands_sent']} attitude targets sent, {c['heartbeats_received']} autopilot heartbeats, "
        f"{c['mocap_sent']} mocap forwarded, {c['bad_messages']} bad messages"
    )
    if hover is not None:
        print(
            f"hover throttle implied by this flight: {hover['hover_throttle']:.3f} (configured hover_thrust "
            f"{live.supervision.hover_thrust:.3f}; set [live] hover_thrust, and PX4 MPC_THR_HOVER / ArduPilot MOT_THST_HOVER)"
        )
    print(f"log: {folder / 'flight.parquet'}")
    if (folder / "report.html").exists():
        print(f"report: {folder / 'report.html'}")
    return 0
