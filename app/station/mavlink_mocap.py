"""Mocap through the MAVLink vehicle port, both ways: from the autopilot into the station, from zenoh to it.

``MavlinkMocapSource`` re-encodes the link's paired ``LOCAL_POSITION_NED`` / payload ``ODOMETRY`` samples
(measurements "through MAVLink alone") as ``mocap`` payloads into the station's mailbox, so the same gate,
estimator and failsafes apply. ``MocapForwarder`` forwards the newest zenoh mocap pose of the quadrotor to
the autopilot (``VISION_POSITION_ESTIMATE`` for PX4, ``ATT_POS_MOCAP`` for ArduPilot, at most 50 Hz).
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading

from app.station.mailbox import GatedMailbox, Mailbox
from core.autopilot import Paired
from core.estimation import MocapSample
from transports.codec import DecodeError, decode_mocap, encode_mocap
from transports.mavlink_link import MavlinkLink

log = logging.getLogger("swingfree.mavlink")


class MavlinkMocapSource:
    """Turns the link's paired quadrotor/payload samples into ``mocap`` payloads for the mailbox.

    Called in the link's receiver thread; only encodes and drops the value into the mailbox.
    """

    def __init__(self, mailbox: Mailbox) -> None:
        self.mailbox = mailbox
        self.seq = 0
        self.last_t = -math.inf

    def __call__(self, paired: Paired) -> None:
        t, quad, payload = paired
        if not t > self.last_t:
            return  # the autopilot rebooted or reordered: the gate would drop it anyway
        self.last_t = t
        self.seq += 1
        sample = MocapSample(
            t=t,
            seq=self.seq,
            quad_p=quad.p,
            quad_valid=True,
            payload_p=payload.p if payload is not None else (math.nan, math.nan, math.nan),
            payload_valid=payload is not None,
        )
        with contextlib.suppress(ValueError):  # a non-finite value: nothing to hand on
            self.mailbox.put_mocap(quad.t, encode_mocap(sample))


class MocapForwarder:
    """A thread that forwards the newest zenoh mocap pose of the quadrotor to the autopilot (<= 50 Hz)."""

    def __init__(self, mailbox: GatedMailbox, link: MavlinkLink) -> None:
        self.mailbox = mailbox
        self.link = link
        self.forwarded = 0
        self.skipped = 0
        self._stop = threading.Event()
        self._warned = False
        self._thread = threading.Thread(target=self._run, name="mocap-forwarder", daemon=True)

    def start(self) -> MocapForwarder:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self.mailbox.fresh.set()
        self._thread.join(timeout=1.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            if not self.mailbox.fresh.wait(0.1):
                continue
            self.mailbox.fresh.clear()
            item = self.mailbox.latest
            if item is None or self._stop.is_set():
                continue
            try:
                sample = decode_mocap(item[1])
            except DecodeError:
                self.skipped += 1
                continue
            if not sample.quad_valid or sample.quad_q is None:
                self.skipped += 1
                if not self._warned:
                    self._warned = True
                    log.warning("mocap without the quadrotor's orientation: not forwarded to the autopilot")
                continue
            if self.link.send_mocap(sample.quad_p, sample.quad_q):
                self.forwarded += 1
