"""Live tuning that cannot hurt, in a real browser (Debian's chromium through Playwright, viser on 127.0.0.1,
the simulated plant flying the shipped tuned gains, docs/tuned-gains.toml).

The tests run in file order like an operator's session: a flight starts; the operator drags the ``k_py``
slider with the mouse to 10 N/m (about eight times the tuned gain: the closed loop is unstable); the Gains
tab previews it (the predicted step of the current and the proposed gains, the table of ``T_a``, swing,
tilt and damping margin) with the guard's refusal; *Apply* is refused with the reason on the dashboard, the
gains in force stay the tuned ones and the flight goes on. Then a safe change (``k_py`` 2 N/m) is applied,
watched and confirmed, and listed in the history; it is stored as set A, and one click switches back to
the tuned set. Nothing is timed on the wall clock: each step waits for
the state it needs (the page's, or the station's snapshot).
"""

from __future__ import annotations

import dataclasses
import tomllib
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from test_dashboard_browser import choose, open_page, slider_box, slider_thumb, wait_snapshot

from app.ground.dashboard import GroundStation, start_ground_station
from core.gain_sets import GainDecision, GainPreview
from core.params import Gains, with_values
from core.scenarios import case
from web.gain_preview import preview_html
from web.tuning import GainEdits

pytestmark = [pytest.mark.browser, pytest.mark.network]

ROOT = Path(__file__).resolve().parents[1]
TUNED: dict[str, object] = tomllib.loads((ROOT / "docs" / "tuned-gains.toml").read_text())["gains"]
WAIT_S = 120.0
PAGE_MS = 60_000
K_PY = 10.0


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[GroundStation]:
    sc = dataclasses.replace(case(1), gains=with_values(Gains(), TUNED), duration=600.0)
    gs = start_ground_station(
        host="127.0.0.1", port=0, flights=tmp_path_factory.mktemp("flights"), scenario=sc
    )
    yield gs
    gs.close()


@pytest.fixture(scope="module")
def page(browser: Any, station: GroundStation) -> Iterator[Any]:
    pg = open_page(browser, station)
    yield pg
    pg.close()


def drag_slider(page: Any, label: str, value: float, step: float = 0.01) -> float:
    """Drag the thumb of the slider ``label`` with the mouse to ``value``: across the track, then (the
    button still held) on by the remaining distance until the page shows ``value`` to the slider's ``step``
    or a pixel no longer moves it; the last steps (less than a pixel) with the arrow keys. The value the
    page shows."""
    thumb = slider_thumb(page, label)
    thumb.scroll_into_view_if_needed()
    thumb.hover()  # waits until the thumb is stable under the pointer
    lo, hi = (float(thumb.get_attribute(a)) for a in ("aria-valuemin", "aria-valuemax"))
    track = page.locator(f'[id="{slider_id(page, label)}"] .mantine-Slider-track').bounding_box()
    start = thumb.bounding_box()
    box = slider_box(page, label)
    x, y = start["x"] + start["width"] / 2, start["y"] + start["height"] / 2
    x1 = track["x"] + track["width"] * (value - lo) / (hi - lo)
    page.mouse.move(x, y)
    page.mouse.down()
    for i in range(1, 5):  # a drag: the slider moves (and is previewed) on the way
        page.mouse.move(x + (x1 - x) * i / 4, y)
    x = x1
    shown = float(box.input_value())
    for _ in range(8):
        if abs(shown - value) < step / 2:
            break
        x += (value - shown) / (hi - lo) * track["width"]
        page.mouse.move(x, y)
        shown = float(box.input_value())
    page.mouse.up()
    for _ in range(10):  # each round reads what the page shows, so a late update of the drag is seen
        shown = float(box.input_value())
        n = round((value - shown) / step)
        if n == 0:
            return shown
        for _ in range(abs(n)):
            thumb.press("ArrowRight" if n > 0 else "ArrowLeft")
        page.wait_for_function(
            "([el, v]) => parseFloat(el.value) !== v", arg=[box.element_handle(), shown], timeout=PAGE_MS
        )
    return float(box.input_value())


def slider_id(page: Any, label: str) -> str:
    return str(page.locator("label", has_text=label).first.get_attribute("for"))


def test_a_flight_on_the_tuned_gains(page: Any, station: GroundStation) -> None:
    page.get_by_role("button", name="Start").click()
    snap = wait_snapshot(station, lambda v: v.phase == "flying" and v.mode == "track" and v.t > 1.0, WAIT_S)
    assert snap.gains == with_values(Gains(), TUNED)
    page.get_by_role("tab", name="Gains").click()
    page.locator("[data-testid=gain-sets]").wait_for(timeout=PAGE_MS)
    page.wait_for_function(
        "() => document.querySelector('[data-testid=gain-sets]').dataset.inForce.split(',').includes('tuned')",
        timeout=PAGE_MS,
    )


def test_dragging_k_py_to_10_previews_the_refusal(page: Any, station: GroundStation) -> None:
    tuned = float(TUNED["k_py"])  # type: ignore[arg-type]
    shown = drag_slider(page, "k_py", K_PY)
    assert shown == pytest.approx(K_PY)
    # The station answered the preview of exactly this value: refused, and the page shows why.
    preview = wait_snapshot(
        station,
        lambda v: (
            v.gain_preview is not None
            and dict(v.gain_preview.changes) == {"k_py": K_PY}
            and v.gain_preview.prediction is not None
        ),
        WAIT_S,
    ).gain_preview
    assert preview.seq >= 2  # previewed on the way, not only at the end
    reason = preview.prediction.refused
    assert reason, "the guard accepted k_py = 10 on the tuned gains"
    block = page.locator("[data-testid=gain-preview][data-state=refused]")
    block.wait_for(timeout=PAGE_MS)
    assert "k_py=10" in block.inner_text()
    refusal = page.locator("[data-testid=gain-refusal]")
    assert reason in refusal.inner_text()
    # The plot and the table: the predicted step of the current and the proposed gains.
    assert page.locator("[data-testid=gain-preview-plot] svg polyline").count() == 8
    rows = {r.get_attribute("data-metric"): r for r in page.locator("[data-testid=preview-row]").all()}
    for metric in (
        "T_a.x",
        "T_a.y",
        "T_a.z",
        "max_swing_deg",
        "max_tilt_deg",
        "min_damping",
        "slowest_decay",
    ):
        assert metric in rows, metric
    current, proposed = preview.prediction.step
    assert float(rows["max_swing_deg"].get_attribute("data-current")) == pytest.approx(
        current.max_swing_deg, rel=1e-4
    )
    assert float(rows["max_swing_deg"].get_attribute("data-proposed")) == pytest.approx(
        proposed.max_swing_deg, rel=1e-4
    )
    assert float(rows["T_a.x"].get_attribute("data-current")) == pytest.approx(current.t_a["x"], rel=1e-4)
    damping = preview.prediction.margin[1].min_damping
    assert float(rows["min_damping"].get_attribute("data-proposed")) == pytest.approx(damping, rel=1e-4)
    # Only a preview: the loop flies the tuned gains, the slider keeps the value to apply.
    snap = station.session.snapshot()
    assert snap.gains.k_py == tuned and snap.phase == "flying"
    assert float(slider_box(page, "k_py").input_value()) == pytest.approx(K_PY)
    assert page.get_by_role("button", name="Apply", exact=True).is_enabled()


def test_apply_is_refused_with_the_reason_and_the_flight_goes_on(page: Any, station: GroundStation) -> None:
    tuned = with_values(Gains(), TUNED)
    before = station.session.snapshot()
    seq = before.gain_decision.seq if before.gain_decision is not None else 0
    page.get_by_role("button", name="Apply", exact=True).click()
    decision = wait_snapshot(
        station, lambda v: v.gain_decision is not None and v.gain_decision.seq > seq, WAIT_S
    ).gain_decision
    assert decision.outcome == "refused" and dict(decision.changes) == {"k_py": K_PY}, decision
    assert decision.reason
    # On the dashboard: the status line's message and the Gains tab's last decision, with the reason.
    message = page.locator("[data-testid=message]", has_text="refused")
    message.wait_for(timeout=PAGE_MS)
    assert "k_py=10" in message.inner_text() and decision.reason in message.inner_text()
    shown = page.locator(f"[data-testid=gain-decision][data-outcome=refused][data-seq='{decision.seq}']")
    shown.wait_for(timeout=PAGE_MS)
    assert decision.reason in shown.inner_text()
    # The gains in force are unchanged, and the slider shows them again.
    page.wait_for_function(
        "([el, v]) => Math.abs(parseFloat(el.value) - v) < 0.006",
        arg=[slider_box(page, "k_py").element_handle(), tuned.k_py],
        timeout=PAGE_MS,
    )
    t0 = station.session.snapshot().t
    snap = wait_snapshot(station, lambda v: v.t > t0 + 2.0, WAIT_S)
    assert snap.gains == tuned
    assert snap.phase == "flying" and snap.mode == "track"


def test_an_accepted_change_is_applied_watched_and_in_the_history(page: Any, station: GroundStation) -> None:
    tuned = with_values(Gains(), TUNED)
    assert drag_slider(page, "k_py", 2.0) == pytest.approx(2.0)
    page.locator("[data-testid=gain-preview][data-state=accepted]").wait_for(timeout=PAGE_MS)
    assert "k_py=2" in page.locator("[data-testid=gain-preview]").inner_text()
    seq = station.session.snapshot().gain_decision.seq
    page.get_by_role("button", name="Apply", exact=True).click()
    snap = wait_snapshot(
        station, lambda v: v.gain_decision.seq > seq and v.gain_decision.outcome != "refused", WAIT_S
    )
    assert dict(snap.gain_decision.changes) == {"k_py": 2.0}
    assert snap.gains == dataclasses.replace(tuned, k_py=2.0)
    # Watched for its first seconds against its prediction, then confirmed: on the page as well.
    confirmed = wait_snapshot(station, lambda v: v.gain_decision.outcome in ("confirmed", "reverted"), WAIT_S)
    assert confirmed.gain_decision.outcome == "confirmed", confirmed.gain_decision
    page.locator("[data-testid=gain-decision][data-outcome=confirmed]").wait_for(timeout=PAGE_MS)
    row = page.locator("[data-testid=gain-history-row][data-source=dashboard]").first
    row.wait_for(timeout=PAGE_MS)
    assert "k_py" in row.inner_text() and "2" in row.inner_text()


def test_one_click_back_to_the_tuned_set_and_a_set_stored_as_a(page: Any, station: GroundStation) -> None:
    tuned = with_values(Gains(), TUNED)
    page.get_by_role("button", name="Store as A").click()
    wait_snapshot(station, lambda v: "A" in v.gain_sets.sets and v.gain_sets.sets["A"]["k_py"] == 2.0, WAIT_S)
    choose(page, "Gain set", "tuned")
    seq = station.session.snapshot().gain_decision.seq
    page.get_by_role("button", name="Switch to this set").click()
    snap = wait_snapshot(station, lambda v: v.gain_decision.seq > seq, WAIT_S)
    assert snap.gain_decision.source == "set:tuned" and snap.gain_decision.outcome == "applied"
    assert snap.gains == tuned
    page.wait_for_function(
        "() => document.querySelector('[data-testid=gain-sets]').dataset.inForce.split(',').includes('tuned')",
        timeout=PAGE_MS,
    )
    page.wait_for_function(
        "([el, v]) => Math.abs(parseFloat(el.value) - v) < 0.006",
        arg=[slider_box(page, "k_py").element_handle(), tuned.k_py],
        timeout=PAGE_MS,
    )
    assert station.session.snapshot().phase == "flying"


# ------------------------------------------------------------------------------------ without a browser


def _view(gains: Gains, decision: GainDecision | None = None, seq: int = 0) -> Any:
    return SimpleNamespace(gains=gains, gains_seq=seq, gain_decision=decision)


def test_moves_are_previewed_until_apply_and_its_answer() -> None:
    edits, tuned = GainEdits(), with_values(Gains(), TUNED)
    assert edits.moved({"k_py": 9.0}, live=False) == ("preview", {"k_py": 9.0})
    assert edits.moved({"k_py": 10.0}, live=False) == ("preview", {"k_py": 10.0})
    assert edits.observe(_view(tuned)).overlay == {"k_py": 10.0}  # the slider stays where it was put
    assert edits.apply(None) == {"k_py": 10.0}
    assert edits.apply(None) is None and edits.observe(_view(tuned)).busy  # one Apply at a time
    refused = GainDecision(1, "dashboard", {"k_py": 10.0}, "refused", "unstable")
    seen = edits.observe(_view(tuned, refused))
    assert seen.told is not None and "unstable" in seen.told[0] and "k_py=10" in seen.told[0]
    assert seen.pending == {} and seen.overlay == {} and not seen.busy  # back to the gains in force
    assert edits.observe(_view(tuned, refused)).told is None  # told once


def test_apply_as_i_drag_asks_one_change_at_a_time_the_latest_next() -> None:
    edits, tuned = GainEdits(), with_values(Gains(), TUNED)
    assert edits.moved({"k_py": 1.5}, live=True) == ("apply", {"k_py": 1.5})
    assert edits.moved({"k_py": 1.6}, live=True) is None
    assert edits.moved({"k_py": 1.7}, live=True) is None
    assert edits.observe(_view(tuned)).apply is None  # the first is still on its way
    applied = GainDecision(1, "dashboard", {"k_py": 1.5}, "applied")
    seen = edits.observe(_view(dataclasses.replace(tuned, k_py=1.5), applied, seq=1))
    assert seen.apply == {"k_py": 1.7} and seen.told is None
    reverted = dataclasses.replace(applied, outcome="reverted", reason="swing grew")
    seen = edits.observe(_view(tuned, reverted, seq=2))
    assert (
        seen.told is not None and seen.told[0].startswith("could not keep") and "swing grew" in seen.told[0]
    )


def test_a_preview_block_for_each_state() -> None:
    assert 'data-state="idle"' in preview_html(None, {})
    assert 'data-state="computing"' in preview_html(None, {"k_py": 10.0})
    error = GainPreview(1, {"k_py": -1.0}, None, "k_py=-1 is outside its safe range")
    assert "outside its safe range" in preview_html(error, {"k_py": -1.0})
