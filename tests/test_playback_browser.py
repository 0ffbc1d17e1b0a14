"""3D playback in a real browser: a flight recorded by ``swingfree fly``, served by ``swingfree serve --flights``
(a child process on a free port), opened in the Library tab of Debian's chromium through Playwright.

The tests run in file order like an operator's session: open the flight, move the time slider and see the
quadrotor where the log says it was then, play, jump to the disturbance, a second browser that keeps the live
view while the first plays back (playback is per browser), and go back to the live loop, which kept flying
and recording meanwhile.
"""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from cli_process import run_cli

pytestmark = [pytest.mark.browser, pytest.mark.network]

ROOT = Path(__file__).resolve().parents[1]
VIEWPORT = {"width": 1440, "height": 1000}
#: Case 4 to just past its disturbance (19.5 s): a swing kick on the time line.
DURATION = "21"


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("flights")
    done = run_cli(
        "fly", "--flights", str(root), "--case", "4", "--duration", DURATION, "--no-report", cwd=ROOT
    )
    assert done.returncode == 0, done.stderr
    return root


@pytest.fixture(scope="module")
def recorded(library: Path) -> tuple[Path, pd.DataFrame]:
    (folder,) = [p for p in library.iterdir() if (p / "flight.parquet").exists()]
    return folder, pd.read_parquet(folder / "flight.parquet", columns=["t", "x", "y", "z"])


@pytest.fixture(scope="module")
def server(library: Path) -> Iterator[str]:
    """``swingfree serve --flights DIR`` on a free port; yields its URL."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--flights", str(library), "--port", "0"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    lines: queue.Queue[str] = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout or ()], daemon=True).start()
    url = None
    seen: list[str] = []
    end = time.monotonic() + 120.0
    while url is None and time.monotonic() < end and proc.poll() is None:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            continue
        seen.append(line)
        if line.startswith("swingfree ground station: "):
            url = line.split(": ", 1)[1].split()[0]
    try:
        assert url is not None, "serve did not start:\n" + "".join(seen)
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=60)


@pytest.fixture(scope="module")
def page(browser: Any, server: str) -> Iterator[Any]:
    pg = browser.new_page(viewport=VIEWPORT)
    pg.goto(server)
    pg.get_by_role("button", name="Start").wait_for(timeout=30_000)
    pg.wait_for_function("() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/quad']")
    for close in pg.locator(".mantine-Notification-closeButton").all():  # "software WebGL" notice
        close.click()
    yield pg
    pg.close()


def quad_position(page: Any) -> np.ndarray:
    return np.array(
        page.evaluate(
            "() => { const p = window.__viserMutable.nodeRefFromName['/quad'].position; return [p.x, p.y, p.z]; }"
        )
    )


def wait_quad_moved(page: Any, before: np.ndarray, timeout: float = 30.0) -> np.ndarray:
    """The quad's scene position once it differs from ``before`` (m); fails after ``timeout`` s."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        now = quad_position(page)
        if np.max(np.abs(now - before)) > 1e-4:
            page.wait_for_timeout(300)  # the rest of the same update (one atomic batch) lands with it
            return quad_position(page)
        page.wait_for_timeout(50)
    raise AssertionError(f"the quad did not move from {before}")


def logged_near(log: pd.DataFrame, t: float, samples: float = 1.0) -> np.ndarray:
    """The logged quad positions (m) within ``samples`` samples of flight time ``t`` (s)."""
    dt = float(np.median(np.diff(log["t"].to_numpy())))
    near = log[(log["t"] - t).abs() <= samples * dt + 1e-9]
    return near[["x", "y", "z"]].to_numpy()


def distance_to(points: np.ndarray, p: np.ndarray) -> float:
    return float(np.min(np.linalg.norm(points - p[None, :], axis=1)))


def slider_box(page: Any, label: str) -> Any:
    slider_id = page.locator("label", has_text=label).first.get_attribute("for")
    return page.locator(f'[id="{slider_id}"] + .mantine-NumberInput-root input')


def set_time(page: Any, t: float) -> None:
    box = slider_box(page, "Time (s)")
    box.fill(f"{t:g}")
    box.press("Enter")


def test_library_tab_lists_the_recorded_flight(page: Any, recorded: tuple[Path, pd.DataFrame]) -> None:
    folder, _ = recorded
    page.get_by_role("tab", name="Library").click()
    row = page.locator(f'[data-testid=library-table] tr[data-folder="{folder.name}"]')
    row.wait_for(timeout=30_000)
    text = row.inner_text()
    assert "case4" in text and "adaptive" in text and "sim" in text
    assert "21.0 s" in text  # duration


def test_opening_a_flight_and_moving_the_slider_puts_the_quad_where_the_log_says(
    page: Any, recorded: tuple[Path, pd.DataFrame]
) -> None:
    folder, log = recorded
    # The loop flies a flight of its own meanwhile: playback must not disturb it.
    page.get_by_role("tab", name="Flight").click()
    duration = page.get_by_label("Duration (s)")
    duration.fill("600")
    duration.evaluate("e => e.blur()")
    page.wait_for_timeout(500)
    page.get_by_role("button", name="Start").click()
    page.wait_for_function("() => document.querySelector('[data-testid=phase]').dataset.phase === 'flying'")
    page.get_by_role("tab", name="Library").click()
    page.get_by_role("combobox", name="Flight").click()
    page.get_by_role("option", name=folder.name, exact=True).click()
    page.get_by_role("button", name="Open").click()
    page.locator(f'[data-testid=playback][data-folder="{folder.name}"]').wait_for(timeout=60_000)
    # The events are on the time line: the disturbance of case 4 is a mark.
    marks = page.locator(".mantine-Slider-markLabel").all_inner_texts()
    assert "kick" in marks, marks
    start = logged_near(log, 0.0, 0.0)[0]
    first = quad_position(page)
    if np.max(np.abs(first - start)) > 1e-4:  # the first frame of the playback may still be on its way
        first = wait_quad_moved(page, quad_position(page))
    assert np.allclose(first, start, atol=1e-4), (first, start)
    for t in (3.2, 11.75):
        before = quad_position(page)
        set_time(page, t)
        shown = wait_quad_moved(page, before)
        assert distance_to(logged_near(log, t), shown) < 1e-4, (t, shown, logged_near(log, t))
        assert distance_to(logged_near(log, t), shown) < distance_to(logged_near(log, t + 0.5), shown)
    # The loop flew on while we watched: its clock in the status bar advances.
    t_loop = float(page.locator("[data-testid=t]").inner_text())
    page.wait_for_function(
        f"() => parseFloat(document.querySelector('[data-testid=t]').innerText) > {t_loop + 0.5}"
    )
    assert page.locator("[data-testid=phase]").get_attribute("data-phase") == "flying"


def test_play_runs_along_the_log_to_its_end(page: Any, recorded: tuple[Path, pd.DataFrame]) -> None:
    _, log = recorded
    before = quad_position(page)
    set_time(page, 17.0)
    wait_quad_moved(page, before)
    box_id = slider_box(page, "Time (s)").evaluate("e => e.id")
    page.get_by_role("button", name="Play").click()
    # Playing at 1x, the slider follows flight time and playback pauses at the end of the record.
    page.wait_for_function(
        f"() => parseFloat(document.getElementById('{box_id}').value) >= {float(log['t'].iloc[-1]) - 0.01}",
        timeout=120_000,
    )
    end = log[["x", "y", "z"]].to_numpy()[-1]
    deadline = time.monotonic() + 30.0
    shown = quad_position(page)
    while np.max(np.abs(shown - end)) > 1e-4 and time.monotonic() < deadline:
        page.wait_for_timeout(100)
        shown = quad_position(page)
    assert np.allclose(shown, end, atol=1e-4), (shown, end)
    page.get_by_role("button", name="Play").wait_for(timeout=30_000)
    assert page.get_by_role("button", name="Pause").is_disabled()
    before = quad_position(page)
    set_time(page, 19.5)  # the disturbance (the "kick" mark)
    shown = wait_quad_moved(page, before)
    assert distance_to(logged_near(log, 19.5), shown) < 1e-4


def open_second_browser(browser: Any, server: str) -> Any:
    """Another browser (its own context, so its own viser client) on the same ground station."""
    other = browser.new_page(viewport=VIEWPORT)
    other.goto(server)
    other.get_by_role("button", name="Start").wait_for(timeout=30_000)
    other.wait_for_function(
        "() => window.__viserMutable && window.__viserMutable.nodeRefFromName['/quad']", timeout=120_000
    )
    return other


def loop_quad(page: Any) -> np.ndarray:
    """Where the status bar says the loop's quadrotor is, m (3 decimals)."""
    return np.array([float(v) for v in page.locator("[data-testid=quad]").inner_text().split(",")])


def scene_and_status_quad(page: Any) -> tuple[np.ndarray, np.ndarray]:
    """The quad's scene position and the status bar's loop position (m), read in one turn of the page's
    event loop: no update can land between the two while the loop flies on (two reads could straddle one)."""
    scene, status = page.evaluate(
        """() => {
            const p = window.__viserMutable.nodeRefFromName['/quad'].position;
            return [[p.x, p.y, p.z], document.querySelector('[data-testid=quad]').innerText];
        }"""
    )
    return np.array(scene), np.array([float(v) for v in status.split(",")])


def wait_quad_at_loop(page: Any, atol: float, timeout: float = 30.0) -> tuple[np.ndarray, np.ndarray]:
    """The quad's scene position and the loop's (status bar) once they agree within ``atol`` m, both read
    together each time; the last pair read after ``timeout`` s."""
    end = time.monotonic() + timeout
    while True:
        shown, loop = scene_and_status_quad(page)
        if np.max(np.abs(shown - loop)) <= atol or time.monotonic() > end:
            return shown, loop
        page.wait_for_timeout(100)


def test_a_second_browser_keeps_the_live_view_while_the_first_plays_back(
    browser: Any, server: str, page: Any, recorded: tuple[Path, pd.DataFrame]
) -> None:
    """Playback is per browser: B connects while A plays a flight back, A moves its slider, and B's quad
    stays where the loop says (its status bar), not where the log says; B's Library tab has no playback."""
    _, log = recorded
    assert page.locator("[data-testid=playback]").is_visible()  # A is playing the flight back (paused)
    other = open_second_browser(browser, server)
    try:
        assert other.locator("[data-testid=phase]").get_attribute("data-phase") == "flying"
        shown, loop = wait_quad_at_loop(other, 5e-3)
        assert np.allclose(shown, loop, atol=5e-3), (shown, loop)
        other.get_by_role("tab", name="Library").click()
        other.get_by_role("button", name="Open").wait_for(timeout=30_000)
        assert not other.locator("[data-testid=playback]").is_visible()
        assert other.locator("label", has_text="Time (s)").count() == 0  # A's slider is A's alone
        # A moves its slider to the start of the recorded flight, far from where the loop flies now.
        t = 1.0
        before = quad_position(page)
        set_time(page, t)
        shown_a = wait_quad_moved(page, before)
        assert distance_to(logged_near(log, t), shown_a) < 1e-4, (shown_a, logged_near(log, t))
        shown_b = quad_position(other)
        loop = loop_quad(other)
        assert distance_to(logged_near(log, t), loop) > 0.3  # the two places are far apart
        assert distance_to(logged_near(log, t), shown_b) > 0.3, shown_b
        shown_b, loop = wait_quad_at_loop(other, 5e-3)
        assert np.allclose(shown_b, loop, atol=5e-3), (shown_b, loop)
        # B's live view follows the loop: its clock moves on while A stays paused on the log.
        t_loop = float(other.locator("[data-testid=t]").inner_text())
        other.wait_for_function(
            f"() => parseFloat(document.querySelector('[data-testid=t]').innerText) > {t_loop + 0.5}"
        )
        assert np.allclose(quad_position(page), shown_a, atol=1e-6)
    finally:
        other.close()


def test_back_to_live_shows_the_loop_again_and_its_flight_joins_the_library(page: Any) -> None:
    page.get_by_role("tab", name="Flight").click()
    page.get_by_role("button", name="Stop").click()
    page.wait_for_function(
        "() => document.querySelector('[data-testid=phase]').dataset.phase === 'finished'", timeout=60_000
    )
    page.get_by_role("tab", name="Library").click()
    page.locator("[data-testid=library-table] tbody tr").nth(1).wait_for(timeout=60_000)  # the loop's flight
    before = quad_position(page)
    page.get_by_role("button", name="Back to live").click()
    shown = wait_quad_moved(page, before)
    loop = np.array([float(v) for v in page.locator("[data-testid=quad]").inner_text().split(",")])
    assert np.allclose(shown, loop, atol=2e-3), (shown, loop)  # the status shows 3 decimals
    assert not page.locator("[data-testid=playback]").is_visible()
