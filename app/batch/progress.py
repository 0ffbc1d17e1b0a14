"""Progress of a batch of flights: a bar on a terminal, plain periodic lines otherwise (logs, CI, pipes).

Both show the flights done, the flights per second and the estimated time left. Written to a text stream
(stderr by default), so the tables on stdout stay clean.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

BAR_WIDTH = 30
#: Seconds between plain lines when the stream is not a terminal.
LINE_INTERVAL = 5.0
#: Seconds between redraws of the bar.
BAR_INTERVAL = 0.2


def _clock(seconds: float) -> str:
    s = max(0, round(seconds))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60:d}:{s % 60:02d}"


class Progress:
    """Counts finished flights out of ``total``; ``update(done)`` after each chunk, ``close()`` at the end.

    Holds only what it needs to print (start time, last print); time in s from ``time.monotonic``.
    """

    def __init__(self, total: int, label: str = "flights", stream: TextIO | None = None) -> None:
        self.total = total
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.monotonic()
        self.last_print = -1e9
        self.done = 0

    def line(self, done: int, now: float) -> str:
        """The text shown for ``done`` finished flights at monotonic time ``now`` (s)."""
        elapsed = max(now - self.start, 1e-9)
        rate = done / elapsed
        eta = (self.total - done) / rate if rate > 0 else float("inf")
        eta_text = _clock(eta) if eta != float("inf") else "?"
        pct = 100.0 * done / self.total if self.total else 100.0
        text = f"{done}/{self.total} {self.label} ({pct:.0f} %), {rate:.1f} {self.label}/s, ETA {eta_text}"
        if not self.tty:
            return text
        filled = round(BAR_WIDTH * done / self.total) if self.total else BAR_WIDTH
        return f"[{'#' * filled}{'.' * (BAR_WIDTH - filled)}] {text}"

    def update(self, done: int) -> None:
        self.done = done
        now = time.monotonic()
        interval = BAR_INTERVAL if self.tty else LINE_INTERVAL
        if now - self.last_print < interval and done < self.total:
            return
        self.last_print = now
        if self.tty:
            self.stream.write("\r" + self.line(done, now) + "\x1b[K")
        else:
            self.stream.write(self.line(done, now) + "\n")
        self.stream.flush()

    def close(self) -> None:
        """The final state (also after an interruption), ending the bar's line."""
        now = time.monotonic()
        if self.tty:
            self.stream.write("\r" + self.line(self.done, now) + "\x1b[K\n")
        elif now - self.last_print > 0 and self.done != self.total:
            self.stream.write(self.line(self.done, now) + "\n")
        self.stream.flush()
