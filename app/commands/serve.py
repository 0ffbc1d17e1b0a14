"""``swingfree serve``: the ground station, the control loop and the browser dashboard."""

from __future__ import annotations

import argparse

from app.commands.mocap_bridge import add_ros2_arguments

NAME = "serve"
HELP = (
    "start the ground station: control loop + browser dashboard (default: simulated plant; "
    "--mocap zenoh and/or --mavlink URL: a live vehicle)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="HTTP/websocket port (default 8080)")
    p.add_argument(
        "--mocap", choices=("sim", "zenoh", "ros2"), default="sim", help="sim (default), zenoh or ros2"
    )
    add_ros2_arguments(p)
    p.add_argument(
        "--case",
        default="1",
        help="paper case 1-4, slack or floor (floor to floor): target, gains, plant (default 1)",
    )
    p.add_argument(
        "--mission",
        default=None,
        metavar="FILE",
        help="fly the legs (and take-off, set-down) of a mission file (TOML), through the station's phases",
    )
    p.add_argument("--controller", default="adaptive", help="adaptive or lqr (default adaptive)")
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--operator-token",
        metavar="FILE",
        default=None,
        help="operator mode: only browsers that enter the token in FILE may fly (a --host other than "
        "loopback turns it on too, with a token generated and printed at start)",
    )
    p.add_argument(
        "--foxglove",
        nargs="?",
        const="127.0.0.1:8765",
        default=None,
        metavar="[HOST:]PORT",
        help="also serve the flight to Foxglove (WebSocket; default off, 127.0.0.1:8765 without a value): "
        "scene, /tf, state, events, the gains as parameters, kill/land/confirm/start/stop as services",
    )


def run(args: argparse.Namespace) -> int:
    from app.ground.dashboard import serve

    return serve(args)
