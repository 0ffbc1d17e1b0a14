"""Diverged is diverged: how the sweep and tune reports treat a flight whose state left the model.

Such a flight (summary column ``diverged_at``, s, finite; ``ok`` false, metrics NaN) measured nothing real,
so the reports leave it out of their distributions, count it in their titles and mark it in their tables,
all through these few functions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

COLUMN = "diverged_at"


def diverged(columns: Mapping[str, ArrayLike], n: int) -> NDArray[np.bool_]:
    """Which of ``n`` flights diverged, from their summary ``columns`` (none when there is no
    ``diverged_at``: a table written before it existed)."""
    if COLUMN not in columns:
        return np.zeros(n, dtype=bool)
    return np.isfinite(np.asarray(columns[COLUMN], dtype=float))


def label(t: float | None) -> str | None:
    """A table cell for a flight that diverged at ``t`` s (None: it did not)."""
    if t is None or not math.isfinite(t):
        return None
    return f"diverged at {t:.2f} s"


def left_out(n: int, what: str = "diverged") -> str | None:
    """A title's note that ``n`` diverged rows (``what``) are not drawn (None when there are none)."""
    return f"{n} {what} left out" if n else None
