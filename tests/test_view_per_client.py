"""How a browser looks at the flight is its own: two Chromium pages on one ground station (the ``slack`` case,
whose thrust cut slackens the cable for about 0.3 s), each with its own camera preset and force arrow.

The tests run in file order like two operators' session: A looks from the top while B keeps the overview and
then follows the quadrotor; the flight's short slack interval stays latched in both status bars after it ends
(until the next flight starts); A hides the force arrow while B keeps it, live and while A plays the flight
back. Every wait is on a condition, with a generous timeout (a software-rendered browser on a busy machine).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from app.ground.dashboard import GroundStation, start_ground_station
from core.scenarios import case
from web.scene import camera_pose, scene_center

pytestmark = [pytest.mark.browser, pytest.mark.network]

VIEWPORT = {"width": 1440, "height": 900}
#: The browser's camera position in the world frame (m): three.js's, under the scene root's z-up rotation.
CAMERA_JS = """() => {
    const m = window.__viserMutable;
    const p = m.camera.position.clone();
    p.applyQuaternion(m.nodeRefFromName[''].quaternion.clone().invert());
    return [p.x, p.y, p.z];
}"""
#: Whether the browser draws the force arrow (the node it renders under that name: the server's, or its own).
FORCE_JS = "() => window.__viserMutable.nodeRefFromName['/force'].visible"
SLACK_CASE = case("slack")


@dataclass
class Browser:
    """One page and the viser client it is (its per-client handle on the server)."""

    page: Any
    client: Any


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[GroundStation]:
    gs = start_ground_station(
        host="127.0.0.1", port=0, flights=tmp_path_factory.mktemp("flights"), scenario=SLACK_CASE
    )
    yield gs
    gs.close()


def wait_for(what: str, cond: Callable[[], Any], timeout: float = 60.0) -> Any:
    """``cond()`` once it is truthy; fails after ``timeout`` s with ``what``."""
    end = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def set_arrow(x: Browser, shown: bool, what: str) -> None:
    """Tick (``shown``) or untick ``x``'s Force arrow box and wait until its scene agrees. The box is clicked
    only while it disagrees, so a click that a starved page swallows (seen once beside a CPU hog: the arrow
    stayed for 60 s) is given again, and a slow one never twice."""
    end = time.monotonic() + 60.0
    while True:
        box = x.page.get_by_label("Force arrow")
        if box.is_checked() != shown:
            box.click()
        try:
            wait_for(what, lambda: bool(x.page.evaluate(FORCE_JS)) == shown, timeout=10.0)
            return
        except AssertionError:
            if time.monotonic() > end:
                raise


def open_browser(browser: Any, station: GroundStation) -> Browser:
    before = set(station.server.get_clients())
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(f"http://127.0.0.1:{station.port}/")
    page.get_by_role("button", name="Start").wait_for(timeout=60_000)
    page.wait_for_function(
        "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/force']", timeout=60_000
    )
    for close in page.locator(".mantine-Notification-closeButton").all():  # "software WebGL" notice
        close.click()
    (cid,) = wait_for("the page's client", lambda: set(station.server.get_clients()) - before)
    return Browser(page, station.server.get_clients()[cid])


@pytest.fixture(scope="module")
def pages(browser: Any, station: GroundStation) -> Iterator[tuple[Browser, Browser]]:
    a = open_browser(browser, station)
    b = open_browser(browser, station)
    yield a, b
    a.page.close()
    b.page.close()


def choose(page: Any, label: str, option: str) -> None:
    page.get_by_role("combobox", name=label).click()
    page.get_by_role("option", name=option, exact=True).click()


def shown_camera(b: Browser) -> np.ndarray:
    return np.array(b.page.evaluate(CAMERA_JS))


def preset_position(station: GroundStation, preset: str) -> np.ndarray:
    """Where ``preset`` puts the camera for the loop's flight layout, m (``follow``: at the quad)."""
    v = station.session.snapshot()
    assert v.plant is not None
    center = scene_center(v.start, v.target, v.plant.l)
    return camera_pose(preset, center, np.asarray(v.q[:3], float))[0]


def wait_camera_at(b: Browser, where: np.ndarray, atol: float = 1e-3) -> np.ndarray:
    """The browser's camera once it is within ``atol`` m of ``where``; and its handle says the same."""
    shown = wait_for(f"the camera at {where}", lambda: np.allclose(shown_camera(b), where, atol=atol))
    assert shown
    assert np.allclose(b.client.camera.position, where, atol=atol), b.client.camera.position
    return shown_camera(b)


def status_latch(page: Any) -> dict[str, float] | None:
    """The latched slack of the status bar: count, start and length (s); None when there is none."""
    node = page.locator("[data-testid=slack-latch]")
    if node.count() == 0:
        return None
    return {k: float(node.get_attribute(f"data-{k}") or "nan") for k in ("count", "start", "duration")}


def flight_time(page: Any) -> float:
    return float(page.locator("[data-testid=t]").inner_text())


def test_each_browser_has_its_own_camera_and_force_arrow(pages: tuple[Browser, Browser]) -> None:
    for b in pages:
        assert b.page.get_by_role("combobox", name="Camera").count() == 1
        assert b.page.get_by_label("Force arrow").count() == 1
        assert b.page.get_by_role("combobox", name="Camera").input_value() == "overview"
    assert pages[0].client.client_id != pages[1].client.client_id


def test_a_camera_preset_moves_only_that_browsers_camera(
    station: GroundStation, pages: tuple[Browser, Browser]
) -> None:
    a, b = pages
    overview, top, side = (preset_position(station, p) for p in ("overview", "top", "side"))
    for x in pages:
        wait_camera_at(x, overview)
    choose(a.page, "Camera", "top")
    wait_camera_at(a, top)
    # B's camera, in its browser and its handle, stayed where it was; its dropdown too.
    assert np.allclose(shown_camera(b), overview, atol=1e-3), shown_camera(b)
    assert np.allclose(b.client.camera.position, overview, atol=1e-3)
    assert b.page.get_by_role("combobox", name="Camera").input_value() == "overview"
    choose(b.page, "Camera", "side")
    wait_camera_at(b, side)
    assert np.allclose(shown_camera(a), top, atol=1e-3), shown_camera(a)
    assert a.page.get_by_role("combobox", name="Camera").input_value() == "top"


def test_follow_tracks_the_quad_in_one_browser_and_a_short_slack_stays_latched(
    station: GroundStation, pages: tuple[Browser, Browser]
) -> None:
    """B follows the climbing quadrotor while A's top view stays put; the thrust cut's slack interval (about
    0.3 s from t = 0.3 s) is over long before the test looks, and both status bars still show it."""
    a, b = pages
    choose(b.page, "Camera", "follow")
    wait_camera_at(b, preset_position(station, "follow"))
    top = preset_position(station, "top")
    start_b = shown_camera(b)
    duration = a.page.get_by_label("Duration (s)")
    duration.fill("600")  # long enough for every test of the live flight; stopped by hand
    duration.evaluate("e => e.blur()")
    wait_for("the long flight prepared", lambda: station.session.snapshot().duration == 600.0)
    a.page.get_by_role("button", name="Start").click()
    cut_start, cut_length = SLACK_CASE.thrust_cut or (0.0, 0.0)
    wait_for("flight time past the slack", lambda: flight_time(a.page) > cut_start + cut_length + 1.0, 120.0)
    for x in pages:
        assert x.page.locator("[data-testid=cable]").get_attribute("data-slack") == "0"  # taut again now
        latch = wait_for("the latched slack", lambda x=x: status_latch(x.page), 30.0)
        assert latch["count"] == 1, latch
        assert cut_start <= latch["start"] <= cut_start + cut_length + 0.2, latch
        assert 0.0 < latch["duration"] < 0.8, latch
        text = x.page.locator("[data-testid=slack-latch]").inner_text()
        assert text.startswith("\u26a0 cable went SLACK at t = ") and text.endswith(" s)"), text
    # The quadrotor climbed 1 m: B's camera went up with it, A's did not move.
    climbed = float(station.session.snapshot().q[2]) - SLACK_CASE.q0[2]
    assert climbed > 0.5, climbed
    wait_for("B's camera up with the quad", lambda: shown_camera(b)[2] - start_b[2] > 0.5 * climbed, 30.0)
    assert np.allclose(b.client.camera.look_at, station.session.snapshot().q[:3], atol=0.1)
    assert np.allclose(shown_camera(a), top, atol=1e-3), shown_camera(a)
    assert np.allclose(a.client.camera.position, top, atol=1e-3)


def test_hiding_the_force_arrow_hides_it_in_that_browser_only(
    station: GroundStation, pages: tuple[Browser, Browser]
) -> None:
    a, b = pages
    assert station.session.snapshot().phase == "flying"
    for x in pages:
        wait_for("the force arrow shown", lambda x=x: x.page.evaluate(FORCE_JS))
    set_arrow(a, False, "A's force arrow hidden")
    assert b.page.evaluate(FORCE_JS) and b.page.get_by_label("Force arrow").is_checked()
    b.page.wait_for_timeout(500)  # a few more frames of the flight: B keeps its arrow, A keeps it hidden
    assert b.page.evaluate(FORCE_JS) and not a.page.evaluate(FORCE_JS)
    set_arrow(b, False, "B's force arrow hidden")
    set_arrow(a, True, "A's force arrow shown again")
    b.page.wait_for_timeout(500)
    assert a.page.evaluate(FORCE_JS) and not b.page.evaluate(FORCE_JS)
    set_arrow(b, True, "B's force arrow shown again")


def test_the_latch_lasts_until_the_next_flight_and_counts_its_own_slack(
    station: GroundStation, pages: tuple[Browser, Browser]
) -> None:
    a, _ = pages
    a.page.get_by_role("button", name="Stop").click()
    wait_for("the flight saved", lambda: (v := station.session.snapshot()).last is not None and v.saving == 0)
    wait_for("the status on the ground", lambda: a.page.locator("[data-testid=phase]").get_attribute(
        "data-phase") == "finished")  # fmt: skip
    latch = status_latch(a.page)
    assert latch is not None and latch["count"] == 1, latch  # on the ground, still shown
    assert station.session.snapshot().duration == 600.0
    a.page.get_by_role("button", name="Start").click()
    cut_start, cut_length = SLACK_CASE.thrust_cut or (0.0, 0.0)
    wait_for(
        "the second flight past its slack",
        lambda: station.session.snapshot().flight == 2 and flight_time(a.page) > cut_start + cut_length + 1.0,
        120.0,
    )
    # This flight's own interval, not the first flight's added to it.
    latch = wait_for("the latched slack", lambda: status_latch(a.page), 30.0)
    assert latch["count"] == 1 and cut_start <= latch["start"] <= cut_start + cut_length + 0.2, latch


def test_a_hidden_arrow_stays_hidden_in_that_browsers_playback(
    station: GroundStation, pages: tuple[Browser, Browser]
) -> None:
    """A, with its arrow hidden, plays the first flight back (a scene of its own, paused at its start) while
    B watches the live flight with its arrow; A's toggle acts on its playback, then on its live view."""
    a, b = pages
    assert station.session.snapshot().phase == "flying"
    set_arrow(a, False, "A's force arrow hidden")
    first = station.session.snapshot().last
    assert first is not None
    a.page.get_by_role("tab", name="Library").click()
    a.page.locator(f'[data-testid=library-table] tr[data-folder="{first.folder.name}"]').wait_for(
        timeout=60_000
    )
    choose(a.page, "Flight", first.folder.name)
    a.page.get_by_role("button", name="Open").click()
    a.page.locator(f'[data-testid=playback][data-folder="{first.folder.name}"]').wait_for(timeout=60_000)
    a.page.wait_for_timeout(500)
    assert not a.page.evaluate(FORCE_JS) and b.page.evaluate(FORCE_JS)
    a.page.get_by_role("tab", name="Flight").click()
    set_arrow(a, True, "A's playback arrow shown")  # paused playback: shown at once all the same
    set_arrow(a, False, "A's playback arrow hidden")
    a.page.get_by_role("tab", name="Library").click()
    a.page.get_by_role("button", name="Back to live").click()
    wait_for("A back to live", lambda: not a.page.locator("[data-testid=playback]").is_visible())
    a.page.wait_for_timeout(500)
    assert not a.page.evaluate(FORCE_JS) and b.page.evaluate(FORCE_JS)
    a.page.get_by_role("tab", name="Flight").click()
    set_arrow(a, True, "A's live arrow shown")
    a.page.get_by_role("button", name="Stop").click()
