"""The zenoh vehicle port: mocap in, ``cmd`` and ``state`` out, gains and operator messages, over zenoh."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from app.station.gain_desk import warm_guard
from app.station.mailbox import Mailbox
from app.station.settings import LiveSettings
from app.station.station import RecorderFactory, Station, StationTick
from app.station.ticks import warm_kernels
from core.engine import controller_for
from core.loop import initial_loop_state
from core.scenarios import Scenario

# ------------------------------------------------------------------------------------------ the wiring


@dataclass
class LiveSession:
    """A zenoh session, the ground link and the loop wired together (``with open_live(...) as live:``)."""

    session: Any
    link: Any
    loop: Station
    mocap_in: Any = None  # a second mocap source (ROS 2 topics), closed with the link

    def close(self) -> None:
        if self.mocap_in is not None:
            self.mocap_in.close()
        self.link.close()
        self.session.close()

    def __enter__(self) -> LiveSession:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_live(
    sc: Scenario,
    controller_name: str,
    settings: LiveSettings,
    *,
    vehicle: str,
    connect: list[str],
    listen: list[str],
    zenoh_config: str | None = None,
    make_recorder: RecorderFactory | None = None,
    on_tick: Callable[[StationTick], None] | None = None,
    mailbox: Mailbox | None = None,
    mocap_source: Callable[[Any, Callable[[float, bytes], None]], Any] | None = None,
    direct_mocap: bool = False,
) -> LiveSession:
    """Open a zenoh session and wire a ``Station`` to the keys of ``vehicle``; run it with
    ``live.loop.run(...)`` in the thread of your choice, then ``close()``. ``mailbox``: the loop's mailbox
    (a ``GatedMailbox`` to hold mocap back until take-off; default a plain one). ``mocap_source(session,
    sink)``: mocap from elsewhere on the same session (``--mocap ros2``) instead of ``swingfree/<vehicle>/mocap``.
    ``zenoh_config``: the session's zenoh JSON5 file (``--zenoh-config``; ``transports.zenoh_link.session_config``)."""
    from transports.zenoh_link import GroundLink, check_vehicle_name, open_session

    # ``direct_mocap``: each sample ticks in the zenoh callback thread (``Station.take_mocap``), no hop.

    check_vehicle_name(vehicle)
    controller = controller_for(sc, controller_name)  # a bad name fails before any socket is opened
    # Load the compiled kernels before subscribing: mocap that queued up meanwhile would be answered late.
    warm_kernels(
        controller, initial_loop_state(controller, sc.gains, sc.target, config=settings.loop_config(sc))
    )
    if settings.gain_guard and controller_name == "adaptive":
        warm_guard(
            sc
        )  # the gain guard's kernels too: the Station built below would load them after subscribing
    session = open_session(connect, listen, zenoh_config)
    mailbox = mailbox if mailbox is not None else Mailbox()
    holder: list[Station] = []

    def take(arrival: float, payload: bytes) -> None:
        if holder:
            holder[0].take_mocap(arrival, payload)
        else:
            mailbox.put_mocap(arrival, payload)

    sink = take if direct_mocap else mailbox.put_mocap
    try:
        link = GroundLink(
            session,
            vehicle,
            on_mocap=sink if mocap_source is None else (lambda arrival, payload: None),
            on_gains_set=mailbox.put_gains,
            on_operator=mailbox.put_operator,
            gains_reply=lambda: holder[0].gains_payload,
        )
        mocap_in = None if mocap_source is None else mocap_source(session, sink)
    except BaseException:
        session.close()
        raise
    loop = Station(
        sc,
        controller_name,
        settings,
        mailbox=mailbox,
        publish_cmd=link.publish_cmd,
        publish_state=link.publish_state,
        make_recorder=make_recorder,
        on_tick=on_tick,
    )
    loop.publish_gain_result = link.publish_gains_result
    holder.append(loop)
    return LiveSession(session=session, link=link, loop=loop, mocap_in=mocap_in)
