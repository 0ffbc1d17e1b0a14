"""``swingfree mocap-bridge``: a mocap system (or ROS 2 mocap topics) to ``swingfree/<vehicle>/mocap``."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from typing import Any

from core.params import ParameterError
from core.scenarios import case
from transports.mocap_systems import SYSTEMS
from transports.ros2_keys import LAYOUTS

NAME = "mocap-bridge"
HELP = "bridge a mocap system (vicon, optitrack, qualisys, vrpn, mock) or ROS 2 mocap topics to zenoh"


def add_ros2_arguments(p: argparse.ArgumentParser, body_names: bool = True) -> None:
    """The ``--ros2-*`` options of ``--mocap ros2``, shared by ``fly`` and ``serve`` (with ``body_names``, also
    ``--quad-body``/``--payload-body``, the names of the bodies in a ``--ros2-rigid-bodies`` topic)."""
    p.add_argument("--ros2-quad", metavar="TOPIC", help="geometry_msgs/msg/PoseStamped of the quadrotor")
    p.add_argument("--ros2-payload", metavar="TOPIC", help="geometry_msgs/msg/PoseStamped of the payload")
    p.add_argument(
        "--ros2-rigid-bodies",
        metavar="TOPIC",
        help="one topic of all bodies (mocap4r2_msgs/msg/RigidBodies; see --ros2-rigid-bodies-type)",
    )
    p.add_argument(
        "--ros2-rigid-bodies-type",
        choices=("mocap4r2_msgs/msg/RigidBodies", "motion_capture_tracking_interfaces/msg/NamedPoseArray"),
        default="mocap4r2_msgs/msg/RigidBodies",
        help="message type of --ros2-rigid-bodies (rmw keys name it themselves)",
    )
    p.add_argument(
        "--ros2-keys", choices=LAYOUTS, default="bridge", help="zenoh-bridge-ros2dds or rmw_zenoh keys"
    )
    p.add_argument("--ros2-namespace", default="", help="the bridge's --namespace (bridge keys)")
    p.add_argument("--ros2-domain", type=int, default=0, help="ROS_DOMAIN_ID (rmw keys, default 0)")
    if body_names:
        p.add_argument("--quad-body", metavar="NAME", help="the quadrotor's body in --ros2-rigid-bodies")
        p.add_argument("--payload-body", metavar="NAME", help="the payload's body in --ros2-rigid-bodies")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--mocap", choices=("system", "ros2"), default="system", help="--system (default) or ros2")
    p.add_argument("--system", choices=SYSTEMS, help="mocap system read through motioncapture")
    p.add_argument("--host", default="", help="mocap server address, HOST or HOST:PORT")
    p.add_argument("--quad-body", metavar="NAME", help="rigid body of the quadrotor")
    p.add_argument(
        "--payload-body",
        metavar="NAME",
        help="rigid body of the payload (default: the marker one cable length below the quadrotor)",
    )
    p.add_argument("--up", choices=("z", "y"), default="z", help="the system's up axis (Motive: y)")
    p.add_argument(
        "--connect-timeout", type=float, default=5.0, help="give up connecting after S s (default 5)"
    )
    p.add_argument("--mock-bodies", default="", help="mock bodies: 'quad(x,y,z,qw,qx,qy,qz);payload(...)'")
    p.add_argument("--mock-rate", type=float, default=200.0, help="mock frame rate in Hz (default 200)")
    p.add_argument(
        "--cable-length", type=float, default=case(1).plant.l, help="for the point-cloud payload (m)"
    )
    p.add_argument("--stats-every", type=float, default=5.0, help="statistics line every S s (default 5)")
    p.add_argument("--duration", type=float, default=None, help="exit after S s (default: until Ctrl-C)")
    add_ros2_arguments(p, body_names=False)
    p.add_argument(
        "--ros2-publish",
        action="store_true",
        help="also publish the target (PoseStamped) and force (Vector3Stamped) as ROS 2 messages",
    )


def _check(args: argparse.Namespace) -> None:
    for name in ("connect_timeout", "stats_every", "cable_length"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise ParameterError(f"--{name.replace('_', '-')} must be positive, got {v:g}")
    if args.duration is not None and not args.duration > 0:
        raise ParameterError(f"--duration must be positive, got {args.duration:g}")
    if args.mocap == "system":
        if args.system is None:
            raise ParameterError("--system is required (or --mocap ros2)")
        if not args.quad_body:
            raise ParameterError("--quad-body NAME is required")


def run(args: argparse.Namespace) -> int:
    from app.lab.mocap_bridge import BodyMap, run_bridge
    from app.lab.ros2_in import topics_from_args
    from transports.zenoh_link import VehicleLink, check_vehicle_name, open_session

    _check(args)
    vehicle = check_vehicle_name(args.vehicle or "quad1")

    def say(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    system = None
    if args.mocap == "system":
        from transports.mocap_systems import backend_config, open_system

        cfg = backend_config(args.system, args.host, mock_bodies=args.mock_bodies, mock_rate=args.mock_rate)
        system = open_system(args.system, cfg, args.connect_timeout)  # before zenoh: it forks a probe
        topics = None
    else:
        topics = topics_from_args(args)
    session = open_session(args.zenoh_connect, args.zenoh_listen, getattr(args, "zenoh_config", None))
    stop = threading.Event()
    # SIGTERM ends the bridge like Ctrl-C: the last statistics line is still printed
    signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    try:
        link = VehicleLink(session, vehicle, on_cmd=lambda t, b: None)
        extra = _ros2_publish(session, vehicle, args) if args.ros2_publish else []
        try:
            if system is not None:
                bodies = BodyMap(args.quad_body, args.payload_body, args.up, args.cable_length)
                say(f"mocap-bridge: {args.system} -> swingfree/{vehicle}/mocap (quad {args.quad_body!r})")
                run_bridge(
                    system, bodies, link.publish_mocap, stop,
                    report=say, stats_every=args.stats_every, duration=args.duration,
                )  # fmt: skip
            else:
                _run_ros2(session, topics, link.publish_mocap, stop, args, say)
        except KeyboardInterrupt:
            stop.set()
        finally:
            for entity in extra:
                entity.undeclare()
            link.close()
    finally:
        session.close()
    return 0


def _run_ros2(session: Any, topics: Any, publish: Any, stop: threading.Event, args: Any, say: Any) -> None:
    from app.lab.ros2_in import Ros2MocapIn

    source = Ros2MocapIn(session, topics, lambda arrival, payload: publish(payload))
    say(f"mocap-bridge: ROS 2 ({topics.keys} keys) -> swingfree/{args.vehicle or 'quad1'}/mocap")
    end = None if args.duration is None else time.monotonic() + args.duration
    try:
        while not stop.is_set():
            wait = (
                args.stats_every if end is None else min(args.stats_every, max(0.0, end - time.monotonic()))
            )
            stop.wait(wait)
            say(source.counters.line())
            if end is not None and time.monotonic() >= end:
                break
    finally:
        source.close()


def _ros2_publish(session: Any, vehicle: str, args: argparse.Namespace) -> list[Any]:
    """Subscribe to ``state`` and ``cmd`` and republish the target and force as ROS 2 CDR."""
    from app.lab.ros2_out import Ros2Out

    return Ros2Out(
        session, vehicle, args.ros2_keys, namespace=args.ros2_namespace, domain=args.ros2_domain
    ).entities
