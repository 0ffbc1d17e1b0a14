"""The Plant tab's fault buttons in a real browser (Debian's chromium through Playwright, viser on 127.0.0.1).

The dashboard's default flight on the simulated plant is supervised and measured through simulated mocap,
so the buttons inject the faults of ``scenario.mocap_loss`` / ``payload_loss`` / ``mocap_noise`` while it
flies. The failsafes then act as live: the dashboard shows ``hold`` / ``land`` during a mocap loss, and the
flight's log records each injection as a ``fault`` event with the modes it caused after it.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq
import pytest
from test_dashboard_browser import open_page, wait_snapshot

from app.ground.dashboard import GroundStation, start_ground_station

pytestmark = [pytest.mark.browser, pytest.mark.network]


@pytest.fixture(scope="module")
def station(tmp_path_factory: pytest.TempPathFactory) -> Iterator[GroundStation]:
    gs = start_ground_station(host="127.0.0.1", port=0, flights=tmp_path_factory.mktemp("flights"))
    yield gs
    gs.close()


def press(page: Any, label: str, said: str) -> float:
    """Click the Plant tab's button ``label``; wait until the dashboard's message line says ``said``;
    returns the flight time (s) the message gives for the injection ("... from t = 3.21 s")."""
    page.get_by_role("button", name=label).click()
    page.wait_for_function(
        "said => document.querySelector('[data-testid=message]').textContent.includes(said)",
        arg=said,
        timeout=20_000,
    )
    text = page.locator("[data-testid=message]").inner_text()
    return float(text.split("from t = ")[1].split()[0])


def test_fault_buttons_act_on_the_flight_and_reach_its_log(browser: Any, station: GroundStation) -> None:
    page = open_page(browser, station)
    try:
        page.get_by_role("button", name="Start").click()
        wait_snapshot(station, lambda v: v.phase == "flying" and v.mode == "track" and v.t > 1.0, 60.0)
        page.get_by_role("tab", name="Plant").click()
        page.get_by_text("Inject a fault (while flying)").click()  # a folder, closed at first
        press(page, "Lose mocap for 2 s", "fault injected: no mocap for 2 s")
        # Stale mocap: hold after 100 ms, land after 1 s, tracking again 0.2 s after it returns; in the
        # dashboard, at 10 panel updates a second, for about 2 s of the flight.
        page.wait_for_function(
            """() => {
                const mode = document.querySelector('[data-testid=mode]').textContent;
                const reason = document.querySelector('[data-testid=reason]');
                return ['hold', 'land'].includes(mode) && reason && reason.textContent.includes('mocap stale');
            }""",
            timeout=20_000,
        )
        wait_snapshot(station, lambda v: v.mode == "track", 60.0)
        t_marker = press(page, "Lose the payload marker for 2 s", "fault injected: no payload marker for 2 s")
        wait_snapshot(station, lambda v: v.t > t_marker + 2.5, 60.0)
        press(page, "Mocap noise 5 mm", "fault injected: mocap noise 0.005 m")
        press(page, "Clear noise and latency", "fault injected: mocap latency 0 s")
        page.get_by_role("tab", name="Flight").click()
        page.get_by_role("button", name="Stop").click()
        snap = wait_snapshot(station, lambda v: v.last is not None and v.saving == 0, 60.0)
        folder: Path = snap.last.folder
    finally:
        page.close()
    df = pd.read_parquet(folder / "flight.parquet", columns=["t", "mode"])
    meta = json.loads(pq.read_schema(folder / "flight.parquet").metadata[b"swingfree"])
    faults = [
        (e["t"], e["details"]["kind"], e["details"]["value"]) for e in meta["events"] if e["kind"] == "fault"
    ]
    kinds = [(kind, value) for _, kind, value in faults]
    assert kinds == [
        ("mocap_loss", 2.0),
        ("payload_loss", 2.0),
        ("mocap_noise", 0.005),
        ("mocap_noise", 0.0),
        ("mocap_latency", 0.0),
    ], kinds
    t_loss, t_marker = faults[0][0], faults[1][0]
    during_loss = df[(df["t"] > t_loss) & (df["t"] < t_loss + 2.0)]
    first = {
        mode: during_loss.loc[during_loss["mode"] == mode, "t"].min() - t_loss for mode in ("hold", "land")
    }
    # The same deadlines as live (the last sample came up to a mocap period before the loss began).
    assert 0.0 < first["hold"] <= 0.15 and 0.99 < first["land"] <= 1.2, first
    assert (df.loc[df["t"] < t_loss, "mode"] == "track").all()
    # Without the payload marker the station flies degraded (the law without its swing terms).
    during_marker = df[(df["t"] > t_marker) & (df["t"] < t_marker + 2.0)]
    assert "degraded" in set(during_marker["mode"]), set(during_marker["mode"])
