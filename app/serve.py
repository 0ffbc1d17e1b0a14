"""The ground station: the control loop (``app.session``) wired to the browser dashboard (``web.dashboard``).

This is the composition root of ``swingfree serve``: it picks the measurement port (the simulated plant; a
live driver later), the flight library, the config file's starting gains and plant, and the viser server.
"""

from __future__ import annotations

import argparse
import ipaddress
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from types import FrameType

import viser

from app.commands.fly import write_flight
from app.config import load_config, overrides_from
from app.flight import CONTROLLERS, make_plant
from app.library import flight_folder, flights_root
from app.session import SPEEDS, Session, SimPort
from core.params import ParameterError
from core.scenarios import Scenario, apply_overrides, case
from web.dashboard import Dashboard

LIVE_NOT_READY = (
    "live mode (--mocap zenoh) is not available in the dashboard yet; "
    "run 'swingfree serve' for the simulated plant"
)


@dataclass
class GroundStation:
    """A running ground station: viser server, control loop and dashboard. ``close`` stops all three."""

    server: viser.ViserServer
    session: Session
    dashboard: Dashboard

    @property
    def port(self) -> int:
        return self.server.get_port()

    def close(self) -> None:
        self.dashboard.close()
        self.session.close()
        self.server.stop()


def is_loopback(host: str) -> bool:
    """True if ``host`` only accepts connections from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def start_ground_station(
    host: str = "127.0.0.1",
    port: int = 8080,
    flights: Path = Path("flights"),
    scenario: Scenario | None = None,
    speed: str = "real time",
) -> GroundStation:
    """Start the loop on the simulated plant and the dashboard on ``host:port`` (0: any free port)."""
    sc = scenario if scenario is not None else case(1)
    session = Session(SimPort(make_plant), flights, write_flight, flight_folder, scenario=sc, speed=speed)
    server = viser.ViserServer(host=host, port=port, label="swingfree", verbose=False)
    try:
        dashboard = Dashboard(server, session, CONTROLLERS, tuple(SPEEDS), initial=sc)
    except BaseException:
        server.stop()
        raise
    session.run_in_thread()
    dashboard.start()
    return GroundStation(server, session, dashboard)


def serve(args: argparse.Namespace) -> int:
    """``swingfree serve``: run until Ctrl-C or SIGTERM."""
    if args.mocap == "zenoh":
        raise ParameterError(LIVE_NOT_READY)
    if not 0 <= args.port <= 65535:
        raise ParameterError(f"--port must be in 0-65535, got {args.port}")
    config = load_config(args.config)
    scenario = apply_overrides(case(1), overrides_from(config, []))
    root = flights_root(args, config)
    if not is_loopback(args.host):
        print(
            f"swingfree serve: warning: --host {args.host} opens the dashboard to the network: "
            "anyone who can reach this machine can fly the vehicle",
            file=sys.stderr,
        )
    station = start_ground_station(args.host, args.port, root, scenario)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    note = "" if station.port == args.port or args.port == 0 else f" (port {args.port} was taken)"
    print(f"swingfree ground station: http://{shown}:{station.port}{note}", flush=True)
    print(f"simulated plant; flights are saved in {root}/; Ctrl-C to stop", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        print(
            "swingfree serve: stopping (a flight in the air is ended and saved)", file=sys.stderr, flush=True
        )
        station.close()
    return 0
