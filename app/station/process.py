"""What a live station asks of its process: its log lines on stderr, and the real-time scheduler."""

from __future__ import annotations

import logging
import os
import sys

log = logging.getLogger("swingfree.live")


def ensure_log_handler() -> None:
    """Show this module's INFO and WARNING lines on stderr when nothing else configured logging."""
    if not logging.getLogger().handlers and not log.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("swingfree: %(message)s"))
        log.addHandler(handler)
        log.setLevel(logging.INFO)


def use_realtime_scheduler(priority: int) -> bool:
    """Put this process (and the threads it starts from now on, zenoh's included) under ``SCHED_FIFO`` at
    ``priority``; a warning and False where the system refuses."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:
        log.warning("real-time priority %d refused (%s): running under the normal scheduler", priority, exc)
        return False
    log.info("running under the real-time scheduler (SCHED_FIFO, priority %d)", priority)
    return True
