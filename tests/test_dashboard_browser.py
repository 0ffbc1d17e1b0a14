"""The dashboard in a real browser: Debian's chromium driven by Playwright, a real viser server on 127.0.0.1.

One ground station and one browser serve the whole module (start-up is the slow part). The tests run in
file order and build on each other like an operator's session: look, fly, tune, stop, review.

``pytest -m docs tests/test_dashboard_browser.py`` also writes ``docs/dashboard.png`` (the README's screenshot): a full case-1
flight, then a case-4 flight in the air with the first one's metrics on the page.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq
import pytest

from app.ground.dashboard import GroundStation, start_ground_station

pytestmark = [pytest.mark.browser, pytest.mark.network]

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = ROOT / "test-artifacts"
VIEWPORT = {"width": 1440, "height": 900}


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[GroundStation]:
    gs = start_ground_station(host="127.0.0.1", port=0, flights=tmp_path_factory.mktemp("flights"))
    yield gs
    gs.close()


def open_page(browser: Any, station: GroundStation) -> Any:
    page = browser.new_page(viewport=VIEWPORT)
    page.goto(f"http://127.0.0.1:{station.port}/")
    page.get_by_role("button", name="Start").wait_for(timeout=20_000)
    page.wait_for_function("() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/quad']")
    for close in page.locator(".mantine-Notification-closeButton").all():  # "software WebGL" notice
        close.click()
    return page


@pytest.fixture(scope="module")
def page(browser: Any, station: GroundStation) -> Iterator[Any]:
    pg = open_page(browser, station)
    yield pg
    pg.close()


def quad_position(page: Any) -> list[float]:
    return page.evaluate(
        "() => { const p = window.__viserMutable.nodeRefFromName['/quad'].position; return [p.x, p.y, p.z]; }"
    )


def choose(page: Any, label: str, option: str) -> None:
    page.get_by_role("combobox", name=label).click()
    page.get_by_role("option", name=option, exact=True).click()


def slider_thumb(page: Any, label: str) -> Any:
    """The thumb of the slider labelled ``label`` (viser ties the label to the slider root by id)."""
    slider_id = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f'[id="{slider_id}"] [role="slider"]')


def slider_box(page: Any, label: str) -> Any:
    slider_id = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f'[id="{slider_id}"] + .mantine-NumberInput-root input')


def wait_snapshot(station: GroundStation, pred: Any, timeout: float = 20.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        snap = station.session.snapshot()
        if pred(snap):
            return snap
        time.sleep(0.02)
    raise AssertionError(f"timed out: phase {station.session.snapshot().phase}")


def retry_until(act: Any, done: Any, timeout: float = 60.0, patience: float = 10.0) -> None:
    """``act()``, then again every ``patience`` s until ``done()`` (the station's side of it) holds: a
    software-rendered page starved beside a CPU hog was seen to swallow an input (CI: the refusal of a
    typed gain, a Stop click, never reached the station). An act that was only slow is not repeated."""
    end = time.monotonic() + timeout
    while True:
        act()
        retry = min(time.monotonic() + patience, end)
        while time.monotonic() < retry:
            if done():
                return
            time.sleep(0.05)
        if time.monotonic() >= end:
            raise AssertionError(f"the station did not see it within {timeout:g} s")


def test_page_loads_with_the_named_controls(page: Any) -> None:
    for name in ("Start", "Stop", "Reset", "Kick payload"):
        assert page.get_by_role("button", name=name).count() == 1, name
    for name in ("Scenario", "Controller", "Sim speed", "Camera"):
        assert page.get_by_role("combobox", name=name).count() == 1, name
    for name in ("Flight", "Gains", "Plant"):
        assert page.get_by_role("tab", name=name).count() == 1, name
    assert page.get_by_role("tab", name="Live plots (last 20 s)").count() == 1
    assert page.get_by_role("tab", name="Gain conditions").count() == 1
    assert page.locator("[data-testid=phase]").get_attribute("data-phase") == "ready"
    charts = page.evaluate("() => Object.keys(window.__viserTestpoints.uplots).length")
    assert charts == 4
    nodes = page.evaluate("() => Object.keys(window.__viserSceneTree.getState())")
    for node in (
        "/ground",
        "/target/barrier",
        "/quad/body",
        "/quad/rotor0",
        "/cable",
        "/payload",
        "/trails/quad",
    ):
        assert node in nodes
    assert quad_position(page) == pytest.approx([-0.5, 1.5, -1.6], abs=1e-6)


def test_start_moves_the_quad_and_plots_stream(page: Any, station: GroundStation) -> None:
    duration = page.get_by_label("Duration (s)")
    duration.fill("600")
    duration.evaluate("e => e.blur()")
    wait_snapshot(station, lambda v: v.duration == 600.0)
    before = quad_position(page)
    page.get_by_role("button", name="Start").click()
    page.wait_for_function("() => document.querySelector('[data-testid=phase]').dataset.phase === 'flying'")
    # The quad leaves its start within a few seconds of flight; a loaded machine may fly slower than real
    # time, so wait for it (the browser's own scene) instead of a fixed wall-clock time.
    end = time.monotonic() + 60.0
    after = quad_position(page)
    while time.monotonic() < end and max(abs(a - b) for a, b in zip(after, before, strict=True)) <= 0.05:
        page.wait_for_timeout(100)
        after = quad_position(page)
    assert max(abs(a - b) for a, b in zip(after, before, strict=True)) > 0.05, (before, after)
    # What the browser shows is the loop's state. The browser trails the loop by its render lag (0.4 m
    # was seen at 1 m/s on a loaded machine), so compare once the quad has slowed near its target.
    end = time.monotonic() + 60.0
    while True:
        shown, loop = quad_position(page), list(station.session.snapshot().q[:3])
        if max(abs(a - b) for a, b in zip(shown, loop, strict=True)) <= 0.05 or time.monotonic() > end:
            break
        page.wait_for_timeout(100)
    assert shown == pytest.approx(loop, abs=0.05)
    # The status bar shows the simulated cable taut, with the plant's tension in N (the payload's weight
    # and its swing: about m_p g = 0.75 N for case 1).
    cable = page.locator("[data-testid=cable]")
    assert cable.get_attribute("data-slack") == "0"
    text = cable.inner_text()
    assert "taut" in text and text.endswith(" N") and "SLACK" not in text, text
    assert 0.1 < float(text.split()[-2]) < 5.0, text
    # Plot updates per second: pushed by the server, and applied by the browser (distinct data arrays of
    # the error chart). A software-rendered browser on a busy machine applies fewer than a real one.
    dash = station.dashboard
    pushed0, wall0 = dash.plot_updates, time.monotonic()
    rate = page.evaluate(
        """() => new Promise(resolve => {
            const chart = Object.values(window.__viserTestpoints.uplots)[0].chart;
            let last = chart.data, n = 0;
            const id = setInterval(() => { if (chart.data !== last) { last = chart.data; n++; } }, 2);
            setTimeout(() => { clearInterval(id); resolve(n / 2.0); }, 2000);
        })"""
    )
    pushed = (dash.plot_updates - pushed0) / (time.monotonic() - wall0)
    print(f"plot updates per second: pushed {pushed:.1f}, applied by the browser {rate:.1f}")
    # Behaviour, not a rate (a loaded machine renders fewer; benchmarks/loop_with_browser.py measures it):
    # the server keeps pushing and the browser keeps applying new data while the flight goes on.
    assert pushed > 0.0, pushed
    assert rate * 2.0 >= 3, f"the browser applied only {rate * 2.0:g} plot updates in 2 s"


def test_moving_the_k_px_slider_changes_the_gain_the_loop_uses(page: Any, station: GroundStation) -> None:
    page.get_by_role("tab", name="Gains").click()
    thumb = slider_thumb(page, "k_px")
    thumb.focus()
    for _ in range(5):  # 5 steps of 0.01 N/m
        thumb.press("ArrowRight")
    # a move previews the change; Apply asks the station for it (its guard predicts it first)
    page.get_by_role("button", name="Apply", exact=True).click()
    snap = wait_snapshot(station, lambda v: abs(v.gains.k_px - 4.95) < 1e-9)
    assert snap.phase == "flying"
    assert float(slider_box(page, "k_px").input_value()) == pytest.approx(4.95)
    # A value outside the safe range is refused with a message, and the slider keeps the gain in force.
    box = slider_box(page, "k_py")
    retry_until(lambda: box.fill("150"), lambda: "refused" in station.dashboard.status.message.content)
    page.locator("[data-testid=message]", has_text="refused").wait_for(timeout=30_000)
    assert "k_py=150 is outside its safe range" in page.locator("[data-testid=message]").inner_text()
    assert station.session.snapshot().gains.k_py == 4.9


def test_metrics_table_appears_after_the_flight(page: Any, station: GroundStation) -> None:
    page.get_by_role("tab", name="Flight").click()
    stop = page.get_by_role("button", name="Stop")
    retry_until(stop.click, lambda: station.session.snapshot().phase != "flying")
    table = page.locator("[data-testid=metrics-table]")
    table.wait_for(timeout=60_000)
    assert table.locator("tbody tr").count() == 5
    snap = wait_snapshot(station, lambda v: v.last is not None)
    folder = snap.last.folder
    df = pd.read_parquet(folder / "flight.parquet", columns=["t", "gain_k_px"])
    k = df["gain_k_px"].to_numpy()
    assert k[0] == 4.9 and k[-1] == pytest.approx(4.95)  # the slider's gain, seen by the loop, in the log
    meta = json.loads(pq.read_schema(folder / "flight.parquet").metadata[b"swingfree"])
    assert any(e["kind"] == "gain_change" and "k_px" in e["details"]["changed"] for e in meta["events"])
    assert page.get_by_role("button", name="Download log (flight.parquet)").is_enabled()
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / "dashboard.png"))


def test_a_second_browser_and_a_reload_see_the_same_state(
    browser: Any, page: Any, station: GroundStation
) -> None:
    other = open_page(browser, station)
    try:
        other.locator("[data-testid=metrics-table]").wait_for(timeout=10_000)
        assert other.locator("[data-testid=phase]").get_attribute("data-phase") == "finished"
        assert quad_position(other) == pytest.approx(quad_position(page), abs=1e-6)
        other.get_by_role("tab", name="Gains").click()
        assert float(slider_box(other, "k_px").input_value()) == pytest.approx(4.95)
        other.reload()
        other.locator("[data-testid=metrics-table]").wait_for(timeout=20_000)
        # A camera preset is the browser's own: "top" looks straight down from 9 m above the flight in the
        # browser that chose it (the newest client, after the reload) and leaves the first browser's view.
        other.get_by_role("tab", name="Flight").click()
        before = {cid: float(c.camera.position[2]) for cid, c in station.server.get_clients().items()}
        choose(other, "Camera", "top")
        end = time.monotonic() + 20.0
        heights: dict[int, float] = {}
        while time.monotonic() < end:
            heights = {cid: float(c.camera.position[2]) for cid, c in station.server.get_clients().items()}
            if len(heights) == 2 and abs(heights[max(heights)] - (-2.1925 + 9.0)) < 0.05:
                break
            time.sleep(0.05)
        assert len(heights) == 2 and abs(heights[max(heights)] - 6.8075) < 0.05, heights
        first = min(heights)
        assert abs(heights[first] - before[first]) < 1e-6 and abs(heights[first] - 6.8075) > 1.0, heights
        choose(other, "Camera", "overview")
    finally:
        other.close()


@pytest.mark.docs  # refreshes docs/dashboard.png; deselected by default: pytest -m docs
def test_docs_screenshot(browser: Any, station: GroundStation) -> None:
    page = open_page(browser, station)
    page.set_viewport_size({"width": 1600, "height": 1000})
    station.session.default_gains()
    duration = page.get_by_label("Duration (s)")
    duration.fill("30")
    duration.evaluate("e => e.blur()")
    wait_snapshot(station, lambda v: v.duration == 30.0)
    choose(page, "Sim speed", "as fast as possible")
    page.get_by_role("button", name="Start").click()  # flight 2: the paper's case 1 to the end
    wait_snapshot(station, lambda v: v.last is not None and v.last.flight == 2 and v.saving == 0, 60.0)
    choose(page, "Sim speed", "real time")
    choose(page, "Camera", "follow")
    duration.fill("600")
    duration.evaluate("e => e.blur()")
    wait_snapshot(station, lambda v: v.duration == 600.0)
    page.get_by_role("button", name="Start").click()  # flight 3: in the air for the picture
    wait_snapshot(station, lambda v: v.phase == "flying" and v.t > 9.0, 30.0)
    page.get_by_role("button", name="Kick payload").click()
    page.wait_for_timeout(2500)
    for close in page.locator(".mantine-Notification-closeButton").all():
        close.click()
    (ROOT / "docs").mkdir(exist_ok=True)
    page.screenshot(path=str(ROOT / "docs" / "dashboard.png"))
    page.get_by_role("button", name="Stop").click()
    page.close()
