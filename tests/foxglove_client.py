"""A Foxglove WebSocket client for the tests and benchmarks: the protocol of ``foxglove.websocket.v1`` over the
``websockets`` package (the SDK's server names it ``foxglove.sdk.v1``; both are offered), protobuf messages
decoded from the schemas the server advertises.

``FoxgloveClient(port)`` connects to ``ws://127.0.0.1:PORT`` and reads in a thread of its own: channel and
service advertisements, status messages, parameter values, service answers and message data (kept with
their topic and log time, ns). Every wait takes a timeout and fails with what was seen.

    python tests/foxglove_client.py PORT SECONDS   # subscribe to every channel, print the message counts
"""

from __future__ import annotations

import base64
import json
import struct
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect
from websockets.typing import Subprotocol

SUBPROTOCOLS = [Subprotocol("foxglove.websocket.v1"), Subprotocol("foxglove.sdk.v1")]
MESSAGE_DATA = 0x01  # server binary opcodes
SERVICE_RESPONSE = 0x03
SERVICE_REQUEST = 0x02  # client binary opcode


@dataclass(frozen=True)
class Message:
    topic: str
    log_time: int  # ns
    data: bytes


def protobuf_class(schema_b64: str, name: str) -> Any:
    """The protobuf message class ``name`` from a base64 ``FileDescriptorSet`` (as advertised)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    added: set[str] = set()
    while pending:  # dependencies first
        ready = [f for f in pending if all(d in added for d in f.dependency)]
        if not ready:
            raise ValueError(f"unresolved protobuf dependencies in {[f.name for f in pending]}")
        for f in ready:
            pool.Add(f)
            added.add(f.name)
            pending.remove(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


class FoxgloveClient:
    """One client connection (see the module docstring). Thread-safe reads of what it received."""

    def __init__(self, port: int, host: str = "127.0.0.1", timeout: float = 30.0) -> None:
        self.ws: ClientConnection = connect(
            f"ws://{host}:{port}", subprotocols=SUBPROTOCOLS, max_size=None, proxy=None, open_timeout=timeout
        )
        self._lock = threading.Condition()
        self.channels: dict[int, dict[str, Any]] = {}
        self.services: dict[str, int] = {}
        self.statuses: list[dict[str, Any]] = []
        self.parameter_values: list[dict[str, Any]] = []
        self.answers: dict[int, tuple[bool, Any]] = {}  # call id -> (ok, response JSON or failure text)
        self.messages: list[Message] = []
        self.count: dict[str, int] = {}
        self.keep = True  # False: only count message data
        self._subscriptions: dict[int, str] = {}
        self._next_sub = 1
        self._next_call = 1
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def close(self) -> None:
        self.ws.close()
        self._reader.join(10)

    # ---------------------------------------------------------------------------------- receiving
    def _read(self) -> None:
        try:
            for frame in self.ws:
                if isinstance(frame, str):
                    self._text(json.loads(frame))
                else:
                    self._binary(frame)
        except ConnectionClosed:
            pass

    def _text(self, msg: dict[str, Any]) -> None:
        with self._lock:
            op = msg.get("op")
            if op == "advertise":
                for c in msg["channels"]:
                    self.channels[c["id"]] = c
            elif op == "advertiseServices":
                for s in msg["services"]:
                    self.services[s["name"]] = s["id"]
            elif op == "status":
                self.statuses.append(msg)
            elif op == "parameterValues":
                self.parameter_values.append(msg)
            elif op == "serviceCallFailure":
                self.answers[msg["callId"]] = (False, msg["message"])
            self._lock.notify_all()

    def _binary(self, frame: bytes) -> None:
        op = frame[0]
        with self._lock:
            if op == MESSAGE_DATA:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = self._subscriptions.get(sub, "?")
                self.count[topic] = self.count.get(topic, 0) + 1
                if self.keep:
                    self.messages.append(Message(topic, log_time, bytes(frame[13:])))
            elif op == SERVICE_RESPONSE:
                _service, call, n = struct.unpack_from("<III", frame, 1)
                self.answers[call] = (True, json.loads(frame[13 + n :]))
            self._lock.notify_all()

    def wait(self, what: str, pred: Callable[[], Any], timeout: float = 30.0) -> Any:
        """``pred()`` (called under the lock) once it is true; ``AssertionError`` after ``timeout`` s."""
        end = time.monotonic() + timeout
        with self._lock:
            while True:
                got = pred()
                if got:
                    return got
                left = end - time.monotonic()
                if left <= 0:
                    raise AssertionError(
                        f"timed out waiting for {what}; statuses {[s['message'] for s in self.statuses][-5:]}"
                    )
                self._lock.wait(min(left, 0.2))

    # ------------------------------------------------------------------------------------ sending
    def topic_id(self, topic: str) -> int:
        return self.wait(
            f"channel {topic}",
            lambda: next((i for i, c in self.channels.items() if c["topic"] == topic), None),
        )

    def schema(self, topic: str) -> dict[str, Any]:
        return self.channels[self.topic_id(topic)]

    def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            channel = self.topic_id(topic)
            with self._lock:
                sub, self._next_sub = self._next_sub, self._next_sub + 1
                self._subscriptions[sub] = topic
            subs.append({"id": sub, "channelId": channel})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def get_parameters(self, names: list[str] | None = None, timeout: float = 30.0) -> dict[str, Any]:
        """The values the server answers to ``getParameters`` (all: ``names`` None)."""
        rid = f"get-{time.monotonic_ns()}"
        self.ws.send(json.dumps({"op": "getParameters", "parameterNames": names or [], "id": rid}))
        msg = self.wait(
            "parameter values",
            lambda: next((m for m in self.parameter_values if m.get("id") == rid), None),
            timeout,
        )
        return {p["name"]: p.get("value") for p in msg["parameters"]}

    def set_parameters(self, values: dict[str, Any]) -> str:
        rid = f"set-{time.monotonic_ns()}"
        params = [
            {"name": k} if v is None else {"name": k, "value": v} for k, v in values.items()
        ]  # None: unset
        self.ws.send(json.dumps({"op": "setParameters", "parameters": params, "id": rid}))
        return rid

    def subscribe_parameters(self, names: list[str]) -> None:
        self.ws.send(json.dumps({"op": "subscribeParameterUpdates", "parameterNames": names}))

    def call(self, service: str, timeout: float = 30.0) -> tuple[bool, Any]:
        """Call ``service`` with ``{}`` (JSON): (True, response) or (False, the failure's message)."""
        sid = self.wait(f"service {service}", lambda: self.services.get(service))
        with self._lock:
            call, self._next_call = self._next_call, self._next_call + 1
        enc = b"json"
        self.ws.send(struct.pack("<BIII", SERVICE_REQUEST, sid, call, len(enc)) + enc + b"{}")
        return self.wait(f"the answer to {service}", lambda: self.answers.get(call), timeout)

    def status_after(self, n: int, text: str, timeout: float = 30.0) -> dict[str, Any]:
        """The first status message after the first ``n`` that contains ``text``."""
        return self.wait(
            f"a status with {text!r}",
            lambda: next((s for s in self.statuses[n:] if text in s["message"]), None),
            timeout,
        )


def main() -> int:
    port, seconds = int(sys.argv[1]), float(sys.argv[2])
    client = FoxgloveClient(port)
    client.keep = False
    time.sleep(1.0)  # the advertisements
    client.subscribe(*[c["topic"] for c in client.channels.values()])
    time.sleep(seconds)
    print(json.dumps(client.count), flush=True)
    client.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
