"""``swingfree mocap-sim``: a simulated vehicle on zenoh that runs the plant, obeys ``cmd`` and publishes ``mocap``."""

from __future__ import annotations

import argparse
import sys
import threading

from app.config import load_config, overrides_from
from app.sim.mocap_sim import MocapSim, MocapSimSettings
from core.params import ParameterError
from core.scenarios import apply_overrides, case
from transports.codec import FRAMES

NAME = "mocap-sim"
HELP = "a simulated vehicle on zenoh: runs the plant, publishes mocap, obeys cmd"


def _window(text: str) -> tuple[float, float]:
    start, sep, end = text.partition(":")
    try:
        a, b = float(start), float(end)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected START:END in s, got {text!r}") from None
    if not sep or not (0.0 <= a < b):
        raise argparse.ArgumentTypeError(f"expected START:END with 0 <= START < END, got {text!r}")
    return (a, b)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect", metavar="ENDPOINT", action="append", default=[], help="zenoh endpoint to connect to"
    )
    p.add_argument(
        "--listen", metavar="ENDPOINT", action="append", default=[], help="zenoh endpoint to listen on"
    )
    p.add_argument(
        "--case",
        default="1",
        help="paper case 1-4, slack or floor: plant, start state, disturbance, floor (default 1)",
    )
    p.add_argument("--set", dest="assignments", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--rate", type=float, default=240.0, help="mocap rate in Hz (default 240)")
    p.add_argument("--latency", type=float, default=0.0, help="added mocap latency in s (default 0)")
    p.add_argument(
        "--noise", type=float, default=0.0, help="position noise, standard deviation in m (default 0)"
    )
    p.add_argument(
        "--dropout", type=float, default=0.0, help="probability that a frame is not sent (default 0)"
    )
    p.add_argument(
        "--payload-loss",
        type=float,
        default=0.0,
        help="probability that the payload marker is lost in a frame",
    )
    p.add_argument(
        "--payload-loss-window",
        type=_window,
        default=None,
        metavar="START:END",
        help="payload marker lost from START to END s of simulated time",
    )
    p.add_argument(
        "--stop-after", type=float, default=None, metavar="S", help="stop publishing after S s simulated"
    )
    p.add_argument("--frame", choices=FRAMES, default="z_up", help="mocap frame convention (default z_up)")
    p.add_argument("--seed", type=int, default=None, help="seed of the random faults")
    p.add_argument(
        "--duration", type=float, default=None, help="exit after S s of wall time (default: run until Ctrl-C)"
    )


def run(args: argparse.Namespace) -> int:
    from transports.zenoh_link import VehicleLink, open_session

    config = load_config(args.config, getattr(args, "assignments", None))
    sc = apply_overrides(case(args.case), overrides_from(config, args.assignments))
    try:
        settings = MocapSimSettings(
            rate=args.rate,
            latency=args.latency,
            noise=args.noise,
            dropout=args.dropout,
            payload_loss=args.payload_loss,
            payload_loss_window=args.payload_loss_window,
            stop_after=args.stop_after,
            frame=args.frame,
            seed=args.seed,
        )
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    if args.duration is not None and not args.duration > 0:
        raise ParameterError(f"--duration must be positive, got {args.duration:g}")
    vehicle = args.vehicle or config.get("vehicle") or "quad1"
    connect = [*args.connect, *args.zenoh_connect]
    listen = [*args.listen, *args.zenoh_listen]
    session = open_session(connect, listen, getattr(args, "zenoh_config", None))
    holder: list[MocapSim] = []
    try:
        link = VehicleLink(session, vehicle, on_cmd=lambda t, b: holder[0].on_cmd(t, b) if holder else None)
        sim = MocapSim(sc, settings, link.publish_mocap)
        holder.append(sim)
        where = ", ".join([*(f"listening on {e}" for e in listen), *(f"connected to {e}" for e in connect)])
        print(
            f"mocap-sim: {sc.name} on swingfree/{vehicle}/mocap at {settings.rate:g} Hz"
            f" ({where or 'no endpoints'}); waiting for cmd",
            file=sys.stderr,
            flush=True,
        )
        stop = threading.Event()
        try:
            stats = sim.run(stop, duration=args.duration)
        except KeyboardInterrupt:
            stats = sim.stats
        link.close()
    finally:
        session.close()
    modes = ", ".join(f"{k} {v}" for k, v in sorted(stats.modes.items())) or "none"
    print(
        f"mocap-sim: {stats.published} frames published ({stats.dropped} dropped, {stats.payload_lost} without"
        f" payload), {stats.cmd_received} cmd received ({stats.cmd_rejected} rejected; modes: {modes})",
        file=sys.stderr,
    )
    return 0
