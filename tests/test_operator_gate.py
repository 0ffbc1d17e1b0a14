"""Operator mode without a browser: the gate's rules, the guard on every dashboard control, the CLI.

The dashboard test builds the real page on a real viser server (127.0.0.1) with a recording ``Operator``,
then fires every callback of every GUI control as a viewer would (a browser may send any GUI message, so
hidden or disabled buttons prove nothing): nothing may reach the ``Operator``. The same events from a
signed-in client do.
"""

from __future__ import annotations

import logging
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from unittest.mock import MagicMock

import pytest
import viser
from cli_process import run_cli

from app.ground.dashboard import operator_gate
from core.params import ParameterError
from core.scenarios import case
from web.dashboard import Dashboard
from web.operator_gate import REPEAT_QUIET_S, OperatorGate, new_token, read_token

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "s3cret-Token_42"


@dataclass
class FakeClient:
    """What the guard uses of a ``viser.ClientHandle``: its id and notifications."""

    client_id: int
    notes: list[tuple[str, str]] = field(default_factory=list)
    gui: Any = field(default_factory=MagicMock)  # the Arm / Disarm confirmation dialog

    def add_notification(self, title: str, body: str, **_: Any) -> None:
        self.notes.append((title, body))


def event(client: FakeClient | None) -> Any:
    return viser.GuiEvent(client=client, client_id=client.client_id if client else None, target=None)  # type: ignore[arg-type]


def test_an_open_gate_lets_every_client_fly_but_not_the_server_itself() -> None:
    gate = OperatorGate.open()
    assert not gate.required
    assert gate.allows(1) and gate.allows(99)
    assert not gate.allows(None)
    assert gate.authenticate(5, "anything") and gate.refused == 0


def test_operator_mode_needs_a_token() -> None:
    with pytest.raises(ValueError):
        OperatorGate(required=True, token="")
    with pytest.raises(ValueError):
        OperatorGate(required=True, token=None)


def test_only_the_right_token_makes_an_operator_and_wrong_ones_are_counted(
    caplog: pytest.LogCaptureFixture,
) -> None:
    gate = OperatorGate(required=True, token=TOKEN)
    assert not gate.allows(1)
    with caplog.at_level(logging.INFO, logger="swingfree.operator"):
        assert not gate.authenticate(1, "")
        assert not gate.authenticate(1, TOKEN[:-1])
        assert not gate.authenticate(1, TOKEN + "x")
        assert not gate.allows(1) and gate.refused == 3
        assert gate.authenticate(1, f"  {TOKEN}\n")  # pasted with whitespace
    assert gate.allows(1) and not gate.allows(2)  # per client
    assert gate.refused == 3
    refusals = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(refusals) == 3 and all("client 1" in m for m in refusals)
    assert not any(TOKEN[:-1] in r.getMessage() for r in caplog.records)  # never the text entered
    gate.forget(1)  # disconnect
    assert not gate.allows(1)


def test_the_guard_calls_back_only_for_operators_and_counts_logs_shows_and_undoes_refusals(
    caplog: pytest.LogCaptureFixture,
) -> None:
    now = [100.0]
    gate = OperatorGate(required=True, token=TOKEN, clock=lambda: now[0])
    calls: list[int | None] = []
    undos: list[str] = []
    guarded = gate.guard("start", lambda e: calls.append(e.client_id), undo=lambda: undos.append("undo"))
    viewer, operator = FakeClient(7), FakeClient(8)
    assert gate.authenticate(8, TOKEN)
    with caplog.at_level(logging.WARNING, logger="swingfree.operator"):
        guarded(event(viewer))
        guarded(event(operator))
        guarded(event(None))  # the server's own value assignment: not an action of anyone
        assert calls == [8]
        assert gate.refused == 1 and undos == ["undo"]
        assert [r.getMessage() for r in caplog.records] == [
            "swingfree operator: refused start from client 7 (not an operator)"
        ]
        assert len(viewer.notes) == 1 and "start" in viewer.notes[0][1] and not operator.notes
        for _ in range(20):  # a viewer dragging: every event counted and undone, logged and shown once
            guarded(event(viewer))
        assert gate.refused == 21 and len(undos) == 21
        assert len(caplog.records) == 1 and len(viewer.notes) == 1
        now[0] += REPEAT_QUIET_S
        guarded(event(viewer))
        assert len(caplog.records) == 2 and len(viewer.notes) == 2
    assert calls == [8]


def test_the_gate_is_safe_across_threads() -> None:
    gate = OperatorGate(required=True, token=TOKEN)
    ids = range(400)

    def sign_in(start: int) -> None:
        for i in ids[start::4]:
            gate.authenticate(i, TOKEN if i % 2 == 0 else "wrong")

    threads = [threading.Thread(target=sign_in, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert all(gate.allows(i) == (i % 2 == 0) for i in ids)
    assert gate.refused == 200


def test_token_files(tmp_path: Path) -> None:
    good = tmp_path / "token"
    good.write_text(f"\n  {TOKEN}  \n")
    assert read_token(good) == TOKEN
    empty = tmp_path / "empty"
    empty.write_text(" \n\t")
    with pytest.raises(ParameterError, match="empty"):
        read_token(empty)
    with pytest.raises(ParameterError, match="cannot read"):
        read_token(tmp_path / "missing")
    with pytest.raises(ParameterError, match="cannot read"):
        read_token(tmp_path)  # a directory
    assert len(new_token()) >= 40 and new_token() != new_token()


def test_when_serve_turns_operator_mode_on(tmp_path: Path) -> None:
    gate, printed = operator_gate("127.0.0.1", None)
    assert not gate.required and printed is None
    gate, printed = operator_gate("localhost", None)
    assert not gate.required and printed is None
    gate, printed = operator_gate("0.0.0.0", None)
    assert gate.required and printed is not None
    assert gate.authenticate(1, printed) and not gate.authenticate(2, printed + "x")
    token_file = tmp_path / "token"
    token_file.write_text(TOKEN + "\n")
    gate, printed = operator_gate("127.0.0.1", str(token_file))
    assert gate.required and printed is None and gate.authenticate(1, TOKEN)


# --------------------------------------------------------------------------- every control is guarded


class RecordingOperator:
    """An ``Operator`` that records each command it is given."""

    def __init__(self) -> None:
        self.calls: list[str] = []
        self.args: list[tuple[Any, ...]] = []

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)

        def command(*args: Any, **kwargs: Any) -> None:
            self.calls.append(name)
            self.args.append(args)

        return command


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(params=["simulated", "live+autopilot"])
def dashboard(request: pytest.FixtureRequest) -> Iterator[tuple[Dashboard, RecordingOperator, OperatorGate]]:
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    op = RecordingOperator()
    gate = OperatorGate(required=True, token=TOKEN)
    simulated = request.param == "simulated"
    try:
        dash = Dashboard(
            server, op, ("adaptive", "lqr"), ("real time", "2x"), initial=case(1), simulated=simulated,
            autopilot=not simulated, gate=gate,
        )  # fmt: skip
        yield dash, op, gate
        dash.close()
    finally:
        server.stop()


def fire_every_control(server: viser.ViserServer, client: FakeClient) -> int:
    """Call every update, click and hold callback of every shared GUI control as ``client``; how many."""
    n = 0
    for handle in list(server.gui._gui_input_handle_from_uuid.values()):
        impl = handle._impl
        callbacks = list(impl.update_cb)
        if isinstance(handle, viser.GuiButtonHandle):
            callbacks += [cb for cbs in handle._button_impl.hold_cbs_from_freq.values() for cb in cbs]
        for cb in callbacks:
            cb(viser.GuiEvent(client=client, client_id=client.client_id, target=handle))  # type: ignore[arg-type]
            n += 1
    return n


def test_no_dashboard_control_reaches_the_operator_for_a_viewer(
    dashboard: tuple[Dashboard, RecordingOperator, OperatorGate],
) -> None:
    dash, op, gate = dashboard
    viewer = FakeClient(client_id=41)
    fired = fire_every_control(dash.server, viewer)
    assert fired >= 30  # sliders, buttons, dropdowns: the page was really searched
    assert op.calls == []
    assert gate.refused >= 30 - 5  # all but the view controls (camera, force arrow, downloads) refused


def test_the_same_controls_reach_the_operator_once_signed_in(
    dashboard: tuple[Dashboard, RecordingOperator, OperatorGate],
) -> None:
    dash, op, gate = dashboard
    operator = FakeClient(client_id=42)
    assert gate.authenticate(42, TOKEN)
    fire_every_control(dash.server, operator)
    commands = [
        "prepare",
        "start_flight",
        "stop_flight",
        "reset",
        "set_gains",
        "revert_gains",
        "default_gains",
    ]
    commands.append("set_plant" if dash.plant is not None else "confirm")
    for command in commands:
        assert command in op.calls, command
    assert gate.refused == 0


# ------------------------------------------------------------------------------------------ the CLI


def _lines(stream: Any, into: queue.Queue[str]) -> None:
    for line in stream:
        into.put(line)


def _wait_line(lines: queue.Queue[str], text: str, seen: list[str], timeout: float = 120.0) -> str:
    """The first line holding ``text`` (the timeout only guards against a hang)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            continue
        seen.append(line)
        if text in line:
            return line
    raise AssertionError(f"no line with {text!r} in {seen}")


def test_serve_on_the_network_prints_a_generated_token(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--host", "0.0.0.0", "--port", "0", "--flights", str(tmp_path)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    out_lines: queue.Queue[str] = queue.Queue()
    err_lines: queue.Queue[str] = queue.Queue()
    readers = [
        threading.Thread(target=_lines, args=(proc.stdout, out_lines), daemon=True),
        threading.Thread(target=_lines, args=(proc.stderr, err_lines), daemon=True),
    ]
    for r in readers:
        r.start()
    out: list[str] = []
    err: list[str] = []
    try:
        line = _wait_line(err_lines, "operator token: ", err)
        _wait_line(out_lines, "ground station: http://", out)  # up and serving
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        for r in readers:
            r.join(timeout=10)
    assert proc.returncode == 0, err
    assert line.startswith("swingfree serve: operator token: "), line
    token = line.split("operator token: ", 1)[1].split()[0]
    assert len(token) >= 40
    while not err_lines.empty():
        err.append(err_lines.get())
    while not out_lines.empty():
        out.append(out_lines.get())
    assert sum(token in x for x in err) == 1 and not any(token in x for x in out)  # one line, stderr only


def test_serve_with_a_missing_or_empty_token_file_exits_2_with_one_line(tmp_path: Path) -> None:
    missing = run_cli("serve", "--port", "0", "--operator-token", str(tmp_path / "nope"), cwd=tmp_path)
    assert missing.returncode == 2
    assert missing.stderr.strip().count("\n") == 0 and "--operator-token" in missing.stderr
    assert "Traceback" not in missing.stderr and missing.stdout == ""
    (tmp_path / "empty").write_text("\n")
    empty = run_cli("serve", "--port", "0", "--operator-token", str(tmp_path / "empty"), cwd=tmp_path)
    assert empty.returncode == 2 and empty.stderr.strip().count("\n") == 0 and "empty" in empty.stderr


def type_into(handle: Any, value: Any, client: FakeClient) -> None:
    """What viser does when a browser edits a shared field: the value changes, then the callbacks run."""
    handle._impl.value = value
    for cb in handle._impl.update_cb:
        cb(viser.GuiEvent(client=client, client_id=client.client_id, target=handle))  # type: ignore[arg-type]


def test_a_viewer_cannot_choose_the_gains_file_an_operator_loads(
    dashboard: tuple[Dashboard, RecordingOperator, OperatorGate], tmp_path: Path
) -> None:
    dash, op, gate = dashboard
    good, evil = tmp_path / "good.toml", tmp_path / "evil.toml"
    good.write_text("[gains]\nk_px = 2.5\n")
    evil.write_text("[gains]\nk_px = 0.01\n")
    operator, viewer = FakeClient(client_id=50), FakeClient(client_id=51)
    assert gate.authenticate(50, TOKEN)
    field = dash.gains.gains_path
    type_into(field, str(good), operator)
    type_into(field, str(evil), viewer)
    assert field.value == str(good) and gate.refused == 1  # put back at once
    for cb in dash.gains.load._impl.update_cb:
        cb(viser.GuiEvent(client=operator, client_id=50, target=dash.gains.load))  # type: ignore[arg-type]
    assert op.calls == ["set_gains"] and op.args == [({"k_px": 2.5},)]


def test_the_arm_confirmation_is_checked_again_when_it_is_clicked() -> None:
    from web.autopilot_panel import AutopilotPanel

    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    gate = OperatorGate(required=True, token=TOKEN)
    calls: list[str] = []
    try:
        panel = AutopilotPanel(
            server,
            on_arm=lambda: calls.append("arm"),
            on_disarm=lambda: calls.append("disarm"),
            on_kill=lambda: calls.append("kill"),
            gate=gate,
        )
        client = FakeClient(client_id=60)
        assert gate.authenticate(60, TOKEN)
        for cb in panel.arm_button._impl.update_cb:  # Arm: the dialog opens (in that browser only)
            cb(viser.GuiEvent(client=client, client_id=60, target=panel.arm_button))  # type: ignore[arg-type]
        yes = client.gui.add_button.return_value.on_click.call_args_list[0].args[0]  # its "Arm" button
        gate.forget(60)  # the browser left (or another one clicks it): no longer an operator
        yes(viser.GuiEvent(client=client, client_id=60, target=None))  # type: ignore[arg-type]
        assert calls == [] and gate.refused == 1
        assert gate.authenticate(60, TOKEN)
        yes(viser.GuiEvent(client=client, client_id=60, target=None))  # type: ignore[arg-type]
        assert calls == ["arm"]
    finally:
        server.stop()
