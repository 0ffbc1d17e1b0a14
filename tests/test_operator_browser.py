"""Operator mode in a real browser: Debian's chromium through Playwright, a real viser server on 127.0.0.1.

The ground station runs with an operator token. The tests run in file order like a session in a lab: a
browser opens the page as a viewer and tries to fly (refused, and the loop's state shows nothing reached it),
enters a wrong token (refused, counted), enters the right one and flies and tunes; a second browser stays a
viewer and never sees the token; closing the operator's browser forgets it. Every check of an effect reads
the server's state (the loop's snapshot, the gate), not only the page.
"""

from __future__ import annotations

import secrets
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from app.ground.dashboard import GroundStation, start_ground_station
from core.params import Gains
from web.operator_gate import TOKEN_LABEL, OperatorGate

pytestmark = [pytest.mark.browser, pytest.mark.network]

TOKEN = "op-" + secrets.token_urlsafe(24)
VIEWPORT = {"width": 1440, "height": 900}
#: Generous upper bounds for a software-rendered browser on a busy machine (only hangs hit them).
PAGE_MS = 120_000
WAIT_S = 60.0


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[GroundStation]:
    gate = OperatorGate(required=True, token=TOKEN)
    gs = start_ground_station(host="127.0.0.1", port=0, flights=tmp_path_factory.mktemp("flights"), gate=gate)
    yield gs
    gs.close()


def gate_of(station: GroundStation) -> OperatorGate:
    return station.dashboard.gate


def wait_until(pred: Callable[[], Any], what: str, timeout: float = WAIT_S) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out waiting for {what}")


def snapshot_if(station: GroundStation, pred: Callable[[Any], bool]) -> Any:
    """The loop's snapshot if ``pred`` holds for it, else None."""
    snap = station.session.snapshot()
    return snap if pred(snap) else None


def open_page(browser: Any, station: GroundStation) -> tuple[Any, int]:
    """A new browser page on the dashboard, and its viser client id."""
    before = set(station.server.get_clients())
    page = browser.new_page(viewport=VIEWPORT)
    page.set_default_timeout(PAGE_MS)
    page.goto(f"http://127.0.0.1:{station.port}/")
    page.get_by_role("button", name="Start").wait_for(timeout=PAGE_MS)
    token_field(page).wait_for(timeout=PAGE_MS)
    new = wait_until(lambda: set(station.server.get_clients()) - before, "the page's client")
    for close in page.locator(".mantine-Notification-closeButton").all():  # "software WebGL" notice
        close.click()
    return page, next(iter(new))


def token_field(page: Any) -> Any:
    """The input of the row labelled ``Operator token``."""
    return page.locator(f'div:has(> div > p > label:text-is("{TOKEN_LABEL}")) input')


def operator_state(page: Any) -> str:
    return page.locator("[data-testid=operator-state]").get_attribute("data-operator")


def set_duration(page: Any, seconds: float) -> None:
    box = page.get_by_label("Duration (s)")
    box.fill(f"{seconds:g}")
    box.evaluate("e => e.blur()")


def sign_in(page: Any, text: str) -> None:
    field = token_field(page)
    field.fill(text)
    field.evaluate("e => e.blur()")
    page.get_by_role("button", name="Sign in").click()


def k_px_thumb(page: Any) -> Any:
    slider_id = page.locator("label", has_text="k_px").first.get_attribute("for")
    return page.locator(f'[id="{slider_id}"] [role="slider"]')


def k_px_box(page: Any) -> Any:
    slider_id = page.locator("label", has_text="k_px").first.get_attribute("for")
    return page.locator(f'[id="{slider_id}"] + .mantine-NumberInput-root input')


@pytest.fixture(scope="module")
def viewer(browser: Any, station: GroundStation) -> Iterator[tuple[Any, int]]:
    page, cid = open_page(browser, station)
    yield page, cid
    page.close()


@pytest.fixture(scope="module")
def second(browser: Any, station: GroundStation) -> Iterator[tuple[Any, int]]:
    """Another browser, open while the first one signs in."""
    page, cid = open_page(browser, station)
    yield page, cid
    page.close()


def test_a_viewer_sees_the_flight_and_a_masked_token_field(
    viewer: tuple[Any, int], station: GroundStation
) -> None:
    page, cid = viewer
    assert operator_state(page) == "no"
    assert not gate_of(station).allows(cid)
    for name in ("Start", "Stop", "Reset", "Sign in"):
        assert page.get_by_role("button", name=name).count() == 1, name
    assert page.locator("[data-testid=phase]").get_attribute("data-phase") == "ready"
    assert token_field(page).count() == 1
    assert token_field(page).evaluate("e => getComputedStyle(e).webkitTextSecurity") == "disc"


def test_a_viewer_cannot_start_a_flight(viewer: tuple[Any, int], station: GroundStation) -> None:
    page, _ = viewer
    gate = gate_of(station)
    refused = gate.refused
    page.get_by_role("button", name="Start").click()
    wait_until(lambda: gate.refused > refused, "the refusal")
    page.get_by_text("Refused: viewers cannot fly").first.wait_for(timeout=PAGE_MS)
    snap = station.session.snapshot()
    assert snap.phase == "ready" and snap.flight == 0
    # Nor prepare one: the duration it types is refused and put back.
    duration, refused = snap.duration, gate.refused
    set_duration(page, 600.0)
    wait_until(lambda: gate.refused > refused, "the refused duration")
    wait_until(
        lambda: float(page.get_by_label("Duration (s)").input_value()) == duration, "the field put back"
    )
    assert station.session.snapshot().duration == duration


def test_a_viewer_cannot_change_a_gain(viewer: tuple[Any, int], station: GroundStation) -> None:
    page, _ = viewer
    gate = gate_of(station)
    default = Gains().k_px
    refused = gate.refused
    page.get_by_role("tab", name="Gains").click()
    thumb = k_px_thumb(page)
    thumb.focus()
    for _ in range(5):
        thumb.press("ArrowRight")
    wait_until(lambda: gate.refused > refused, "the refusal")
    handle = station.dashboard.gains.sliders.handles["k_px"]
    # The viewer's move is put back on the server and in the page; the loop never saw it.
    wait_until(lambda: handle.value == default, "the slider put back on the server")
    wait_until(lambda: float(k_px_box(page).input_value()) == default, "the slider put back in the page")
    snap = station.session.snapshot()
    assert snap.gains.k_px == default and snap.gains_seq == 0
    page.get_by_role("tab", name="Flight").click()


def test_a_wrong_token_is_refused_and_counted(viewer: tuple[Any, int], station: GroundStation) -> None:
    page, cid = viewer
    gate = gate_of(station)
    refused = gate.refused
    sign_in(page, TOKEN + "x")
    wait_until(lambda: gate.refused == refused + 1, "the refused sign-in")
    page.get_by_text("Wrong operator token").first.wait_for(timeout=PAGE_MS)
    assert not gate.allows(cid) and operator_state(page) == "no"
    page.get_by_role("button", name="Start").click()  # still a viewer
    wait_until(lambda: gate.refused == refused + 2, "the refused start")
    assert station.session.snapshot().phase == "ready"


def test_after_the_token_the_browser_flies_and_tunes(
    viewer: tuple[Any, int], second: tuple[Any, int], station: GroundStation
) -> None:
    page, cid = viewer
    gate = gate_of(station)
    assert not gate.allows(second[1])
    refused = gate.refused
    sign_in(page, TOKEN)
    wait_until(lambda: gate.allows(cid), "the sign-in")
    page.locator("[data-testid=operator-state][data-operator=yes]").wait_for(timeout=PAGE_MS)
    assert token_field(page).input_value() == ""  # not left in the field
    page.get_by_role("tab", name="Gains").click()
    thumb = k_px_thumb(page)
    thumb.focus()
    for _ in range(10):  # steps of 0.01 N/m
        thumb.press("ArrowRight")
    # a move previews the change; Apply asks the station for it (its guard predicts it first)
    page.get_by_role("button", name="Apply", exact=True).click()
    wanted = Gains().k_px + 0.10
    wait_until(lambda: snapshot_if(station, lambda v: abs(v.gains.k_px - wanted) < 1e-9), "the gain")
    page.get_by_role("tab", name="Flight").click()
    set_duration(page, 600.0)  # long enough to outlast the rest of the module on a slow machine
    wait_until(lambda: station.session.snapshot().duration == 600.0, "the duration in the loop")
    page.get_by_role("button", name="Start").click()
    snap = wait_until(lambda: snapshot_if(station, lambda v: v.phase == "flying"), "the flight")
    assert abs(snap.gains.k_px - wanted) < 1e-9 and snap.gains_seq > 0  # flown with the operator's gain
    assert gate.refused == refused


def test_a_second_browser_stays_a_viewer_and_never_saw_the_token(
    viewer: tuple[Any, int], second: tuple[Any, int], station: GroundStation
) -> None:
    other, other_id = second
    gate = gate_of(station)
    assert operator_state(other) == "no" and not gate.allows(other_id)
    # The token field is each browser's own: what the first one typed was never sent to this one.
    assert token_field(other).input_value() == ""
    assert TOKEN not in other.content()
    refused = gate.refused
    other.get_by_role("button", name="Stop").click()
    wait_until(lambda: gate.refused > refused, "the refused stop")
    assert station.session.snapshot().phase == "flying"
    other.close()
    wait_until(lambda: other_id not in station.server.get_clients(), "the second browser's disconnect")
    assert gate.allows(viewer[1])  # another browser leaving changes nothing for the operator


def test_the_operator_stops_and_a_closed_browser_is_forgotten(
    viewer: tuple[Any, int], station: GroundStation
) -> None:
    page, cid = viewer
    gate = gate_of(station)
    page.get_by_role("button", name="Stop").click()
    wait_until(lambda: station.session.snapshot().phase == "finished", "the end of the flight")
    page.close()
    wait_until(lambda: not gate.allows(cid), "the operator forgotten")
    assert cid not in station.server.get_clients()
