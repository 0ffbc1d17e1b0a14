"""``--zenoh-config`` reaches each zenoh session explicitly: no process-wide variable, two sessions of one process
with two configurations, and a malformed file is a one-line error of the command that was given it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from app.cli import main
from transports.zenoh_link import open_session, session_config


def test_two_sessions_of_one_process_keep_their_own_configurations(tmp_path: Path) -> None:
    first, second = tmp_path / "first.json5", tmp_path / "second.json5"
    first.write_text('{ id: "a1a1a1a1a1a1a1a1", scouting: { multicast: { enabled: false } } }')
    second.write_text('{ id: "b2b2b2b2b2b2b2b2", scouting: { multicast: { enabled: false } } }')
    a = open_session(config_file=str(first))
    b = open_session(config_file=str(second))
    try:
        assert str(a.info.zid()) == "a1a1a1a1a1a1a1a1"
        assert str(b.info.zid()) == "b2b2b2b2b2b2b2b2"
    finally:
        a.close()
        b.close()
    assert session_config().get_json("id") != session_config(config_file=str(first)).get_json("id")


@pytest.mark.parametrize(
    "command",
    [
        ["mocap-sim", "--zenoh-connect", "tcp/127.0.0.1:9"],
        ["fly", "--mocap", "zenoh", "--zenoh-connect", "tcp/127.0.0.1:9", "--duration", "1"],
    ],
)
def test_the_cli_hands_its_file_to_the_session_and_sets_no_variable(
    command: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("ZENOH_CONFIG", raising=False)
    bad = tmp_path / "bad.json5"
    bad.write_text("{ mode: ")  # cut off mid-file
    code = main([*command, "--zenoh-config", str(bad), "--flights", str(tmp_path / "flights")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and f"--zenoh-config {bad}" in err[0], err
    assert "ZENOH_CONFIG" not in os.environ
