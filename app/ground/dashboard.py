"""The ground station: a control loop wired to the browser dashboard (``web.dashboard``).

This is the composition root of ``swingfree serve``: it picks the loop (``app.station.sim_session.Session``
on the simulated plant; ``app.station.live_station.LiveStation`` for a live vehicle, with mocap over zenoh and/or an
autopilot over MAVLink; both fly ``app.station.station.Station``), the flight library, the scenario
(``--case``, ``--set``, config: target, gains, plant), and the viser server.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

import viser

from app.config import load_config, load_mission, overrides_from, with_mission
from app.lab.ros2_in import mocap_source_from_args
from app.recording.library import flight_folder, flights_root
from app.recording.library_port import FlightLibrary
from app.recording.writing import write_flight
from app.station.live_station import AutopilotHooks, LiveStation
from app.station.mailbox import GatedMailbox
from app.station.session_requests import SPEEDS
from app.station.settings import LiveSettings, check_mission, live_settings_from_config
from app.station.sim_session import Session
from app.station.station import StationTick
from app.station.zenoh_port import open_live
from core.engine import CONTROLLERS
from core.gain_sets import Suggestion
from core.params import ParameterError
from core.scenarios import Scenario, apply_overrides, case, validate
from web.dashboard import Dashboard
from web.operator_gate import OperatorGate, is_loopback, new_token, read_token

if TYPE_CHECKING:
    from app.lab.foxglove_live import FoxgloveLive


@dataclass
class GroundStation:
    """A running ground station: viser server, control loop and dashboard. ``close`` stops all three
    (a flight in the air is ended and saved first)."""

    server: viser.ViserServer
    session: Session | LiveStation
    dashboard: Dashboard
    notes: list[str] = field(default_factory=list)
    foxglove: FoxgloveLive | None = None  # serve --foxglove; closed first

    @property
    def port(self) -> int:
        return self.server.get_port()

    def close(self) -> None:
        if self.foxglove is not None:
            self.foxglove.close()
        self.dashboard.close()
        self.session.close()
        self.server.stop()


def suggest_gains(flights: list[Path], out: Path, progress: Callable[[float, str], None]) -> Suggestion:
    """*Suggest gains* of the dashboard: ``swingfree suggest`` (``app.batch.suggest``) on ``flights`` into
    ``out`` with a 60 s time limit, as a ``core.gain_sets.Suggestion``."""
    from app.batch.suggest import suggest

    result = suggest(flights, out, time_limit_s=60.0, progress=progress)
    predicted = {k: dict(v) for k, v in result.predicted.items() if v is not None}
    return Suggestion(
        "done", 1.0, result.message, dict(result.gains) if result.proposed and result.gains else None,
        predicted, str(out),
    )  # fmt: skip


def start_ground_station(
    host: str = "127.0.0.1",
    port: int = 8080,
    flights: Path = Path("flights"),
    scenario: Scenario | None = None,
    speed: str = "real time",
    gate: OperatorGate | None = None,
    settings: LiveSettings | None = None,
) -> GroundStation:
    """Start the loop on the simulated plant and the dashboard on ``host:port`` (0: any free port); ``gate``:
    who may fly (default: every browser); ``settings``: the supervision (``[live]``) of its flights."""
    sc = scenario if scenario is not None else case(1)
    session = Session(
        flights,
        write_flight,
        flight_folder,
        scenario=sc,
        speed=speed,
        settings=settings,
        suggest=suggest_gains,
    )
    server = viser.ViserServer(host=host, port=port, label="swingfree", verbose=False)
    try:
        dashboard = Dashboard(
            server, session, CONTROLLERS, tuple(SPEEDS), initial=sc, gate=gate, library=FlightLibrary(flights)
        )
    except BaseException:
        server.stop()
        raise
    session.run_in_thread()
    dashboard.start()
    return GroundStation(server, session, dashboard)


def _dashboard(
    server: viser.ViserServer,
    station: LiveStation,
    sc: Scenario,
    autopilot: bool,
    gate: OperatorGate | None,
    flights: Path,
) -> Dashboard:
    try:
        return Dashboard(
            server, station, CONTROLLERS, ("real time",), initial=sc, simulated=False, autopilot=autopilot,
            gate=gate, library=FlightLibrary(flights),
        )  # fmt: skip
    except BaseException:
        server.stop()
        raise


def start_live_station(
    host: str,
    port: int,
    flights: Path,
    scenario: Scenario,
    controller: str,
    settings: LiveSettings,
    *,
    vehicle: str,
    connect: list[str] | None = None,
    listen: list[str] | None = None,
    zenoh_config: str | None = None,
    mocap_zenoh: bool = True,
    mavlink: tuple[str, Any] | None = None,
    gate: OperatorGate | None = None,
    mocap_source: Any = None,
) -> GroundStation:
    """The dashboard on a live vehicle: mocap over zenoh (``mocap_zenoh``) and/or an autopilot over MAVLink
    (``mavlink = (url, MavlinkSettings)``; without zenoh the measurements come from the autopilot)."""
    validate(scenario)
    holder: list[LiveStation] = []

    def on_tick(tick: StationTick) -> None:
        if holder:
            holder[0].on_tick(tick)

    zenoh = {
        "vehicle": vehicle,
        "connect": list(connect or []),
        "listen": list(listen or []),
        "config": zenoh_config,
    }
    meta: dict[str, Any] = {"vehicle": vehicle}
    if mavlink is None:
        mailbox = GatedMailbox()
        live = open_live(
            scenario, controller, settings, vehicle=vehicle, connect=zenoh["connect"], listen=zenoh["listen"],
            zenoh_config=zenoh_config, on_tick=on_tick, mailbox=mailbox, mocap_source=mocap_source,
        )  # fmt: skip
        station = LiveStation(
            live.loop, mailbox, settings=settings, source="zenoh", open_gate=True, flights_root=flights,
            write_flight=write_flight, choose_folder=flight_folder, metadata=meta, close_link=live.close,
            suggest=suggest_gains,
        )  # fmt: skip
        notes = [f"live over zenoh: waiting for mocap on swingfree/{vehicle}/mocap"]
    else:
        from app.station.mavlink_port import open_mavlink_live

        url, msettings = mavlink
        ml = open_mavlink_live(
            scenario,
            controller,
            url,
            msettings,
            settings,
            zenoh=zenoh if mocap_zenoh else None,
            on_tick=on_tick,
        )
        meta.update(
            mavlink={**msettings.describe(), "url": url}, measurements="zenoh" if mocap_zenoh else "mavlink"
        )

        def close_link() -> None:
            ml.bridge.finish()
            ml.close()

        station = LiveStation(
            ml.loop, ml.mailbox, settings=settings, source="mavlink", open_gate=False, flights_root=flights,
            write_flight=write_flight, choose_folder=flight_folder, metadata=meta, close_link=close_link,
            autopilot=AutopilotHooks(status=ml.status, arm=ml.arm, disarm=ml.disarm, kill=ml.kill),
            suggest=suggest_gains,
        )  # fmt: skip
        st = ml.status()
        where = f"zenoh mocap (swingfree/{vehicle}/mocap)" if mocap_zenoh else "the autopilot (MAVLink alone)"
        notes = [
            f"MAVLink: {st.autopilot} autopilot on {url}, mode {st.mode or '?'}; measurements from {where}",
            "arm in the Autopilot panel (or by the pilot): the controller takes over once armed in offboard",
        ]
    holder.append(station)
    try:
        server = viser.ViserServer(host=host, port=port, label="swingfree", verbose=False)
    except BaseException:
        station.close()
        raise
    try:
        dashboard = _dashboard(
            server, station, scenario, autopilot=mavlink is not None, gate=gate, flights=flights
        )
    except BaseException:
        station.close()
        raise
    station.run_in_thread()
    dashboard.start()
    return GroundStation(server, station, dashboard, notes)


def scenario_from(args: argparse.Namespace, config: dict[str, Any], assignments: list[str]) -> Scenario:
    """``--case`` with the config file's and ``--set``'s overrides, flying ``--mission FILE`` if given (a
    mission is flown by the station's phases: it needs ``scenario.limits=vehicle``)."""
    sc = apply_overrides(case(args.case), overrides_from(config, assignments))
    mission_file = getattr(args, "mission", None)
    if mission_file is not None:
        sc = with_mission(sc, load_mission(Path(mission_file)), None)
    validate(sc)
    if sc.mission is not None:
        if sc.limits != "vehicle":
            raise ParameterError("a mission flies through the station: it needs scenario.limits=vehicle")
        check_mission(sc, live_settings_from_config(config), guard=True)
    return sc


def operator_gate(host: str, token_file: str | None) -> tuple[OperatorGate, str | None]:
    """Operator mode for ``--operator-token FILE`` or a ``--host`` that is not loopback: the gate, and the
    token when it was generated here (to be printed). Loopback without a file: every browser flies."""
    if token_file is not None:
        return OperatorGate(required=True, token=read_token(Path(token_file))), None
    if is_loopback(host):
        return OperatorGate.open(), None
    token = new_token()
    return OperatorGate(required=True, token=token), token


def _foxglove_address(
    args: argparse.Namespace, config: dict[str, Any], gate: OperatorGate
) -> tuple[str, int, str, OperatorGate] | None:
    """``--foxglove [HOST:]PORT`` checked (one-line errors before anything starts): host, port, vehicle and
    the Foxglove clients' operator gate (the dashboard's; a token of its own, printed, for a HOST other than
    loopback beside an open dashboard)."""
    if getattr(args, "foxglove", None) is None:
        return None
    from app.lab.foxglove_live import foxglove_gate
    from transports.foxglove_link import parse_address
    from transports.foxglove_scene import check_vehicle

    host, port = parse_address(args.foxglove)
    vehicle = check_vehicle(args.vehicle or config.get("vehicle") or "quad1")
    fox_gate, token = foxglove_gate(host, None, gate)
    if token is not None:
        print(
            f"swingfree serve: foxglove operator token: {token} (--foxglove {host}: Foxglove clients are "
            "viewers until they set the parameter swingfree.operator_token to it)",
            file=sys.stderr,
            flush=True,
        )
    return host, port, vehicle, fox_gate


def _start_foxglove(station: GroundStation, host: str, port: int, vehicle: str, gate: OperatorGate) -> None:
    """The Foxglove server beside the dashboard; the station is closed again if it cannot listen."""
    from app.lab.foxglove_live import serve_foxglove

    try:
        station.foxglove = serve_foxglove(station.session, host, port, vehicle, gate)
    except BaseException:
        station.close()
        raise


def serve(args: argparse.Namespace) -> int:
    """``swingfree serve``: run until Ctrl-C or SIGTERM."""
    if not 0 <= args.port <= 65535:
        raise ParameterError(f"--port must be in 0-65535, got {args.port}")
    if args.controller not in CONTROLLERS:
        raise ParameterError(f"unknown controller {args.controller!r} (known: {', '.join(CONTROLLERS)})")
    gate, generated = operator_gate(args.host, getattr(args, "operator_token", None))
    config = load_config(args.config, getattr(args, "assignments", None))
    foxglove = _foxglove_address(args, config, gate)
    live = args.mocap in ("zenoh", "ros2") or args.mavlink
    make: Callable[[], GroundStation]
    if live:
        from app.station.mavlink_settings import (
            live_settings_for_mavlink,
            settings_from,
            split_mavlink_assignments,
        )

        rest, mav_overrides = split_mavlink_assignments(list(args.assignments))
        scenario = scenario_from(args, config, rest)
        vehicle = args.vehicle or config.get("vehicle") or "quad1"
        mavlink = None
        if args.mavlink:
            msettings = settings_from(config, mav_overrides)
            settings = live_settings_for_mavlink(config, msettings)
            mavlink = (args.mavlink, msettings)
        else:
            if mav_overrides:
                raise ParameterError("--set mavlink.* needs --mavlink URL")
            settings = live_settings_from_config(config)
        root = flights_root(args, config)

        def make() -> GroundStation:
            return start_live_station(
                args.host, args.port, root, scenario, args.controller, settings, vehicle=vehicle,
                connect=list(args.zenoh_connect), listen=list(args.zenoh_listen), zenoh_config=args.zenoh_config,
                mocap_zenoh=args.mocap in ("zenoh", "ros2"), mavlink=mavlink, gate=gate,
                mocap_source=mocap_source_from_args(args),  # --mocap ros2
            )  # fmt: skip
    else:
        scenario = scenario_from(args, config, list(args.assignments))
        root = flights_root(args, config)
        sim_settings = live_settings_from_config(config)
        if scenario.faults.any and scenario.limits != "vehicle":
            raise ParameterError("scenario.mocap_* and payload_loss faults need scenario.limits=vehicle")

        def make() -> GroundStation:
            return start_ground_station(
                args.host, args.port, root, scenario, gate=gate, settings=sim_settings
            )

    if generated is not None:
        print(
            f"swingfree serve: operator token: {generated} (--host {args.host}: browsers are viewers until "
            "they enter it in the Operator token field)",
            file=sys.stderr,
            flush=True,
        )
    elif gate.required:
        print(f"swingfree serve: operator mode: the token is in {args.operator_token}", file=sys.stderr)
    station = make()
    if foxglove is not None:
        _start_foxglove(station, *foxglove)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    shown = "127.0.0.1" if args.host in ("0.0.0.0", "::") else args.host
    note = "" if station.port == args.port or args.port == 0 else f" (port {args.port} was taken)"
    print(f"swingfree ground station: http://{shown}:{station.port}{note}", flush=True)
    if foxglove is not None and station.foxglove is not None:
        fox = "127.0.0.1" if foxglove[0] in ("0.0.0.0", "::") else foxglove[0]
        fox = f"[{fox}]" if ":" in fox else fox
        print(f"foxglove: ws://{fox}:{station.foxglove.port} (Foxglove WebSocket)", flush=True)
    if live:
        for note in station.notes:
            print(note, flush=True)
        print(
            f"live vehicle ({scenario.name}, {args.controller}); flights are saved in {root}/; Ctrl-C to stop",
            flush=True,
        )
    else:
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
