"""Foxglove, live (issue 26): ``serve --foxglove`` and ``fly --foxglove`` watched by a Foxglove WebSocket client.

(a) ``swingfree serve --foxglove 127.0.0.1:0 --operator-token FILE`` in a child process, the simulated plant,
two clients of ``tests/foxglove_client.py``: an operator (signs in through ``swingfree.operator_token``) and a
viewer. The viewer is refused a start, a gain and a kill; the operator starts a flight through the ``start``
service, sets a malformed gain (refused) and a good one (applied by the gain guard, recorded as
``gain_change``), stops the flight. The scene (``foxglove.SceneUpdate`` decoded from the advertised
protobuf schema), ``/tf`` and ``state`` are checked against the saved flight log, tick for tick: the stamps
of a flight are its loop clock, so each scene frame's stamp names its tick.
(b) ``fly --realtime --foxglove``: a short headless flight, watched.
(c) Bad input: a bad ``--foxglove``, a port in use, ``fly --foxglove`` without a paced flight, odd parameter
values from a client: one line or a status message, never a traceback.
"""

from __future__ import annotations

import json
import math
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from cli_process import run_cli, run_cli_in_process
from foxglove_client import FoxgloveClient, Message, protobuf_class

from core.model import payload_position
from core.scenarios import case

pytestmark = pytest.mark.network

ROOT = Path(__file__).resolve().parents[1]
VEHICLE = "quad1"
SCENE = f"/swingfree/{VEHICLE}/scene"
STATE = f"/swingfree/{VEHICLE}/state"
EVENTS = f"/swingfree/{VEHICLE}/events"
TF = "/tf"
TOKEN = "fox-test-token-0123456789"
K_PX = "swingfree.gains.k_px"


class Child:
    """A ``swingfree`` child process whose stdout and stderr lines are read into queues."""

    def __init__(self, args: list[str], cwd: Path) -> None:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", *args],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )  # fmt: skip
        self.out: queue.Queue[str] = queue.Queue()
        self.err: list[str] = []
        self.seen: list[str] = []
        threading.Thread(target=self._pump, args=(self.proc.stdout, self.out.put), daemon=True).start()
        threading.Thread(target=self._pump, args=(self.proc.stderr, self.err.append), daemon=True).start()

    @staticmethod
    def _pump(stream: Any, put: Any) -> None:
        for line in stream:
            put(line)

    def line(self, text: str, timeout: float = 120.0) -> str:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.out.get(timeout=0.5)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            self.seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"no line with {text!r}: stdout {self.seen}, stderr {self.err}")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            raise


def foxglove_port(child: Child) -> int:
    line = child.line("foxglove: ws://")
    return int(line.split("ws://", 1)[1].split()[0].rsplit(":", 1)[1])


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Child, int, Path]]:
    base = tmp_path_factory.mktemp("foxglove_live")
    (base / "token").write_text(TOKEN + "\n")
    flights = base / "flights"
    child = Child(
        ["serve", "--port", "0", "--foxglove", "127.0.0.1:0", "--operator-token", str(base / "token"),
         "--flights", str(flights)],
        base,
    )  # fmt: skip
    try:
        port = foxglove_port(child)
        yield child, port, flights
    finally:
        child.stop()


def states_of(client: FoxgloveClient) -> list[tuple[int, dict[str, Any]]]:
    with client._lock:
        msgs = [m for m in client.messages if m.topic == STATE]
    return [(m.log_time, json.loads(m.data)) for m in msgs]


def flying_state(client: FoxgloveClient, pred: Any, what: str, timeout: float = 60.0) -> dict[str, Any]:
    def found() -> dict[str, Any] | None:
        for m in reversed(client.messages):
            if m.topic == STATE:
                s = json.loads(m.data)
                return s if s["t"] is not None and pred(s) else None
        return None

    return client.wait(what, found, timeout)


def test_serve_foxglove_scene_state_gains_and_operator_rule(served: tuple[Child, int, Path]) -> None:
    _child, port, flights = served
    viewer, op = FoxgloveClient(port), FoxgloveClient(port)
    try:
        for c in (viewer, op):
            for topic in (SCENE, STATE, EVENTS, TF):
                c.topic_id(topic)
        # Read by anyone; the token never echoed; operator mode on.
        values = viewer.get_parameters()
        assert values[K_PX] == pytest.approx(4.9) and values["swingfree.operator_token"] == ""
        assert values["swingfree.operator_mode"] is True and values["swingfree.operator"] is False
        # A viewer cannot start a flight.
        ok, why = viewer.call(f"/swingfree/{VEHICLE}/start")
        assert not ok and "Refused" in why and "viewer" in why
        # The operator signs in (a wrong token first).
        n = len(op.statuses)
        op.set_parameters({"swingfree.operator_token": "wrong"})
        op.status_after(n, "wrong operator token")
        n = len(op.statuses)
        op.set_parameters({"swingfree.operator_token": TOKEN})
        op.status_after(n, "signed in as operator")
        assert op.get_parameters()["swingfree.operator"] is True
        assert viewer.get_parameters()["swingfree.operator"] is False
        assert all(TOKEN not in s["message"] for s in op.statuses + viewer.statuses)
        assert all(TOKEN not in json.dumps(p) for p in op.parameter_values + viewer.parameter_values)

        op.subscribe(SCENE, STATE, EVENTS, TF)
        viewer.subscribe(STATE)
        op.subscribe_parameters([K_PX])
        ok, answer = op.call(f"/swingfree/{VEHICLE}/start")
        assert ok and answer["success"], answer
        flying_state(op, lambda s: s["mode"] == "track" and s["t"] >= 2.0, "a tracking flight")

        # The viewer: gains read-only, kill refused; the flight goes on.
        n = len(viewer.statuses)
        viewer.set_parameters({K_PX: 6.0})
        viewer.status_after(n, "refused: set gains: a viewer cannot fly")
        ok, why = viewer.call(f"/swingfree/{VEHICLE}/kill")
        assert not ok and "Refused" in why
        # The operator: malformed values refused with a status, nothing changed.
        for bad, said in (("abc", "must be a number"), (1000.0, "outside its safe range"), (True, "number")):
            n = len(op.statuses)
            op.set_parameters({K_PX: bad})
            assert said in op.status_after(n, "refused")["message"]
        assert op.get_parameters([K_PX])[K_PX] == pytest.approx(4.9)
        # A good change: through the guard, applied, published again as the gains in force.
        n = len(op.statuses)
        op.set_parameters({K_PX: 5.0})
        op.status_after(n, "gain change asked")
        applied = op.status_after(n, "applied", timeout=60.0)
        assert "foxglove" in applied["message"], applied
        op.wait(
            "k_px published as 5.0",
            lambda: any(
                p.get("id") is None and any(q["name"] == K_PX and q["value"] == 5.0 for q in p["parameters"])
                for p in op.parameter_values
            ),
        )
        t_applied = flying_state(op, lambda s: True, "a state")["t"]
        last = flying_state(op, lambda s: s["t"] >= t_applied + 1.0, "a second after the change")
        assert last["mode"] == "track"  # the viewer's kill did nothing
        ok, answer = op.call(f"/swingfree/{VEHICLE}/stop")
        assert ok, answer
        saved = op.wait(
            "the flight saved",
            lambda: next((m for m in op.messages if m.topic == EVENTS and b"saved to" in m.data), None),
            timeout=90.0,
        )
    finally:
        viewer.close()
        op.close()

    log_class = protobuf_class(op.schema(EVENTS)["schema"], "foxglove.Log")
    notice = log_class.FromString(saved.data)
    folder = Path(notice.message.split("saved to ", 1)[1].split('"')[0])
    assert folder.parent == flights and (folder / "metrics.json").exists()
    df = pd.read_parquet(folder / "flight.parquet")
    meta = json.loads(pq.read_schema(folder / "flight.parquet").metadata[b"swingfree"])
    changes = [e for e in meta["events"] if e["kind"] == "gain_change"]
    assert any(e["details"]["changed"].get("k_px") == [4.9, 5.0] for e in changes), changes
    ops = [e for e in meta["events"] if e["kind"] == "operator"]
    assert any(e["details"].get("action") == "foxglove" for e in ops), ops
    assert not any(e["details"].get("action") == "kill" for e in ops)  # the viewer's kill never arrived
    k = df["gain_k_px"].to_numpy()
    assert k[0] == 4.9 and k[-1] == 5.0

    check_against_log(op, df)


def check_against_log(op: FoxgloveClient, df: pd.DataFrame) -> None:
    """State, scene and ``/tf`` of the flight against its log, each at the tick its stamp names."""
    t_log = df["t"].to_numpy()

    def row(t: float) -> int:
        i = int(np.argmin(np.abs(t_log - t)))
        assert abs(t_log[i] - t) < 1e-6, (t, t_log[i])
        return i

    # state: each message at its tick, at most 200 Hz; its stamp = the flight's anchor + its time.
    states = [(stamp, s) for stamp, s in states_of(op) if s["t"] is not None and s["t"] <= t_log[-1]]
    assert len(states) > 400
    offsets = np.array([stamp - round(s["t"] * 1e9) for stamp, s in states])
    assert offsets.max() - offsets.min() <= 2, "one flight, one anchor"
    ts = np.array([s["t"] for _, s in states])
    assert np.all(np.diff(ts) >= 0.005 - 1e-9) and np.median(np.diff(ts)) == pytest.approx(0.005)
    for _, s in states[::10]:
        i = row(s["t"])
        for name in ("x", "y", "z", "x_d", "f_x", "f_z", "mp_hat"):
            assert s[name] == pytest.approx(df[name].iloc[i], abs=1e-12), (name, s["t"])
        assert s["gamma_x"] == pytest.approx(math.degrees(df["gamma_x"].iloc[i]), abs=1e-9)
        assert s["e_x"] == pytest.approx(df["x"].iloc[i] - df["x_d"].iloc[i], abs=1e-12)
        assert s["mode"] == df["mode"].iloc[i]
    offset = int(np.median(offsets))

    scene_class = protobuf_class(op.schema(SCENE)["schema"], "foxglove.SceneUpdate")
    tf_class = protobuf_class(op.schema(TF)["schema"], "foxglove.FrameTransforms")
    with op._lock:
        scenes: list[Message] = [m for m in op.messages if m.topic == SCENE]
        tfs = {m.log_time: tf_class.FromString(m.data) for m in op.messages if m.topic == TF}
    plant = case(1).plant
    checked = with_tf = trails = 0
    stamps = []
    for m in scenes:
        t = (m.log_time - offset) / 1e9
        if not 0.0 <= t <= t_log[-1]:
            continue
        stamps.append(m.log_time)
        update = scene_class.FromString(m.data)
        entities = {e.id: e for e in update.entities}
        assert {"quad", "cable", "payload", "target", "force"} <= set(entities)
        trails += "trail" in entities  # (from the second frame of the flight)
        i = row(t)
        q_log = df[["x", "y", "z", "gamma_x", "gamma_y"]].iloc[i].to_numpy()
        body = entities["quad"].cubes[0].pose
        assert [body.position.x, body.position.y, body.position.z] == pytest.approx(q_log[:3], abs=1e-12)
        ball = entities["payload"].spheres[0].pose.position
        if entities["cable"].lines[0].type == 0:  # LINE_STRIP: taut, the payload where the cable holds it
            assert [ball.x, ball.y, ball.z] == pytest.approx(payload_position(q_log, plant), abs=1e-9)
        target = entities["target"].spheres[0].pose.position
        assert [target.x, target.y, target.z] == pytest.approx(df[["x_d", "y_d", "z_d"]].iloc[i], abs=1e-12)
        # The body's z axis along the commanded force (inside the tilt limit, 35 deg).
        o = body.orientation
        b3 = (2 * (o.x * o.z + o.w * o.y), 2 * (o.y * o.z - o.w * o.x), 1 - 2 * (o.x * o.x + o.y * o.y))
        f = df[["f_x", "f_y", "f_z"]].iloc[i].to_numpy()
        if df["mode"].iloc[i] == "track" and f[2] > np.linalg.norm(f) * math.cos(math.radians(30)):
            angle = math.degrees(math.acos(min(1.0, float(np.dot(b3, f) / np.linalg.norm(f)))))
            assert angle < 0.5, (t, angle)
        if m.log_time in tfs:
            tf = {x.child_frame_id: x for x in tfs[m.log_time].transforms}
            tr = tf["quad"].translation
            assert [tr.x, tr.y, tr.z] == pytest.approx(q_log[:3], abs=1e-12)
            assert tf["payload"].parent_frame_id == "world"
            with_tf += 1
        checked += 1
    assert checked > 100 and with_tf > 100 and trails >= checked - 2, (checked, with_tf, trails)
    # 30-60 Hz of the flight's clock (real time here): the median spacing of the frames.
    spacing = float(np.median(np.diff(np.array(stamps)))) / 1e9
    assert 1 / 65 <= spacing <= 1 / 28, spacing


def test_serve_exits_cleanly(served: tuple[Child, int, Path]) -> None:
    child, _port, _flights = served
    assert child.stop() == 0, child.err
    assert not any("Traceback" in line for line in child.err), child.err


def test_fly_realtime_foxglove_is_watched(tmp_path: Path) -> None:
    child = Child(
        ["fly", "--realtime", "--duration", "3", "--no-report", "--foxglove", "127.0.0.1:0",
         "--flights", str(tmp_path)],
        tmp_path,
    )  # fmt: skip
    try:
        end = time.monotonic() + 120
        line = ""
        while time.monotonic() < end and "foxglove: ws://" not in line:
            line = next((x for x in child.err if "foxglove: ws://" in x), "")
            time.sleep(0.05)
        assert line, child.err
        client = FoxgloveClient(int(line.split("ws://", 1)[1].split()[0].rsplit(":", 1)[1]))
        try:
            client.subscribe(STATE, SCENE)
            assert client.get_parameters()["swingfree.operator_mode"] is False  # loopback: every client
            flying_state(client, lambda s: s["t"] >= 1.0, "the flight's state")
            client.wait("a scene", lambda: any(m.topic == SCENE for m in client.messages))
        finally:
            client.close()
        child.line("log:", 120.0)
        assert child.proc.wait(timeout=120) == 0, child.err
    finally:
        child.stop()


def test_bad_foxglove_options_give_one_line(tmp_path: Path) -> None:
    for args, said in (
        (["serve", "--foxglove", "nonsense"], "expected [HOST:]PORT"),
        (["serve", "--foxglove", "127.0.0.1:70000"], "0-65535"),
        (["serve", "--foxglove", "::1:8765"], "brackets"),
        (["fly", "--foxglove"], "--realtime"),
        (["fly", "--operator-token", "x"], "--foxglove"),
        (["fly", "--realtime", "--set", "scenario.limits=paper", "--foxglove", "127.0.0.1:0"], "limits"),
    ):
        done = run_cli_in_process(*args, "--flights", str(tmp_path), cwd=tmp_path)
        assert done.returncode == 2, (args, done.stderr)
        assert done.stderr.count("\n") == 1 and said in done.stderr, (args, done.stderr)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        busy = taken.getsockname()[1]
        done = run_cli("serve", "--port", "0", "--foxglove", f"127.0.0.1:{busy}", "--flights", str(tmp_path),
                       cwd=tmp_path)  # fmt: skip
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert lines[-1].startswith("swingfree serve: error: --foxglove") and "cannot listen" in lines[-1]
    assert "Traceback" not in done.stderr


def test_link_refuses_odd_parameters_with_a_status() -> None:
    """In process, a link over a stub handler: whatever a client sends is answered, never raised."""
    from core.params import Gains
    from transports.foxglove_link import Answer, FoxgloveLink

    asked: list[dict[str, float]] = []

    class Stub:
        def gains(self) -> Gains:
            return Gains()

        def operator_mode(self) -> bool:
            return False

        def is_operator(self, client: int) -> bool:
            return True

        def sign_in(self, client: int, token: str) -> bool:
            return True

        def refused(self, client: int, action: str) -> str:
            return "refused"

        def set_gains(self, changes: dict[str, float]) -> Answer:
            asked.append(dict(changes))
            return Answer(True, "asked")

        def act(self, action: str) -> Answer:
            raise RuntimeError("boom")

    link = FoxgloveLink("127.0.0.1", 0, "quad9", Stub(), ("kill",))
    client = FoxgloveClient(link.port)
    try:
        for values, said in (
            ({"swingfree.gains.k_px": None}, "must be a number"),
            ({"swingfree.gains.k_px": [1, 2]}, "must be a number"),
            ({"swingfree.gains.nope": 1.0}, "unknown parameter"),
            ({"swingfree.operator_mode": False}, "read-only"),
            ({"swingfree.gains.k_px": 5, "swingfree.gains.k_py": "x"}, "no gain changed"),
        ):
            n = len(client.statuses)
            client.set_parameters(values)
            assert said in client.status_after(n, "refused")["message"], values
        n = len(client.statuses)  # JSON null: the SDK's own refusal of the message
        client.ws.send(
            json.dumps(
                {"op": "setParameters", "parameters": [{"name": "swingfree.gains.k_px", "value": None}]}
            )
        )
        client.status_after(n, "Invalid message")
        n = len(client.statuses)
        client.set_parameters({"swingfree.gains.k_px": 5})  # an integer is a number
        client.status_after(n, "asked")
        assert asked == [{"k_px": 5.0}]
        ok, why = client.call("/swingfree/quad9/kill")
        assert not ok and "boom" in why
    finally:
        client.close()
        link.close()
