"""The status line latches the cable's slack intervals of a flight (``web.slack_latch``): a short interval that
passed between two looks of the operator stays on the status until the next flight starts.

The slack case is flown by a real ``Session`` in simulated time (its loop paced by a fake clock whose
``sleep`` only advances it and keeps each new snapshot, as in ``tests/test_cable_status.py``); the dashboard's
looks are a sparse subset of those snapshots.
"""

from __future__ import annotations

import dataclasses
import math
import re
import time
from pathlib import Path

import numpy as np

from app.recording.library import flight_folder
from app.sim.headless import fly_sim
from app.station.sim_session import Session
from app.station.views import Snapshot
from core.scenarios import case
from tests.test_cable_status import FakeClock, _write
from web.flight_panel import status_html
from web.slack_latch import SlackLatch


def latched(page: str) -> dict[str, float]:
    """The ``slack-latch`` element's count, start and duration (s) in a status line."""
    m = re.search(
        r'data-testid="slack-latch" data-count="(\d+)" data-start="([^"]+)" data-duration="([^"]+)"', page
    )
    assert m is not None, page
    return {"count": float(m[1]), "start": float(m[2]), "duration": float(m[3])}


def test_the_slack_cases_short_interval_stays_on_the_status_after_it_ends(tmp_path: Path) -> None:
    sc = case("slack")
    fake = FakeClock()
    session = Session(
        tmp_path, _write, flight_folder, scenario=sc, speed="real time",
        clock=fake.clock, sleep=fake.sleep,
    )  # fmt: skip
    fake.session = session
    with session:
        session.start_flight()
        end = time.monotonic() + 300.0  # a hang guard only
        while time.monotonic() < end:
            v = session.snapshot()
            if v.last is not None and v.saving == 0:
                break
            time.sleep(0.05)
    flying = [v for v in fake.snapshots if v.phase == "flying"]
    # The engine's log of the same case: the slack interval, per control tick (about 0.3 s).
    ref = fly_sim(sc, "adaptive").recorder.frame()
    t_log, slack_log = ref["t"].to_numpy(), ref["slack"].to_numpy()
    t_slack = t_log[slack_log]
    assert 0.15 < t_slack.max() - t_slack.min() < 0.6, (t_slack.min(), t_slack.max())
    # The dashboard looks once per 0.1 s of flight time (a slow publisher): a few looks fall in the interval.
    looks: list[Snapshot] = []
    for v in flying:
        if not looks or v.t >= looks[-1].t + 0.1 - 1e-9:
            looks.append(v)
    latch = SlackLatch()
    shown_slack: list[float] = []
    for v in looks:
        latch.observe(v)
        if v.cable_slack:
            shown_slack.append(v.t)
    assert 1 <= len(shown_slack) <= 6, shown_slack
    after = next(v for v in looks if v.t > t_slack.max() + 1.0)
    latch.observe(after)
    page = status_html(after, latch)
    assert "cable SLACK" not in page and 'data-slack="0"' in page  # taut now: no live marker
    got = latched(page)
    assert got["count"] == 1
    # Its start is the first look that saw it slack, its end the first look that saw it taut again.
    assert abs(got["start"] - min(shown_slack)) < 5e-4
    assert t_slack.min() - 1e-9 <= got["start"] <= t_slack.max()
    assert got["duration"] > 0.0 and abs(got["duration"] - (t_slack.max() - t_slack.min())) <= 0.2 + 1e-9
    assert f"cable went SLACK at t = {got['start']:.2f} s ({got['duration']:.2f} s)" in page
    # Without the latch (one look after the interval) nothing says it happened.
    assert "went SLACK" not in status_html(after)
    # On the ground after the flight it is still shown; the next flight starts afresh.
    final = session.snapshot()
    latch.observe(final)
    assert final.phase == "finished" and latched(status_html(final, latch))["count"] == 1
    nxt = dataclasses.replace(final, flight=final.flight + 1, phase="flying", mode="track", t=0.0)
    latch.observe(nxt)
    assert "slack-latch" not in status_html(nxt, latch)


def _snap(t: float, slack: bool, flight: int = 1, phase: str = "flying") -> Snapshot:
    return Snapshot(phase=phase, mode="track" if phase == "flying" else "idle", flight=flight, t=t,
                    cable_slack=slack, cable_tension=0.0 if slack else 0.7)  # fmt: skip


def test_several_intervals_are_counted_and_the_last_one_timed() -> None:
    latch = SlackLatch()
    for t, slack in ((1.0, False), (1.1, True), (1.2, True), (1.3, False), (4.0, True)):
        latch.observe(_snap(t, slack))
        latch.observe(_snap(t, slack))  # the same snapshot seen twice is one look
    live = status_html(_snap(4.0, True), latch)
    assert "cable SLACK" in live and 'data-slack="1"' in live and "2 slack intervals this flight" in live
    latch.observe(_snap(4.25, False))
    got = latched(status_html(_snap(4.25, False), latch))
    assert got == {"count": 2.0, "start": 4.0, "duration": 0.25}
    assert "cable went SLACK 2 times this flight, last at t = 4.00 s (0.25 s)" in status_html(
        _snap(4.25, False), latch
    )


def test_a_flight_that_ends_slack_keeps_its_interval_and_a_new_flight_clears_it() -> None:
    latch = SlackLatch()
    latch.observe(_snap(9.9, True))
    latch.observe(_snap(9.95, True))
    # The flight is over: the ground snapshot (not slack) ends the interval at the flight's last time.
    ground = _snap(9.95, False, phase="finished")
    latch.observe(ground)
    got = latched(status_html(ground, latch))
    assert got["count"] == 1 and math.isclose(got["duration"], 0.05, abs_tol=1e-9)
    ready = _snap(0.0, False, flight=1, phase="ready")  # Reset: still this flight's
    latch.observe(ready)
    assert latched(status_html(ready, latch))["count"] == 1
    latch.observe(_snap(0.0, False, flight=2))
    assert latch.count == 0 and np.isnan(latch.duration)
    assert "slack-latch" not in status_html(_snap(0.0, False, flight=2), latch)
