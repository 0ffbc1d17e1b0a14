"""The cable's slack intervals of the current flight, latched from the snapshot stream for the status line.

A snapshot says whether the cable is slack at that instant (``SessionView.cable_slack``); the dashboard looks
at ``FRAME_RATE`` Hz, and a 0.3 s slack interval (the ``slack`` case's thrust cut) would be shown only while
it lasts: an operator who looked away misses it. ``SlackLatch`` counts the intervals the publisher saw and
keeps the last one's start and length (flight time, s) until the next flight starts (a new flight number).

Resolution: one look. An interval is timed from the first snapshot that showed it slack to the first that
showed it taut again, and an interval that begins and ends between two looks is not seen (at real time,
shorter than about 1/30 s; at a faster sim speed, proportionally longer). Publisher thread only.
"""

from __future__ import annotations

import html
import math

from web.ports import SessionView


class SlackLatch:
    """Slack intervals seen in this flight: ``count``, the last one's ``start`` and ``end`` (flight time, s;
    ``end`` NaN while it lasts) and whether the cable is slack at the last look (``slack``)."""

    def __init__(self) -> None:
        self._reset(None)

    def _reset(self, flight: int | None) -> None:
        self.flight = flight
        self.count = 0
        self.start = math.nan
        self.end = math.nan
        self.slack = False
        self._last_slack_t = math.nan

    def observe(self, v: SessionView) -> None:
        """One look at the loop's snapshot (every frame, so that a short interval is seen)."""
        if v.flight != self.flight:  # the next flight starts afresh
            self._reset(v.flight)
        if v.cable_slack and not self.slack:
            self.count += 1
            self.start = v.t
            self.end = math.nan
        elif not v.cable_slack and self.slack:
            # The first taut look ends it (a flight that ended while slack: its last slack look, at least).
            self.end = max(v.t, self._last_slack_t)
        if v.cable_slack:
            self._last_slack_t = v.t
        self.slack = v.cable_slack

    @property
    def duration(self) -> float:
        """Length of the last interval seen, s (NaN while it lasts or before any)."""
        return self.end - self.start

    def html(self) -> str:
        """The latched line of the status: empty before any slack in this flight."""
        if self.count == 0:
            return ""
        attrs = f'data-testid="slack-latch" data-count="{self.count}" data-start="{self.start:.3f}"'
        if self.slack:  # the live marker says it is slack now; say which interval of the flight it is
            if self.count == 1:
                return ""
            return f'<span {attrs} data-duration="nan">{self.count} slack intervals this flight</span>'
        when = f"t = {self.start:.2f} s ({self.duration:.2f} s)"
        text = (
            f"cable went SLACK at {when}"
            if self.count == 1
            else f"cable went SLACK {self.count} times this flight, last at {when}"
        )
        return (
            f'<span {attrs} data-duration="{self.duration:.3f}" style="color:#f5a524">'
            f"&#9888; {html.escape(text)}</span>"
        )
