"""A floor-to-floor mission flown from the dashboard in a real browser (Debian's chromium through Playwright,
viser on 127.0.0.1, the simulated plant), with operator mode on.

The tests run in file order like a session: a viewer is refused every mission control (nothing reaches the
loop); the operator signs in and flies the floor case: *Take off* (held), a *Step test* (two legs whose
metrics appear on the page), *Go to* a point clicked in the 3D scene, *Set down and land* (held). Each step
is checked on the page and, at the end, in the flight's log in the flight library (modes, legs, events).
The dashboard's own speed control flies it as fast as the machine allows; nothing is timed on the wall clock.
"""

from __future__ import annotations

import dataclasses
import json
import re
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
from test_dashboard_browser import choose, open_page, wait_snapshot
from test_operator_browser import open_page as open_viewer
from test_operator_browser import sign_in

from app.ground.dashboard import GroundStation, start_ground_station
from core.metrics import leg_metrics
from core.scenarios import case
from web.operator_gate import OperatorGate

pytestmark = [pytest.mark.browser, pytest.mark.network]

TOKEN = "op-" + secrets.token_urlsafe(24)
WAIT_S = 120.0


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[GroundStation]:
    gate = OperatorGate(required=True, token=TOKEN)
    sc = dataclasses.replace(case("floor"), duration=900.0)  # the flight ends with the mission, not before
    gs = start_ground_station(
        host="127.0.0.1",
        port=0,
        flights=tmp_path_factory.mktemp("flights"),
        scenario=sc,
        gate=gate,
    )
    yield gs
    gs.close()


@pytest.fixture(scope="module")
def page(browser: Any, station: GroundStation) -> Iterator[Any]:
    pg = open_page(browser, station)
    yield pg
    pg.close()


def hold(page: Any, station: GroundStation, label: str, until: Any) -> Any:
    """Hold the button ``label`` down until the loop's snapshot satisfies ``until``; release; the snapshot."""
    button = page.get_by_role("button", name=label)
    button.scroll_into_view_if_needed()
    button.hover()  # waits until the button is stable where the pointer is (panels re-render under load)
    box = button.bounding_box()
    page.mouse.down()
    try:
        return wait_snapshot(station, until, WAIT_S)
    except AssertionError as exc:
        v = station.session.snapshot()
        raise AssertionError(f"{label}: mode {v.mode}, message {v.message!r}, box {box}") from exc
    finally:
        page.mouse.up()


def message(page: Any, said: str) -> str:
    page.wait_for_function(
        "said => { const m = document.querySelector('[data-testid=message]'); return m && m.textContent.includes(said); }",
        arg=said,
        timeout=60_000,
    )
    return page.locator("[data-testid=message]").inner_text()


def test_the_operator_starts_on_the_floor(page: Any, station: GroundStation) -> None:
    sign_in(page, TOKEN)
    page.wait_for_function(
        "() => document.querySelector('[data-testid=operator-state]').dataset.operator === 'yes'"
    )
    choose(page, "Sim speed", "2x")
    wait_snapshot(station, lambda v: v.speed == "2x")
    page.get_by_role("button", name="Start").click()
    snap = wait_snapshot(station, lambda v: v.phase == "flying" and v.mode == "ground", WAIT_S)
    # On the floor (drawn at ground_z), the payload lying on it beside the vehicle: the cable drawn slack.
    assert snap.ground_z == -3.2 and snap.payload[2] == pytest.approx(-3.2, abs=0.05)
    page.wait_for_function("() => window.__viserMutable.nodeRefFromName['/floor'].visible", timeout=60_000)


def test_a_viewer_is_refused_the_mission_controls(browser: Any, station: GroundStation) -> None:
    gate = station.dashboard.gate
    before = gate.refused
    viewer, _ = open_viewer(browser, station)
    try:
        hold(viewer, station, "Take off (hold 1.5 s)", lambda v: gate.refused > before)
        viewer.get_by_role("button", name="Go", exact=True).click()
        viewer.get_by_role("button", name="Pick in scene").click()
        viewer.get_by_role("tab", name="Gains").click()
        viewer.get_by_role("button", name="Run step test").click()
        viewer.get_by_role("button", name="Load mission file").click()
        wait_snapshot(station, lambda v: gate.refused >= before + 5, 30.0)
    finally:
        viewer.close()
    snap = station.session.snapshot()
    assert snap.mode == "ground" and snap.leg == 0  # nothing reached the loop
    assert "operator" not in snap.message


def test_the_operator_takes_off_by_holding_the_button(page: Any, station: GroundStation) -> None:
    page.get_by_role("tab", name="Gains").click()  # the step test's fields, ready before the legs start
    for label, value in (("Step (m)", "0.3"), ("Hold (s)", "8")):
        box = page.get_by_label(label)
        box.fill(value)
        box.evaluate("e => e.blur()")
    page.get_by_role("tab", name="Flight").click()
    hold(page, station, "Take off (hold 1.5 s)", lambda v: v.mode in ("takeoff", "lift"))
    message(page, "operator take off")
    wait_snapshot(station, lambda v: v.mode == "track" and v.leg >= 1, WAIT_S)
    page.wait_for_function("() => document.querySelector('[data-testid=leg]') !== null", timeout=60_000)


def test_a_step_test_shows_each_leg_beside_its_gains(page: Any, station: GroundStation) -> None:
    page.get_by_role("tab", name="Gains").click()
    leg_before = station.session.snapshot().leg
    page.get_by_role("button", name="Run step test").click()  # during the mission's first leg (20 s)
    text = message(page, "step test +0.3 m in x")
    assert "held 8 s" in text
    first = wait_snapshot(station, lambda v: v.leg > leg_before, WAIT_S).leg  # the step's first half
    page.get_by_role("tab", name="Flight").click()
    choose(page, "Sim speed", "as fast as possible")  # the legs now end only on the operator's request
    assert wait_snapshot(station, lambda v: v.speed == "as fast as possible")
    page.get_by_role("tab", name="Gains").click()
    # The two halves end; each one's metrics are computed off the loop thread and shown.
    wait_snapshot(station, lambda v: len({r["leg"] for r in v.leg_results} & {first, first + 1}) == 2, WAIT_S)
    rows = page.locator("[data-testid=leg-result]")
    page.wait_for_function(
        "n => [...document.querySelectorAll('[data-testid=leg-result]')].filter(r => +r.dataset.leg >= n).length >= 2",
        arg=first,
        timeout=60_000,
    )
    shown = {int(r.get_attribute("data-leg")): r for r in rows.all()}
    for leg in (first, first + 1):
        assert shown[leg].get_attribute("data-axis") == "x"
        assert shown[leg].get_attribute("data-ta-x") != ""  # settled within the 8 s hold
        assert "k_px=" in shown[leg].inner_text()
    station.step_legs = (first, first + 1)  # type: ignore[attr-defined]
    station.step_ta = {leg: float(shown[leg].get_attribute("data-ta-x")) for leg in (first, first + 1)}  # type: ignore[attr-defined]
    page.get_by_role("tab", name="Flight").click()


def test_go_to_a_point_clicked_in_the_scene(page: Any, station: GroundStation) -> None:
    choose(page, "Camera", "top")
    page.get_by_role("button", name="Pick in scene").click()
    z_before = station.session.snapshot().q[2]
    canvas = page.locator("canvas").first.bounding_box()
    page.mouse.click(canvas["x"] + canvas["width"] / 2, canvas["y"] + canvas["height"] / 2)
    text = message(page, "go to (")
    x, y, z = (float(v) for v in re.search(r"go to \(([^)]*)\)", text).group(1).split(","))  # type: ignore[union-attr]
    assert abs(z - z_before) < 0.1  # at the vehicle's height
    station.go_to = (x, y, z)  # type: ignore[attr-defined]
    wait_snapshot(station, lambda v: float(np.hypot(v.q[0] - x, v.q[1] - y)) < 0.1, WAIT_S)


def test_set_down_and_land_and_the_log_has_it_all(page: Any, station: GroundStation) -> None:
    # Held on the page until the loop flies the set-down (as fast as possible the rest of the flight may be
    # over before the page is read again: what followed is judged on the log below).
    hold(page, station, "Set down and land (hold 1.5 s)", lambda v: v.mode == "setdown")
    snap = wait_snapshot(
        station, lambda v: v.phase == "finished" and v.saving == 0 and v.last is not None, 300.0
    )
    folder: Path = snap.last.folder
    df = pd.read_parquet(folder / "flight.parquet")
    meta = json.loads(pq.read_schema(folder / "flight.parquet").metadata[b"swingfree"])
    assert meta["ended"] == "mission complete"
    mode = df["mode"].to_numpy()
    modes = [m for i, m in enumerate(mode) if i == 0 or m != mode[i - 1]]
    assert modes == ["ground", "takeoff", "lift", "track", "setdown", "offset", "landing", "ground"], modes
    ops = [e["details"]["action"] for e in meta["events"] if e["kind"] == "operator"]
    assert ops == ["takeoff", "legs", "legs", "setdown"], ops
    assert not [e for e in meta["events"] if e["kind"] == "legs_refused"]
    # The step test's two legs: in the log, with the T_a the page showed.
    legs = {r["leg"]: r for r in leg_metrics({c: df[c].to_numpy() for c in df.columns})}
    for leg in station.step_legs:  # type: ignore[attr-defined]
        assert legs[leg]["axes"]["x"]["T_a"] == pytest.approx(station.step_ta[leg], abs=0.05)  # type: ignore[attr-defined]
    assert legs[station.step_legs[0]]["target"][0] == pytest.approx(
        legs[station.step_legs[1]]["target"][0] + 0.3
    )  # type: ignore[attr-defined]
    # Go to: the target moved to the clicked point and was held there until the set-down.
    x, y, z = station.go_to  # type: ignore[attr-defined]
    before_setdown = df[df["mode"] == "track"].iloc[-1]
    assert (before_setdown["x_d"], before_setdown["y_d"], before_setdown["z_d"]) == pytest.approx(
        (x, y, z), abs=0.01
    )
