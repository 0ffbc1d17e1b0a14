"""The station's mailbox: what other threads hand to the loop, bounded, with a counted drop policy.

Receiver threads (zenoh, MAVLink, the dashboard, the simulated port in real time) only ``put_*``; the
loop's thread alone ``get``s. Nothing is decoded before the loop takes it. The mailbox holds at most
``capacity`` mocap payloads: when a new one arrives into a full box the oldest mocap payload is dropped and
counted in ``dropped`` (a newer sample supersedes it, and a loop that fell this far behind must catch up on
the present, not the past). Gains, operator and local requests are never dropped: they are few, and each
one is an operator's intent.
"""

from __future__ import annotations

import collections
import queue
import threading
import time
from typing import Any, Literal

MailKind = Literal["mocap", "gains", "operator", "local"]
Item = tuple[MailKind, float, Any]

#: Mocap payloads the mailbox holds before it drops the oldest (about 0.25 s at 240 Hz).
MOCAP_CAPACITY = 64


class Mailbox:
    """What other threads hand to the loop: raw payloads with their arrival time (s), or local requests.

    Thread-safe; the ``put_*`` methods are the transport sinks (``put_mocap(arrival, payload_bytes)`` is the
    one entry point for mocap, whatever brings it: zenoh, ROS 2, the simulated port). ``dropped`` counts the
    mocap payloads dropped because the box was full.
    """

    def __init__(self, capacity: int = MOCAP_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError("the mailbox needs room for at least one mocap payload")
        self.capacity = capacity
        self.dropped = 0
        self._items: collections.deque[Item] = collections.deque()
        self._mocap = 0
        self._lock = threading.Lock()
        # One token per item put; the loop blocks on it. A SimpleQueue waits and wakes in C, where a
        # Condition runs some twenty Python lines per hand-over on each side (the mailbox is on the path
        # from every mocap sample to its command). A dropped payload leaves its token: a spurious wake-up.
        self._tokens: queue.SimpleQueue[None] = queue.SimpleQueue()

    def _put(self, item: Item) -> None:
        with self._lock:
            if item[0] == "mocap":
                if self._mocap >= self.capacity:
                    self._drop_oldest_mocap()
                self._mocap += 1
            self._items.append(item)
        self._tokens.put(None)

    def _drop_oldest_mocap(self) -> None:
        for i, old in enumerate(self._items):
            if old[0] == "mocap":
                del self._items[i]
                self._mocap -= 1
                self.dropped += 1
                return

    def put_mocap(self, arrival: float, payload: bytes) -> None:
        self._put(("mocap", arrival, payload))

    def put_gains(self, arrival: float, payload: bytes) -> None:
        self._put(("gains", arrival, payload))

    def put_operator(self, arrival: float, payload: bytes) -> None:
        self._put(("operator", arrival, payload))

    def put_local(self, request: tuple[str, Any]) -> None:
        self._put(("local", 0.0, request))

    def get(self, timeout: float) -> Item | None:
        """The oldest item, waiting at most ``timeout`` s (not at all if ``timeout <= 0``); None if none."""
        end = None
        while True:
            try:
                if timeout > 0.0:
                    self._tokens.get(timeout=timeout)
                else:
                    self._tokens.get_nowait()
            except queue.Empty:
                return None
            with self._lock:
                if self._items:
                    item = self._items.popleft()
                    if item[0] == "mocap":
                        self._mocap -= 1
                    return item
            # The token of a payload dropped from a full box: wait on for the rest of the time.
            now = time.monotonic()
            end = end if end is not None else now + timeout
            timeout = end - now

    def __len__(self) -> int:
        return len(self._items)


class GatedMailbox(Mailbox):
    """The loop's mailbox with a gate on mocap and a tap on the latest raw sample.

    ``put_mocap`` is called from receiver threads: it keeps the latest raw payload (for a forwarder, or a
    dashboard that shows the vehicle before take-off) and passes the payload on to the loop only while
    ``gate`` is set. Closed, the loop sees no mocap and stays ``idle`` (zero thrust): the MAVLink bridge
    opens it once the autopilot is armed in offboard, the dashboard when the operator presses Start.
    """

    def __init__(self, capacity: int = MOCAP_CAPACITY) -> None:
        super().__init__(capacity)
        self.gate = threading.Event()
        self.fresh = threading.Event()
        self.latest: tuple[float, bytes] | None = None

    def put_mocap(self, arrival: float, payload: bytes) -> None:
        self.latest = (arrival, payload)
        self.fresh.set()
        if self.gate.is_set():
            super().put_mocap(arrival, payload)
