"""The live Foxglove server of one vehicle (issue 26): channels, parameters and services; the only module that
starts a ``foxglove-sdk`` WebSocket server.

``FoxgloveLink`` serves, on ``HOST:PORT``, the channels of ``transports.foxglove_scene`` (``/swingfree/<vehicle>/
scene``, ``/tf``, ``/swingfree/<vehicle>/state``, ``/swingfree/<vehicle>/events``), the gains as parameters and
the operator's actions as services, over the Foxglove WebSocket protocol (the SDK's ``foxglove.sdk.v1``
subprotocol, the messages of ``foxglove.websocket.v1``). It only speaks the protocol and checks what clients
send; who may do what, and what a request does, is its ``LinkHandler``'s (``app.lab.foxglove_live``):

- Parameters (``Capability.Parameters``): ``swingfree.gains.<name>`` (float64, the unit of ``core.params``),
  readable by every client. A set is checked here: every value a finite number inside its safe range
  (``core.params.check_value``), or the whole request is refused with a status message and a log line; then
  the handler's operator rule (``is_operator``); only then ``LinkHandler.set_gains``. The answer carries the
  gains *in force* (a change applies once the guard accepts it; ``publish_gains`` then sends the new values).
  ``swingfree.operator_token`` (string) is write-only: a set presents the token (``sign_in``), the value is
  never echoed (reads and answers give ""). ``swingfree.operator_mode`` (bool, read-only): a client must
  present the token to change anything; ``swingfree.operator`` (bool, read-only, in a client's own read):
  that client may.
- Services (``Capability.Services``, JSON): ``/swingfree/<vehicle>/<action>`` for each action given (``kill``,
  ``land``, ``confirm``, ``start``, ``stop``), request ``{}``, response ``{"success": true, "message": ...}``;
  a refusal is a service-call failure (``Refused: ...``) and a status message.
- Status messages (``publish_status``) say what became of every request; nothing a client sends raises into
  the SDK (an unexpected error is logged and answered with an error status).

Callbacks run on the SDK's threads and only call the handler (whose methods only post to the loop); the
``publish_*`` methods are for one publisher thread. Units: SI, world frame z up.
"""

from __future__ import annotations

import ipaddress
import json
import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple, Protocol

import foxglove
from foxglove import Parameter, ParameterType, Service, ServiceRequest, ServiceSchema, StatusLevel
from foxglove.channels import FrameTransformsChannel, LogChannel, SceneUpdateChannel
from foxglove.websocket import Capability, ChannelView, Client, ServerListener

from core.params import GAIN_NAMES, Gains, ParameterError, as_dict, check_value
from transports.foxglove_scene import (
    STATE_SCHEMA,
    TF_TOPIC,
    SceneFrame,
    check_vehicle,
    events_topic,
    frame_transforms,
    log_message,
    scene_topic,
    scene_update,
    state_topic,
)

log = logging.getLogger("swingfree.foxglove")

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: ``--foxglove`` given without a value.
DEFAULT_ADDRESS = f"{DEFAULT_HOST}:{DEFAULT_PORT}"
GAIN_PREFIX = "swingfree.gains."
TOKEN_PARAMETER = "swingfree.operator_token"
OPERATOR_MODE_PARAMETER = "swingfree.operator_mode"
OPERATOR_PARAMETER = "swingfree.operator"
#: The operator actions a link may offer as services.
ACTIONS = ("start", "stop", "kill", "land", "confirm")
SERVICE_SCHEMA = "swingfree.Trigger"


class FoxgloveServeError(OSError):
    """The server cannot listen on the address asked for (port in use, unknown host): one line."""


class Refused(Exception):  # noqa: N818 (the SDK shows the class name: "Refused: ...")
    """A service call the handler refused; its text goes to the client as the call's failure."""


class Answer(NamedTuple):
    """What became of a request: ``ok`` (it was handed to the station), and one line for the client."""

    ok: bool
    text: str


class LinkHandler(Protocol):
    """What the link asks of the station's side (``app.lab.foxglove_live.FoxgloveLive``). Thread-safe:
    called from the SDK's threads. ``client`` is the Foxglove client id."""

    def gains(self) -> Gains:
        """The gains in force."""
        ...

    def operator_mode(self) -> bool:
        """A client must present the operator token to change gains or act."""
        ...

    def is_operator(self, client: int) -> bool: ...

    def sign_in(self, client: int, token: str) -> bool:
        """``client`` presents ``token``: True if it is now an operator (a wrong token is counted, logged)."""
        ...

    def refused(self, client: int, action: str) -> str:
        """``client`` (a viewer) asked for ``action``: counted and logged; the line for the client."""
        ...

    def set_gains(self, changes: Mapping[str, float]) -> Answer:
        """Ask the station for ``changes`` (checked values, an operator's) through its gain guard."""
        ...

    def act(self, action: str) -> Answer:
        """Run an operator action (one of ``ACTIONS``) of an operator."""
        ...


def parse_address(text: str | None, option: str = "--foxglove") -> tuple[str, int]:
    """``[HOST:]PORT`` (an IPv6 host in brackets, ``[::1]:8765``; port 0: any free port) as ``(host, port)``;
    None or "" give ``DEFAULT_ADDRESS``. ``ParameterError`` (one line) for anything else."""
    if text is None or not text.strip():
        return DEFAULT_HOST, DEFAULT_PORT
    raw = text.strip()
    host, sep, port_text = raw.rpartition(":")
    if not sep:
        host, port_text = DEFAULT_HOST, raw
    elif host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
        try:
            ipaddress.IPv6Address(host)
        except ValueError:
            raise ParameterError(f"{option} {raw}: {host!r} is not an IPv6 address") from None
    elif ":" in host:
        raise ParameterError(f"{option} {raw}: put an IPv6 host in brackets, e.g. [::1]:{DEFAULT_PORT}")
    elif not host:
        host = DEFAULT_HOST
    if not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise ParameterError(f"{option} {raw}: expected [HOST:]PORT with PORT in 0-65535")
    if any(c.isspace() for c in host) or "/" in host:
        raise ParameterError(f"{option} {raw}: {host!r} is not a host name or address")
    return host, int(port_text)


def gain_parameters(gains: Gains) -> list[Parameter]:
    """``swingfree.gains.<name>`` for every gain (float64)."""
    return [
        Parameter(GAIN_PREFIX + name, value=float(value), type=ParameterType.Float64)
        for name, value in as_dict(gains).items()
    ]


class FoxgloveLink:
    """The server (see the module docstring) on ``host:port`` (0: any free port; ``port`` says which) for
    ``vehicle``, with ``actions`` as services. ``FoxgloveServeError`` when it cannot listen."""

    def __init__(
        self, host: str, port: int, vehicle: str, handler: LinkHandler, actions: Sequence[str] = ACTIONS
    ) -> None:
        self.vehicle = check_vehicle(vehicle)
        unknown = [a for a in actions if a not in ACTIONS]
        if unknown:
            raise ValueError(f"unknown actions {unknown}")
        self._handler = handler
        self._context = foxglove.Context()
        self._scene = SceneUpdateChannel(scene_topic(vehicle), context=self._context)
        self._tf = FrameTransformsChannel(TF_TOPIC, context=self._context)
        self._state = foxglove.Channel(state_topic(vehicle), schema=STATE_SCHEMA, context=self._context)
        self._events = LogChannel(events_topic(vehicle), context=self._context)
        self.dropped_states = 0
        self._server: Any = None
        services = [
            Service(
                f"/swingfree/{vehicle}/{action}",
                schema=ServiceSchema(SERVICE_SCHEMA),
                handler=self._service(action),
            )
            for action in actions
        ]
        try:
            self._server = foxglove.start_server(
                name=f"swingfree {vehicle}",
                host=host,
                port=port,
                capabilities=[Capability.Parameters, Capability.Services],
                server_listener=_Listener(self),
                supported_encodings=["json"],
                services=services,
                context=self._context,
            )
        except RuntimeError as exc:
            reason = str(exc).split("Failed to bind port:", 1)[-1].strip() or str(exc)
            raise FoxgloveServeError(f"--foxglove {host}:{port}: cannot listen ({reason})") from None

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self._server.port)

    def close(self) -> None:
        """Stop the server (clients are disconnected)."""
        if self._server is not None:
            self._server.stop()
            self._server = None

    # ------------------------------------------------------------------------------------ publishing
    def wants_scene(self) -> bool:
        """A client subscribes to the scene or ``/tf`` (no need to build a frame otherwise)."""
        return self._scene.has_sinks() or self._tf.has_sinks()

    def wants_state(self) -> bool:
        return self._state.has_sinks()

    def publish_frame(self, frame: SceneFrame) -> None:
        """The scene and the frame transforms of ``frame`` (each only when subscribed), at ``frame.t_ns``."""
        if self._scene.has_sinks():
            self._scene.log(scene_update(frame), log_time=frame.t_ns)
        if self._tf.has_sinks():
            self._tf.log(frame_transforms(frame), log_time=frame.t_ns)

    def publish_state(self, message: Mapping[str, Any], t_ns: int) -> None:
        """One ``state`` message (strict JSON: a non-finite number is dropped and counted)."""
        try:
            data = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
        except (TypeError, ValueError):
            self.dropped_states += 1
            return
        self._state.log(data, log_time=t_ns)

    def publish_event(self, t_ns: int, kind: str, details: Mapping[str, Any]) -> None:
        """One event of the flight as a ``foxglove.Log``."""
        self._events.log(log_message(t_ns, kind, details), log_time=t_ns)

    def publish_gains(self, gains: Gains) -> None:
        """The gains in force, to every client subscribed to them."""
        if self._server is not None:
            self._server.publish_parameter_values(gain_parameters(gains))

    def status(self, text: str, level: str = "info") -> None:
        """A status message to every client (``info``, ``warning`` or ``error``), logged too."""
        lvl = {"info": StatusLevel.Info, "warning": StatusLevel.Warning}.get(level, StatusLevel.Error)
        log.log(logging.INFO if level == "info" else logging.WARNING, "foxglove: %s", text)
        if self._server is not None:
            self._server.publish_status(text, lvl)

    # ------------------------------------------------------------------------- the clients' requests
    def get_parameters(self, client: int, names: Sequence[str]) -> list[Parameter]:
        h = self._handler
        out = [
            *gain_parameters(h.gains()),
            Parameter(TOKEN_PARAMETER, value=""),
            Parameter(OPERATOR_MODE_PARAMETER, value=bool(h.operator_mode())),
            Parameter(OPERATOR_PARAMETER, value=bool(h.is_operator(client))),
        ]
        return [p for p in out if p.name in names] if names else out

    def set_parameters(self, client: int, parameters: Sequence[Parameter]) -> list[Parameter]:
        """A client's set: the token first, then the gains (all or none); the answer's values (see the
        module docstring)."""
        h = self._handler
        out: list[Parameter] = []
        for p in parameters:
            if p.name == TOKEN_PARAMETER:
                value = p.get_value()
                ok = h.sign_in(client, value if isinstance(value, str) else "")
                if ok:
                    self.status(f"client {client}: signed in as operator")
                else:
                    self.status(f"client {client}: refused: wrong operator token", "warning")
                out.append(Parameter(TOKEN_PARAMETER, value=""))
        changes: dict[str, float] = {}
        problems: list[str] = []
        for p in parameters:
            name = p.name
            if name == TOKEN_PARAMETER:
                continue
            gain = name[len(GAIN_PREFIX) :] if name.startswith(GAIN_PREFIX) else ""
            if gain in GAIN_NAMES:
                try:
                    changes[gain] = check_value(Gains, gain, p.get_value())
                except ParameterError as exc:
                    problems.append(str(exc))
                    changes.setdefault(gain, math.nan)
            elif name in (OPERATOR_MODE_PARAMETER, OPERATOR_PARAMETER):
                problems.append(f"{name} is read-only")
            else:
                problems.append(f"unknown parameter {name!r}")
        if not changes and not problems:
            return out
        if not h.is_operator(client):
            self.status(h.refused(client, "set gains"), "warning")
        elif problems:
            self.status(f"client {client}: refused: {'; '.join(problems)} (no gain changed)", "warning")
        else:
            answer = h.set_gains(changes)
            self.status(f"client {client}: {answer.text}", "info" if answer.ok else "warning")
        if changes:
            in_force = as_dict(h.gains())
            out += [
                Parameter(GAIN_PREFIX + g, value=in_force[g], type=ParameterType.Float64) for g in changes
            ]
        return out

    def _service(self, action: str) -> Any:
        def handle(request: ServiceRequest) -> bytes:
            client = int(request.client_id)
            try:
                h = self._handler
                if not h.is_operator(client):
                    line = h.refused(client, action)
                    self.status(line, "warning")
                    raise Refused(line)
                answer = h.act(action)
            except Refused:
                raise
            except Exception as exc:  # never into the SDK unexplained
                log.exception("foxglove: the %s service failed", action)
                raise Refused(f"{action} failed: {type(exc).__name__}: {exc}") from None
            if not answer.ok:
                self.status(f"client {client}: {answer.text}", "warning")
                raise Refused(answer.text)
            self.status(f"client {client}: {answer.text}")
            return json.dumps({"success": True, "message": answer.text}).encode()

        return handle


class _Listener(ServerListener):
    """The SDK's callbacks, each guarded: an unexpected error is logged and answered with an error status."""

    def __init__(self, link: FoxgloveLink) -> None:
        self._link = link

    def on_get_parameters(
        self, client: Client, param_names: list[str], request_id: str | None = None
    ) -> list[Parameter]:
        try:
            return self._link.get_parameters(int(client.id), param_names)
        except Exception:
            log.exception("foxglove: reading the parameters failed")
            return []

    def on_set_parameters(
        self, client: Client, parameters: list[Parameter], request_id: str | None = None
    ) -> list[Parameter]:
        try:
            return self._link.set_parameters(int(client.id), parameters)
        except Exception as exc:
            log.exception("foxglove: setting parameters failed")
            self._link.status(f"client {client.id}: parameters not set: {type(exc).__name__}: {exc}", "error")
            return []

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        log.info("foxglove: client %s subscribed to %s", client.id, channel.topic)
