"""Faults injected into the simulated plant's mocap, as data (pure: no clock, no randomness of its own).

A simulated flight with faults is flown by the station exactly like a live one: the simulated port turns
the plant's true positions into mocap samples (``core.estimation.MocapSample``), and these faults decide
which samples exist, when they arrive and how wrong they are. The estimator, the ages and the failsafes of
``core.safety`` then see what they would see on a real vehicle.

``mocap_loss`` and ``payload_loss`` are windows ``(start, length)`` in s of flight time: no sample at all,
or no payload marker, from ``start`` for ``length`` s. ``mocap_noise`` is the standard deviation (m) of the
white noise on each position coordinate; ``mocap_latency`` the delay (s) between the moment a frame is
taken and the moment the station receives it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from core.params import ParameterError

Window = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Faults:
    """The faults of one simulated flight (see the module docstring); the default is none."""

    mocap_loss: Window | None = None
    payload_loss: Window | None = None
    mocap_noise: float = 0.0
    mocap_latency: float = 0.0

    @property
    def any(self) -> bool:
        """True if the mocap is anything but perfect and immediate."""
        return (
            self.mocap_loss is not None
            or self.payload_loss is not None
            or self.mocap_noise > 0.0
            or self.mocap_latency > 0.0
        )

    def mocap_lost(self, t: float) -> bool:
        """No frame is taken at flight time ``t`` (s)."""
        return in_window(self.mocap_loss, t)

    def payload_lost(self, t: float) -> bool:
        """The frame at flight time ``t`` (s) has no payload marker."""
        return in_window(self.payload_loss, t)

    def describe(self) -> dict[str, object]:
        """A JSON-friendly description for the flight metadata."""
        return {
            "mocap_loss": list(self.mocap_loss) if self.mocap_loss is not None else None,
            "payload_loss": list(self.payload_loss) if self.payload_loss is not None else None,
            "mocap_noise": self.mocap_noise,
            "mocap_latency": self.mocap_latency,
        }


def in_window(window: Window | None, t: float) -> bool:
    """``t`` (s) lies in ``[start, start + length)``."""
    return window is not None and window[0] <= t < window[0] + window[1]


def parse_window(key: str, value: object) -> Window | None:
    """``"T:D"`` (start and length in s, both finite, ``T >= 0``, ``D > 0``) as a window; ``none`` or ``""``
    clears it. ``ParameterError`` with a one-line message otherwise."""
    text = str(value).strip()
    if text.lower() in ("", "none", "off"):
        return None
    start, sep, length = text.partition(":")
    try:
        t, d = float(start), float(length)
    except ValueError:
        raise ParameterError(f"{key} must be T:D (start and length in s), got {value!r}") from None
    if not sep or not (math.isfinite(t) and math.isfinite(d)) or t < 0.0 or d <= 0.0:
        raise ParameterError(f"{key} must be T:D with T >= 0 and D > 0 (s), got {value!r}")
    return (t, d)


def parse_amount(key: str, value: object, upper: float) -> float:
    """A finite number in ``[0, upper]`` (``mocap_noise`` in m, ``mocap_latency`` in s)."""
    try:
        v = float(str(value))
    except ValueError:
        raise ParameterError(f"{key} must be a number, got {value!r}") from None
    if not (math.isfinite(v) and 0.0 <= v <= upper):
        raise ParameterError(f"{key} must lie in [0, {upper:g}], got {value!r}")
    return v
