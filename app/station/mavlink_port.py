"""The MAVLink vehicle port (``--mavlink URL``): the station (``app.station.station.Station``) flying a real
autopilot, or the test emulator.

Wiring (the loop is the live mode's, unchanged: its failsafes, estimator, recorder and events):

- **Measurements.** With ``--mocap zenoh`` they come from the mocap bridge over zenoh as in live mode, and
  the quadrotor's pose is also forwarded to the autopilot (``VISION_POSITION_ESTIMATE`` for PX4,
  ``ATT_POS_MOCAP`` for ArduPilot, at most 50 Hz) by a forwarder thread. Without it they come "through
  MAVLink alone": the autopilot's ``LOCAL_POSITION_NED`` (quadrotor) paired with the payload tracker's
  ``ODOMETRY`` (component 25; see ``core.autopilot``), re-encoded as ``mocap`` samples into the loop's
  mailbox, so the same gate, estimator and failsafes apply (``app.station.mavlink_mocap``).
- **Gate and commands.** ``app.station.mavlink_bridge``: measurements reach the loop only once the autopilot
  is armed in OFFBOARD / GUIDED_NOGPS; every tick becomes one ``SET_ATTITUDE_TARGET``.
- **Link loss.** 2 s without an autopilot heartbeat is logged and recorded as an event, and is a failsafe
  input of the loop (``LoopInput.autopilot_ok``): ``hold`` at once, ``land`` after ``[live] link_land_s``
  (1 s), each recorded as a ``failsafe`` event; heartbeats returning end it (resume as for stale mocap).

Settings: ``app.station.mavlink_settings``. One flight from the command line: ``app.station.mavlink_flight``.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable
from typing import Any

from app.recording.recorder import FlightRecorder
from app.station.gain_desk import warm_guard
from app.station.mailbox import GatedMailbox
from app.station.mavlink_bridge import MavlinkBridge
from app.station.mavlink_mocap import MavlinkMocapSource, MocapForwarder
from app.station.mavlink_settings import MavlinkSettings
from app.station.settings import LiveSettings
from app.station.station import Station, StationTick
from core.autopilot import AutopilotStatus, Paired
from core.controllers.base import Measurement
from core.scenarios import Scenario, validate
from transports.mavlink_link import MavlinkLink
from transports.mavlink_protocol import MavlinkLinkError
from transports.mavlink_signing import load_signing_key

log = logging.getLogger("swingfree.mavlink")

MSG_ATTITUDE, MSG_LOCAL_POSITION_NED = 30, 32


def open_link(url: str, settings: MavlinkSettings, on_sample: Callable[[Paired], None] | None) -> MavlinkLink:
    """The link of ``settings`` on ``url``, started, after the autopilot's first heartbeat."""
    key = load_signing_key(settings.signing_key) if settings.signing_key else None
    link = MavlinkLink(
        url,
        autopilot=settings.autopilot,
        source_system=settings.source_system,
        target_system=settings.target_system,
        signing_key=key,
        mocap_rate=settings.mocap_rate_hz,
        on_sample=on_sample,
    ).start()
    log.info("mavlink: waiting for an autopilot heartbeat on %s", url)
    if not link.wait_heartbeat(settings.wait_s):
        link.close()
        hint = " (is signing on at one end only?)" if key is not None else ""
        raise MavlinkLinkError(f"no autopilot heartbeat on {url} within {settings.wait_s:g} s{hint}")
    st = link.status()
    log.info("mavlink: %s autopilot, system %s, mode %s", st.autopilot, st.system_id, st.mode or "?")
    return link


class MavlinkLive:
    """The live loop wired to an autopilot: link, gated mailbox, bridge, optional zenoh link and forwarder.

    Made by ``open_mavlink_live``; run ``live.loop.run(...)`` in the thread of your choice (``fly`` runs it
    in the main thread; the dashboard would run it in a thread of its own), then ``close()``. The operator
    actions for the dashboard's autopilot panel are ``arm()``, ``disarm()`` and ``kill()``; ``status()``
    is the ``AutopilotStatus`` to draw.
    """

    def __init__(
        self,
        link: MavlinkLink,
        mailbox: GatedMailbox,
        bridge: MavlinkBridge,
        loop: Station,
        closers: list[Callable[[], None]],
    ) -> None:
        self.link = link
        self.mailbox = mailbox
        self.bridge = bridge
        self.loop = loop
        self._closers = closers

    def status(self) -> AutopilotStatus:
        return self.link.status()

    def arm(self) -> None:
        """Switch to OFFBOARD / GUIDED_NOGPS and arm (the same sequence as ``mavlink.arm = true``)."""
        self.bridge.request_arm()

    def disarm(self) -> None:
        self.link.disarm()

    def kill(self) -> None:
        """Zero thrust in the loop and a forced disarm of the autopilot, at once."""
        self.link.kill()
        self.loop.kill()

    def close(self) -> None:
        for close in reversed(self._closers):
            with contextlib.suppress(Exception):
                close()
        self._closers.clear()

    def __enter__(self) -> MavlinkLive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_mavlink_live(
    sc: Scenario,
    controller_name: str,
    url: str,
    settings: MavlinkSettings,
    live: LiveSettings,
    *,
    make_recorder: Callable[[Measurement], FlightRecorder] | None = None,
    zenoh: dict[str, Any] | None = None,
    on_tick: Callable[[StationTick], None] | None = None,
) -> MavlinkLive:
    """Open the link (after the autopilot's first heartbeat), and zenoh if asked, and wire the loop.

    ``zenoh``: ``{"vehicle": ..., "connect": [...], "listen": [...]}`` to take mocap from zenoh (and forward
    it to the autopilot); None for measurements through MAVLink alone. ``on_tick`` is called after the
    bridge's own handler, in the loop's thread.
    """
    validate(sc)
    if live.gain_guard and controller_name == "adaptive":
        warm_guard(sc)  # before any sample can queue: the Station built below would load them late
    mailbox = GatedMailbox()
    source = MavlinkMocapSource(mailbox) if zenoh is None else None
    link = open_link(url, settings, source)
    closers: list[Callable[[], None]] = [link.close]
    if zenoh is None:  # the measurements come from the autopilot: ask for them fast enough
        link.request_message_interval(MSG_LOCAL_POSITION_NED, 100.0)
        link.request_message_interval(MSG_ATTITUDE, 50.0)
    try:
        bridge = MavlinkBridge(link, mailbox, settings, sc, live)
        publish_cmd: Callable[[bytes], None] = lambda _payload: None  # noqa: E731
        publish_state: Callable[[bytes], None] | None = None
        holder: list[Station] = []
        ground = None
        if zenoh is not None:
            from transports.zenoh_link import GroundLink, check_vehicle_name, open_session

            check_vehicle_name(zenoh["vehicle"])
            session = open_session(zenoh.get("connect", []), zenoh.get("listen", []), zenoh.get("config"))
            closers.append(session.close)
            ground = GroundLink(
                session,
                zenoh["vehicle"],
                on_mocap=mailbox.put_mocap,
                on_gains_set=mailbox.put_gains,
                on_operator=mailbox.put_operator,
                gains_reply=lambda: holder[0].gains_payload,
            )
            closers.append(ground.close)
            publish_cmd, publish_state = ground.publish_cmd, ground.publish_state
            if settings.forward_mocap:
                closers.append(MocapForwarder(mailbox, link).start().stop)

        def tick(t: StationTick) -> None:
            bridge.on_tick(t)
            if on_tick is not None:
                on_tick(t)

        loop = Station(
            sc,
            controller_name,
            live,
            mailbox=mailbox,
            publish_cmd=publish_cmd,
            publish_state=publish_state,
            make_recorder=make_recorder,
            on_tick=tick,
            autopilot_ok=link.link_ok,
        )
        if ground is not None:
            loop.publish_gain_result = ground.publish_gains_result
        holder.append(loop)
        bridge.loop = loop
    except BaseException:
        for close in reversed(closers):
            with contextlib.suppress(Exception):
                close()
        raise
    return MavlinkLive(link, mailbox, bridge, loop, closers)
