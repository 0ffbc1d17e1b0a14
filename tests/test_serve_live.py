"""The dashboard flying a live vehicle, end to end with real parts.

(a) ``swingfree mocap-sim`` in its own process, the ``serve --mocap zenoh`` ground station in this process
(zenoh on 127.0.0.1, scouting off), headless Debian chromium: Start flies, the quad converges toward the
target, a gain slider change reaches the loop (the log's ``gain_k_px`` column), the mocap stopping
(``--stop-after``) shows as ``hold`` then ``land`` in the dashboard and is recorded as ``failsafe`` events,
the Plant tab is absent, KILL and Confirm are there.
(b) ``serve --mavlink`` against the pymavlink autopilot emulator on 127.0.0.1 UDP: the Autopilot panel shows
link, armed state and mode; Arm behind its confirmation arms the emulator in OFFBOARD.
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq
import pytest
from test_dashboard_browser import VIEWPORT, slider_thumb
from test_zenoh_live import NEAR_START, endpoint, free_port, spawn

from app.ground.dashboard import GroundStation, start_live_station
from app.station.mavlink_settings import MavlinkSettings
from app.station.settings import LiveSettings
from core.scenarios import apply_overrides, case

pytestmark = [pytest.mark.browser, pytest.mark.network]


VEHICLE = "dash"
STOP_AFTER = 7.0  # s of simulated flight before mocap-sim stops publishing


def wait_snapshot(station: GroundStation, pred: Any, timeout: float = 20.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        snap = station.session.snapshot()
        if pred(snap):
            return snap
        time.sleep(0.02)
    snap = station.session.snapshot()
    raise AssertionError(f"timed out: phase {snap.phase}, mode {snap.mode}, message {snap.message!r}")


def open_page(browser: Any, station: GroundStation) -> Any:
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(f"http://127.0.0.1:{station.port}/")
    page.get_by_role("button", name="Start").wait_for(timeout=20_000)
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()
    return page


@pytest.fixture(scope="module")
def zenoh_station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[GroundStation, Path]]:
    base = tmp_path_factory.mktemp("serve_live")
    port = free_port()
    sim = spawn(
        ["mocap-sim", "--listen", endpoint(port), "--vehicle", VEHICLE, "--stop-after", str(STOP_AFTER),
         "--duration", "60", *NEAR_START, "--flights", str(base / "simlib")],
        base / "sim.log",
    )  # fmt: skip
    sc = apply_overrides(case(1), {"scenario.duration": 600.0})
    station = start_live_station(
        "127.0.0.1", 0, base / "library", sc, "adaptive", LiveSettings(),
        vehicle=VEHICLE, connect=[endpoint(port)],
    )  # fmt: skip
    try:
        yield station, base
    finally:
        station.close()
        sim.terminate()
        try:
            sim.wait(5)
        except subprocess.TimeoutExpired:
            sim.kill()


def test_serve_mocap_zenoh_flies_tunes_failsafes_and_records(
    browser: Any, zenoh_station: tuple[GroundStation, Path]
) -> None:
    station, _base = zenoh_station
    page = open_page(browser, station)
    try:
        # The vehicle on its stand, seen through mocap; no plant tab; live controls instead of the kick.
        snap = wait_snapshot(station, lambda v: abs(v.q[0] - 0.2) < 0.01, 20.0)
        assert snap.phase == "ready" and snap.mode == "idle" and snap.source == "zenoh"
        assert page.get_by_role("tab", name="Plant").count() == 0
        assert page.get_by_role("tab", name="Gains").count() == 1
        assert page.get_by_role("button", name="KILL (hold 1.5 s)").is_visible()
        assert page.get_by_role("button", name="Confirm (resume)").is_visible()
        assert not page.get_by_role("button", name="Kick payload").is_visible()
        target = snap.target
        e0 = math.dist(snap.q[:3], target)

        page.get_by_role("button", name="Start").click()
        page.wait_for_function(
            "() => document.querySelector('[data-testid=phase]').dataset.phase === 'flying'"
        )
        snap = wait_snapshot(station, lambda v: v.mode == "track" and v.recording and v.t > 3.0, 15.0)
        # Read while tracking (mocap-sim stops at 7 s of flight), printed, not asserted: mocap-sim paces
        # 240 Hz in its own process and publishes fewer on a loaded machine. What must hold on any machine
        # is checked below on the counters: the station answers every sample it accepts.
        rate = snap.control_rate_hz
        # A gain slider step in the browser reaches the loop.
        page.get_by_role("tab", name="Gains").click()
        thumb = slider_thumb(page, "k_px")
        thumb.focus()
        for _ in range(10):
            thumb.press("ArrowRight")
        # a move previews the change; Apply asks the station for it (its guard predicts it first)
        page.get_by_role("button", name="Apply", exact=True).click()
        wait_snapshot(station, lambda v: abs(v.gains.k_px - 5.0) < 1e-9, 10.0)
        page.get_by_role("tab", name="Flight").click()
        snap = wait_snapshot(station, lambda v: v.t > 5.5, 15.0)
        e = math.dist(snap.q[:3], target)
        assert e < 0.5 * e0, (e0, e)
        # mocap-sim stops at 7 s of flight: hold within 150 ms, land within 1.2 s, shown in the browser.
        page.wait_for_function(
            "() => document.querySelector('[data-testid=mode]').textContent === 'land'", timeout=15_000
        )
        assert "mocap stale" in page.locator("[data-testid=reason]").inner_text()
        page.get_by_role("button", name="Stop").click()
        table = page.locator("[data-testid=metrics-table]")
        table.wait_for(timeout=30_000)
        snap = wait_snapshot(station, lambda v: v.last is not None and v.saving == 0, 30.0)
        folder = snap.last.folder
        df = pd.read_parquet(folder / "flight.parquet", columns=["t", "gain_k_px", "mode"])
        k = df["gain_k_px"].to_numpy()
        assert k[0] == 4.9 and k[-1] == pytest.approx(5.0)
        meta = json.loads(pq.read_schema(folder / "flight.parquet").metadata[b"swingfree"])
        assert meta["source"] == "zenoh" and meta["vehicle"] == VEHICLE
        failsafes = [e for e in meta["events"] if e["kind"] == "failsafe"]
        kinds = [(e["details"]["from"], e["details"]["to"]) for e in failsafes]
        assert ("track", "hold") in kinds and ("hold", "land") in kinds, kinds
        land = next(e["t"] for e in failsafes if e["details"]["to"] == "land")
        # The hold that led to the land (a loaded 2-core machine may show a short stale spell earlier).
        hold = max(e["t"] for e in failsafes if e["details"]["to"] == "hold" and e["t"] < land)
        # Stale 100 ms -> hold, 1 s -> land, never early: each event carries the mocap age its tick judged.
        # How late the watchdog wakes depends on the machine's load (67 ms once beside a CPU hog), so the
        # interval is printed; the simulated plant's deadlines are asserted in test_cli_fly.
        ages = {e["details"]["to"]: e["details"]["mocap_age"] for e in failsafes if e["t"] in (hold, land)}
        assert ages["hold"] > 0.1 and ages["land"] > 1.0, ages
        assert {"hold", "land"} <= set(df["mode"])
        # One command per accepted mocap sample. (The bounded mailbox drops the oldest payloads when the
        # loop falls behind and counts them; a dropped payload is never accepted. 11 were counted once in a
        # CI run beside a CPU hog, while the station was starting.)
        counters = meta["live"]["counters"]
        sample_cmds = counters["cmd_sent"] - counters["watchdog_ticks"]
        assert counters["mocap_accepted"] > 240 * 3, counters
        assert counters["mocap_accepted"] <= sample_cmds <= counters["mocap_accepted"] + 10, counters
        assert (folder / "metrics.json").exists()
        print(
            f"live dashboard flight: {rate:.0f} cmd/s; hold at {hold:.3f} s (mocap age {ages['hold']:.3f} s), "
            f"land {land - hold:.3f} s later (age {ages['land']:.3f} s); "
            f"{counters['mocap_accepted']} samples, {sample_cmds} sample commands, "
            f"{counters['mailbox_dropped']} dropped by the mailbox"
        )
    finally:
        page.close()


def test_serve_mavlink_shows_the_autopilot_panel(browser: Any, tmp_path: Path) -> None:
    from mavlink_emulator import AutopilotEmulator

    port = free_port()
    sc = apply_overrides(case(1), {"scenario.duration": 600.0})
    with AutopilotEmulator(f"udpout:127.0.0.1:{port}") as emu:
        station = start_live_station(
            "127.0.0.1", 0, tmp_path / "library", sc, "adaptive", LiveSettings(), vehicle="ap",
            mocap_zenoh=False, mavlink=(f"udpin:127.0.0.1:{port}", MavlinkSettings(wait_s=10.0)),
        )  # fmt: skip
        try:
            page = open_page(browser, station)
            status = page.locator("[data-testid=ap-status]")
            status.wait_for(timeout=10_000)
            page.locator("[data-testid=ap-link]", has_text="link OK").wait_for(timeout=10_000)
            assert page.locator("[data-testid=ap-armed]").inner_text() == "disarmed"
            assert page.locator("[data-testid=ap-mode]").inner_text() == "POSCTL"
            assert page.get_by_role("tab", name="Plant").count() == 0
            # The flight panel's own KILL gives way to the autopilot panel's (which also force-disarms).
            assert page.get_by_role("button", name="KILL (hold 1.5 s)").count() == 1
            page.get_by_role("button", name="Arm", exact=True).click()
            page.get_by_role("dialog").get_by_role("button", name="Arm", exact=True).click()
            page.locator("[data-testid=ap-armed]", has_text="ARMED").wait_for(timeout=15_000)
            page.locator("[data-testid=ap-mode]", has_text="OFFBOARD").wait_for(timeout=5_000)
            snap = wait_snapshot(station, lambda v: v.mode == "track" and v.autopilot.armed, 10.0)
            assert snap.source == "mavlink" and emu.armed
            page.close()
        finally:
            station.close()


def test_picking_a_case_keeps_the_plant_model_of_serve_set() -> None:
    from web.flight_panel import SCENARIOS, build_scenario, scenario_label

    base = apply_overrides(case(1), {"scenario.plant_model": "attitude", "scenario.attitude_tau": 0.08})
    label = {n: lab for lab, n in SCENARIOS.items()}
    sc = build_scenario(label[2], (0, 0, 0), (0, 0, 0), 30.0, base)
    assert sc.name == "case2" and sc.plant.m_p == case(2).plant.m_p
    assert (sc.plant_model, sc.attitude_tau) == ("attitude", 0.08)
    same = build_scenario(label[1], (0, 0, 0), (0, 0, 0), 30.0, base)
    assert same == apply_overrides(base, {"scenario.duration": 30.0})
    custom = build_scenario(label[None], (0.1, 0.2, -1.0), (0.3, 0.4, -1.5), 20.0, base)
    assert custom.name == "custom" and custom.plant_model == "attitude" and custom.target == (0.3, 0.4, -1.5)
    # The slack case has a label of its own: the hybrid cable and its thrust cut, with serve's plant model.
    slack = build_scenario(label["slack"], (0, 0, 0), (0, 0, 0), 10.0, base)
    assert (slack.name, slack.cable, slack.thrust_cut) == ("slack", "hybrid", case("slack").thrust_cut)
    assert slack.plant_model == "attitude" and scenario_label("slack") == label["slack"] != label[None]
