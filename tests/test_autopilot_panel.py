"""The dashboard's autopilot panel: status rendering, hold-to-confirm kill, confirmations (viser server)."""

from __future__ import annotations

import socket

import pytest

from core.attitude import quat_from_euler, quat_ned_to_world
from core.autopilot import AutopilotStatus
from web.autopilot_panel import AutopilotPanel, HoldState, hold_released, hold_step, status_html


def test_hold_to_confirm_fires_once_after_the_hold_time() -> None:
    st = HoldState()
    fired = []
    for i in range(40):  # 20 Hz for 2 s
        st, progress, fire = hold_step(st, 10.0 + 0.05 * i, hold_s=1.5)
        fired.append(fire)
        assert 0.0 <= progress <= 1.0
    assert fired.count(True) == 1 and fired.index(True) == 30
    assert not hold_released(st, 10.0 + 0.05 * 39 + 0.1)
    assert hold_released(st, 10.0 + 0.05 * 39 + 1.2)


def test_a_hold_whose_events_a_busy_browser_delays_still_fires() -> None:
    # Events in bursts, up to 0.8 s apart (a software-rendered page beside a flight flown as fast as possible).
    st = HoldState()
    fired = 0
    for now in (0.0, 0.05, 0.85, 0.9, 0.95, 1.7, 1.75):
        st, _, fire = hold_step(st, now, hold_s=1.5)
        fired += fire
    assert fired == 1


def test_a_short_or_interrupted_hold_does_not_fire() -> None:
    st = HoldState()
    fires = 0
    for i in range(20):  # 1 s, released, then 1 s again: never 1.5 s in one hold
        st, _, fire = hold_step(st, 0.05 * i)
        fires += fire
    for i in range(20):
        st, _, fire = hold_step(st, 5.0 + 0.05 * i)
        fires += fire
    assert fires == 0


def test_status_html_shows_link_armed_mode_battery_and_attitudes() -> None:
    assert "no autopilot link" in status_html(None)
    assert "waiting for heartbeat" in status_html(AutopilotStatus(t=0.0))
    q_ap = quat_ned_to_world(quat_from_euler(0.1, 0.0, 0.0))
    s = AutopilotStatus(
        t=1.0,
        connected=True,
        link_ok=True,
        autopilot="px4",
        system_id=1,
        armed=True,
        mode="OFFBOARD",
        offboard=True,
        battery_voltage=15.9,
        battery_remaining=12.0,
        attitude=q_ap,
        commanded_q=(1.0, 0.0, 0.0, 0.0),
        commanded_thrust=0.52,
        signing=True,
        rejected=3,
    )
    text = status_html(s)
    for part in (
        "link OK",
        "ARMED",
        "OFFBOARD",
        "15.90 V",
        "12 %",
        "+5.7",
        "error</span> 5.7",
        "signed, 3 rejected",
    ):
        assert part in text, part
    lost = status_html(AutopilotStatus(t=5.0, connected=True, link_ok=False, heartbeat_age=2.4))
    assert "LINK LOST (2.4 s)" in lost


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.network
def test_panel_on_a_viser_server() -> None:
    import viser

    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    calls: list[str] = []
    now = [0.0]
    try:
        panel = AutopilotPanel(
            server,
            on_arm=lambda: calls.append("arm"),
            on_disarm=lambda: calls.append("disarm"),
            on_kill=lambda: calls.append("kill"),
            clock=lambda: now[0],
        )
        panel.update(None)
        panel.update(AutopilotStatus(t=0.0, connected=True, link_ok=True, mode="POSCTL"))
        assert "POSCTL" in panel.status.content
        for i in range(32):  # the browser's hold events at 20 Hz
            now[0] = 0.05 * i
            panel._kill_held(None)
        assert calls == ["kill"] and panel.kill_progress.value == pytest.approx(100.0)
        now[0] += 1.5
        panel.update(None)  # released: the progress bar resets
        assert panel.kill_progress.value == 0.0 and not panel.kill_progress.visible
    finally:
        server.stop()
