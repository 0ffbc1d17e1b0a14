"""Zenoh sessions and the two ends of the live link (docs/interfaces.md section 4); the only module importing zenoh.

Handlers never act: each received payload is handed, with its arrival time on the receiver's monotonic
clock (s), to a sink callable that drops it into the control loop's mailbox. Publishers are declared once
and used only by the loop's thread. Sessions are peers with multicast scouting off; they meet through the
explicit ``connect`` / ``listen`` endpoints (e.g. ``tcp/127.0.0.1:7447``).
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import TracebackType
from typing import Any, Self

import zenoh
import zenoh.ext

from core.params import ParameterError

Sink = Callable[[float, bytes], None]

_FORBIDDEN_IN_NAME = set("/*$?#@ \t\r\n")


def check_vehicle_name(name: str) -> str:
    """``name`` if it can be one chunk of a key expression; ``ParameterError`` otherwise."""
    if not name or _FORBIDDEN_IN_NAME & set(name):
        raise ParameterError(
            f"vehicle name {name!r} must be non-empty without '/', '*', '$', '?', '#', '@' or spaces"
        )
    return name


@dataclass(frozen=True, slots=True)
class Keys:
    """The key expressions of one vehicle: ``swingfree/<vehicle>/...``."""

    vehicle: str

    @property
    def prefix(self) -> str:
        return f"swingfree/{self.vehicle}"

    @property
    def mocap(self) -> str:
        return f"{self.prefix}/mocap"

    @property
    def cmd(self) -> str:
        return f"{self.prefix}/cmd"

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    @property
    def gains(self) -> str:
        return f"{self.prefix}/gains"

    @property
    def gains_set(self) -> str:
        return f"{self.prefix}/gains/set"

    @property
    def gains_result(self) -> str:
        return f"{self.prefix}/gains/result"

    @property
    def operator(self) -> str:
        return f"{self.prefix}/operator"


def _unset(cfg: zenoh.Config, key: str) -> bool:
    return json.loads(cfg.get_json(key)) is None


def _endpoints(cfg: zenoh.Config, key: str, extra: Sequence[str]) -> None:
    current = json.loads(cfg.get_json(key)) or []
    if isinstance(current, dict):  # zenoh's per-mode default ({"peer": ["tcp/[::]:0"], ...}): not ours
        current = []
    cfg.insert_json5(key, json.dumps([*current, *(e for e in extra if e not in current)]))


def session_config(
    connect: Sequence[str] = (), listen: Sequence[str] = (), config_file: str | None = None
) -> zenoh.Config:
    """A peer configuration with multicast scouting off and the given endpoints.

    ``config_file`` (the CLI's ``--zenoh-config``, handed to each session; default: the file named by zenoh's
    own ``ZENOH_CONFIG`` variable, when the user has set it): zenoh's own JSON5 configuration (TLS certificates,
    user/password authentication, access control, its own endpoints); ``connect`` and ``listen`` are added to
    its endpoints, and what it leaves unset gets the defaults below. With a file and endpoints to connect to, a session that cannot
    connect (a refused password or certificate) fails after ``connect/timeout_ms`` (default 10 s) instead of
    retrying silently in the background.
    """
    config_file = config_file or os.environ.get("ZENOH_CONFIG") or None
    if config_file is None:
        cfg = zenoh.Config()
    else:
        try:
            cfg = zenoh.Config.from_file(config_file)
        except (zenoh.ZError, OSError, ValueError) as exc:
            raise ParameterError(f"--zenoh-config {config_file}: {str(exc).splitlines()[0]}") from None
    if _unset(cfg, "mode"):
        cfg.insert_json5("mode", '"peer"')
    if _unset(cfg, "scouting/multicast/enabled"):
        cfg.insert_json5("scouting/multicast/enabled", "false")
    _endpoints(cfg, "connect/endpoints", connect)
    _endpoints(cfg, "listen/endpoints", listen)
    # mocap and cmd are express REAL_TIME messages, one batch each: with the default two batches per queue
    # and 1 ms before dropping, a scheduling hiccup of a few ms on a busy machine drops commands. Sixteen
    # batches and 10 ms ride it out (a publisher waits at most that long when the link is truly stuck).
    if _unset(cfg, "transport/link/tx/queue/size/real_time"):
        cfg.insert_json5("transport/link/tx/queue/size/real_time", "16")
    if _unset(cfg, "transport/link/tx/queue/congestion_control/drop/wait_before_drop"):
        cfg.insert_json5("transport/link/tx/queue/congestion_control/drop/wait_before_drop", "10000")
    if config_file is not None and json.loads(cfg.get_json("connect/endpoints")):
        if _unset(cfg, "connect/exit_on_failure"):
            cfg.insert_json5("connect/exit_on_failure", "true")
        if _unset(cfg, "connect/timeout_ms"):
            cfg.insert_json5("connect/timeout_ms", "10000")
    return cfg


def open_session(
    connect: Sequence[str] = (), listen: Sequence[str] = (), config_file: str | None = None
) -> zenoh.Session:
    """Open a peer session; ``ConnectionError`` (one line) when zenoh refuses the endpoints, or cannot
    connect with the credentials of ``config_file`` (see ``session_config``)."""
    for endpoint in (*connect, *listen):
        if "/" not in endpoint:
            raise ParameterError(f"zenoh endpoint {endpoint!r} must look like tcp/127.0.0.1:7447")
    cfg = session_config(connect, listen, config_file)
    try:
        return zenoh.open(cfg)
    except zenoh.ZError as exc:
        first = str(exc).splitlines()[0].split(" at /")[0]
        secured = config_file or os.environ.get("ZENOH_CONFIG")
        hint = " (refused user/password or certificate, or nobody listening?)" if secured else ""
        raise ConnectionError(f"cannot open a zenoh session: {first}{hint}") from None


def _bytes_sink(sink: Sink, clock: Callable[[], float]) -> Callable[[zenoh.Sample], None]:
    def handler(sample: zenoh.Sample) -> None:
        sink(clock(), sample.payload.to_bytes())

    return handler


class _Link:
    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._entities: list[Any] = []

    def _subscribe(self, key: str, sink: Sink, clock: Callable[[], float]) -> None:
        handler = zenoh.handlers.Callback(_bytes_sink(sink, clock), indirect=False)
        self._entities.append(self.session.declare_subscriber(key, handler))

    def _publisher(self, key: str) -> zenoh.Publisher:
        pub = self.session.declare_publisher(
            key, encoding=zenoh.Encoding.APPLICATION_JSON, express=True, priority=zenoh.Priority.REAL_TIME
        )
        self._entities.append(pub)
        return pub

    def close(self) -> None:
        """Undeclare everything this link declared (the session stays open)."""
        while self._entities:
            entity = self._entities.pop()
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


class GroundLink(_Link):
    """The ground station's end: mocap, gains/set and operator in; cmd and state out; the gains queryable.

    ``gains_reply`` is called from a zenoh thread and must only read an immutable snapshot (the loop
    publishes one after every gain change).
    """

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        *,
        on_mocap: Sink,
        on_gains_set: Sink,
        on_operator: Sink,
        gains_reply: Callable[[], bytes],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(session)
        self.keys = Keys(check_vehicle_name(vehicle))
        self._gains_reply = gains_reply
        self._cmd = self._publisher(self.keys.cmd)
        self._state = self._publisher(self.keys.state)
        self._gains_result = self._publisher(self.keys.gains_result)
        self._subscribe(self.keys.mocap, on_mocap, clock)
        self._subscribe(self.keys.gains_set, on_gains_set, clock)
        self._subscribe(self.keys.operator, on_operator, clock)
        queryable = session.declare_queryable(
            self.keys.gains, zenoh.handlers.Callback(self._answer_gains, indirect=False)
        )
        self._entities.append(queryable)

    def _answer_gains(self, query: zenoh.Query) -> None:
        query.reply(self.keys.gains, self._gains_reply(), encoding=zenoh.Encoding.APPLICATION_JSON)

    def publish_cmd(self, payload: bytes) -> None:
        self._cmd.put(payload)

    def publish_state(self, payload: bytes) -> None:
        self._state.put(payload)

    def publish_gains_result(self, payload: bytes) -> None:
        """What became of a gain change (``gains/result``, docs/interfaces.md section 4)."""
        self._gains_result.put(payload)


class VehicleLink(_Link):
    """The vehicle's end (a mocap bridge or ``mocap-sim``): mocap out, cmd in."""

    def __init__(
        self,
        session: zenoh.Session,
        vehicle: str,
        *,
        on_cmd: Sink,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(session)
        self.keys = Keys(check_vehicle_name(vehicle))
        self._mocap = self._publisher(self.keys.mocap)
        self._subscribe(self.keys.cmd, on_cmd, clock)

    def publish_mocap(self, payload: bytes) -> None:
        self._mocap.put(payload)


KeyedSink = Callable[[float, str, bytes, bytes | None], None]


def subscribe_keyed(
    session: zenoh.Session, key: str, sink: KeyedSink, clock: Callable[[], float] = time.monotonic
) -> Any:
    """Subscribe to ``key`` (wildcards allowed) for foreign messages such as ROS 2 CDR samples:
    ``sink(arrival, key, payload, attachment)``, arrival on ``clock`` (s). Undeclare the returned
    subscriber with ``.undeclare()``."""

    def handler(sample: zenoh.Sample) -> None:
        att = sample.attachment
        sink(
            clock(), str(sample.key_expr), sample.payload.to_bytes(), None if att is None else att.to_bytes()
        )

    return session.declare_subscriber(key, zenoh.handlers.Callback(handler, indirect=False))


def declare_raw_publisher(
    session: zenoh.Session, key: str, attachment: Callable[[], bytes | None] | None = None
) -> Callable[[bytes], None]:
    """A ``put(payload)`` on ``key`` for foreign messages (CDR); ``attachment()`` gives each sample's
    attachment (rmw_zenoh's sequence number and stamp), if any."""
    pub = session.declare_publisher(key, express=True)

    def put(payload: bytes) -> None:
        pub.put(payload, attachment=None if attachment is None else attachment())

    return put


def rmw_attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes = bytes(16)) -> bytes:
    """rmw_zenoh's attachment (zenoh-ext serialized): sequence number, source timestamp (ns), 16-byte gid."""
    fields = (zenoh.ext.Int64(sequence_number), zenoh.ext.Int64(source_timestamp_ns), gid)
    return zenoh.ext.z_serialize(fields).to_bytes()


def rmw_sequence_number(attachment: bytes | None) -> int | None:
    """The sequence number of an rmw_zenoh attachment (its first field, a little-endian int64), or None."""
    if attachment is None or len(attachment) < 8:
        return None
    return int.from_bytes(attachment[:8], "little", signed=True)


def get_gains(session: zenoh.Session, vehicle: str, timeout: float = 2.0) -> bytes | None:
    """Ask the ``gains`` queryable of ``vehicle``; the first answer's payload, or None."""
    for reply in session.get(Keys(vehicle).gains, timeout=timeout):
        if reply.ok is not None:
            return reply.ok.payload.to_bytes()
    return None
